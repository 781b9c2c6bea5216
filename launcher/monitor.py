"""`swarm monitor`: a live, read-only table of the swarm from any host on its network."""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import zenoh
from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from swarm.keys import Keys, nrid_from_key
from swarm.messages import DecodeError, FormationMsg, PoseMsg, decode
from swarm.transport import ZenohOptions, open_session

SILENT_S = 1.0  # [s] wall clock without a pose: the robot is shown red
REFRESH_HZ = 4.0


@dataclass
class MonitorState:
    poses: dict[int, tuple[PoseMsg, float]] = field(default_factory=dict)
    alive: set[int] = field(default_factory=set)
    formation: FormationMsg | None = None
    rejected: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)


def render(state: MonitorState, now: float) -> Group:
    """The monitor's screen for `state` at wall time `now`."""
    with state.lock:
        poses = dict(state.poses)
        alive = set(state.alive)
        f = state.formation
        rejected = state.rejected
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
    ):
        table.add_column(col, justify="right")
    for nrid in sorted(set(poses) | alive):
        if nrid not in poses:
            table.add_row(str(nrid), "-", "-", "-", "-", "-", "-", "-", "never", style="yellow")
            continue
        p, seen = poses[nrid]
        age = now - seen
        silent = age > SILENT_S or nrid not in alive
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
            if cur is None or (msg.epoch, -msg.leader, msg.t) >= (cur.epoch, -cur.leader, cur.t):
                state.formation = msg

    console = Console()
    with open_session(opts) as session:
        subs = [
            session.declare_subscriber(keys.all_poses, on_pose),
            session.declare_subscriber(keys.formation, on_formation),
            session.liveliness().declare_subscriber(keys.all_alive, on_alive, history=True),
        ]
        try:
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
