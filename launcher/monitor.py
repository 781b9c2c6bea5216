"""`swarm monitor`: a live, read-only table of the swarm from any host on its network."""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass, field

import zenoh
from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from swarm.keys import Keys, nrid_from_key
from swarm.messages import DecodeError, FormationMsg, MissionMsg, PoseMsg, decode
from swarm.topology import supersedes
from swarm.transport import ZenohOptions, open_session

SILENT_S = 1.0  # [s] wall clock without a pose: the robot is shown red
REFRESH_HZ = 4.0
MISSION_TIMEOUT_S = 1.0  # [s] wall clock for the world's mission queryable to answer


@dataclass
class MonitorState:
    poses: dict[int, tuple[PoseMsg, float]] = field(default_factory=dict)
    alive: set[int] = field(default_factory=set)
    formation: FormationMsg | None = None
    expected: set[int] = field(default_factory=set)  # the mission's robots (world's queryable)
    rejected: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)


def render(state: MonitorState, now: float) -> Group:
    """The monitor's screen for `state` at wall time `now`."""
    with state.lock:
        poses = dict(state.poses)
        alive = set(state.alive)
        f = state.formation
        rejected = state.rejected
        expected = set(state.expected)
    table = Table(title="swarm robots")
    for col in (
        "nRID",
        "role",
        "tracks",
        "x [m]",
        "y [m]",
        "θ [rad]",
        "v [m/s]",
        "error [m]",
        "seen [s]",
        "state",
    ):
        table.add_column(Text(col), justify="right")  # Text: "[m]" is not markup
    if f is not None:  # with the mission's robots, robots never heard of are listed too
        expected |= set(f.nominal.nrids) | set(f.matrix.nrids)
    for nrid in sorted(set(poses) | alive | expected):
        if nrid not in poses:
            state = "waiting" if nrid in alive else "lost"
            style = "yellow" if nrid in alive else "red"
            table.add_row(str(nrid), "-", "-", "-", "-", "-", "-", "-", "never", state, style=style)
            continue
        p, seen = poses[nrid]
        age = now - seen
        silent = age > SILENT_S or nrid not in alive
        state = "lost" if nrid not in alive else ("silent" if silent else "ok")
        table.add_row(
            str(nrid),
            p.role,
            str(p.leader) if p.leader else "-",
            f"{p.x:.2f}",
            f"{p.y:.2f}",
            f"{p.theta:.2f}",
            f"{p.v:.2f}",
            f"{p.error:.3f}",
            f"{age:.1f}",
            state,
            style="red" if silent else None,
        )
    if f is None:
        head = Text("formation: no state heard yet")
    else:
        rho = "open" if not math.isfinite(f.rho) else f"{f.rho:.2f}"
        head = Text(
            f"formation: leader {f.leader}  epoch {f.epoch}  σ={f.sigma}  ρ={rho}  "
            f"shape {f.shape}  scale {f.scale:.2f}  — {f.reason}"
        )
    foot = Text(f"rejected messages: {rejected}", style="dim")
    return Group(head, table, foot)


def _ask_mission(session: zenoh.Session, keys: Keys, state: MonitorState) -> None:
    """Learn the mission's nRIDs from the world's queryable, if a world answers within 1 s."""
    for reply in session.get(keys.mission, timeout=MISSION_TIMEOUT_S):
        if reply.ok is None:
            continue
        try:
            mission = decode(MissionMsg, reply.ok.payload.to_bytes()).mission
        except DecodeError:
            with state.lock:
                state.rejected += 1
            continue
        with state.lock:
            state.expected |= set(mission.nrids)


def run_monitor(opts: ZenohOptions, *, once: bool = False, duration_s: float | None = None) -> int:
    keys = Keys(opts.swarm_id)
    state = MonitorState()

    def on_pose(sample: zenoh.Sample) -> None:
        try:
            msg = decode(PoseMsg, sample.payload.to_bytes())
        except DecodeError:
            with state.lock:
                state.rejected += 1
            return
        with state.lock:
            state.poses[msg.nrid] = (msg, time.monotonic())

    def on_alive(sample: zenoh.Sample) -> None:
        nrid = nrid_from_key(str(sample.key_expr))
        if nrid is None:
            return
        with state.lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                state.alive.discard(nrid)
            else:
                state.alive.add(nrid)

    def on_formation(sample: zenoh.Sample) -> None:
        try:
            msg = decode(FormationMsg, sample.payload.to_bytes())
        except DecodeError:
            with state.lock:
                state.rejected += 1
            return
        with state.lock:
            cur = state.formation
            if supersedes(msg, cur):
                state.formation = msg

    # --once is often piped (no terminal): a wide console keeps every column readable
    console = Console(width=160) if once and not sys.stdout.isatty() else Console()
    with open_session(opts) as session:
        subs = [
            session.declare_subscriber(keys.all_poses, on_pose),
            session.declare_subscriber(keys.formation, on_formation),
            session.liveliness().declare_subscriber(keys.all_alive, on_alive, history=True),
        ]
        try:
            _ask_mission(session, keys, state)
            if once:
                time.sleep(1.0)  # collect one second of traffic before printing
                console.print(render(state, time.monotonic()))
                return 0
            end = None if duration_s is None else time.monotonic() + duration_s
            with Live(
                render(state, time.monotonic()), console=console, refresh_per_second=REFRESH_HZ
            ) as live:
                while end is None or time.monotonic() < end:
                    time.sleep(1.0 / REFRESH_HZ)
                    live.update(render(state, time.monotonic()))
        except KeyboardInterrupt:
            pass
        finally:
            for s in subs:
                s.undeclare()
    return 0
