"""The world process: physics and sensors for every robot over Zenoh, and the run's score.

It stands in for the robots' drivers (DESIGN.md §1): it integrates each robot's wheel commands
(eq. 2, 6), publishes encoder ticks and lidar scans, and writes `report.json` at the end — also
on Ctrl-C, SIGTERM or a failure.
"""

from __future__ import annotations

import base64
import functools
import importlib.util
import json
import logging
import os
import queue
import re
import signal
import struct
import threading
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from sim_world.physics import WorldSim
from sim_world.plots import write_plots
from sim_world.recording_worker import RecordingWorker
from sim_world.report import RunRecorder
from sim_world.scenario import Scenario
from swarm.guard import FormationGuard
from swarm.keys import Keys, nrid_from_key
from swarm.messages import (
    ClockMsg,
    CmdMsg,
    DecodeError,
    EventMsg,
    FormationMsg,
    MissionMsg,
    SensorsMsg,
    TruthMsg,
    decode,
    encode,
)
from swarm.params import RobotStart
from swarm.topology import supersedes
from swarm.transport import ZenohOptions, direct, open_session

log = logging.getLogger("swarm.world")

CHECKPOINT_SLOTS = ("checkpoint-a.json", "checkpoint-b.json")  # written in turn (CheckpointFile)
CHECKPOINT_SCHEMA = 2  # 2: the sim's float arrays packed, the report's changes beside it
CHECKPOINT_HISTORY = "checkpoint-history.f64"  # the per-tick history, appended (HistoryLog)
LOSS_POLL_S = 0.005  # [s] how often a lockstep tick re-checks who is still alive
OBSERVER_POLL_S = 0.01  # [s] how often the start re-checks for a subscriber of the truth
MAX_CHECKPOINT_EVENTS = 2000
# One encoder for the checkpoint's JSON: json.dumps with options builds a new one each call.
# A checkpoint is a tree built afresh each tick: no cycle to look for (~10 % of its encoding)
_COMPACT_JSON = json.JSONEncoder(separators=(",", ":"), check_circular=False)
END_HOLD_S = 2.0  # [s] the success condition must hold this long (no momentary pass-through)
BLOCKED_HOLD_S = 5.0  # [s] a blocked formation that stays blocked ends the run
# [s] of wall time the world waits, without stepping, for a robot to come back once every
# robot is lost, before it ends the run "all robots lost". Every token going at once is more
# often the world's own links (the world frozen past its lease: a stopped process, a stalled
# host) than five robots failing together; the robots' reconnect retry (at most 1 s apart,
# swarm.transport.LOCAL_CONNECT_RETRY) brings them back well within it.
ALL_LOST_HOLD_S = 5.0


@dataclass
class WorldConfig:
    scenario: Scenario
    out_dir: Path
    zenoh: ZenohOptions
    realtime: bool = False
    speed: float = 1.0
    seed: int = 0
    cmd_timeout_s: float = 0.5  # [s] wall clock, lockstep: a late robot gets zero wheel speed
    stale_cmd_s: float = 0.5  # [s] wall clock, realtime watchdog
    startup_timeout_s: float = 30.0  # [s] wall clock to wait for the scenario's robots
    # [s] wall clock to wait, once they are up, for a subscriber of the truth (`swarm up`'s
    # launcher: it executes the scenario's faults from the truth's time); 0: none awaited
    await_observer_s: float = 0.0
    resume: bool = False  # continue from the checkpoint in out_dir (`swarm world --resume`)
    record: bool = True  # write run.rrd (needs the viz extra) and the plots
    record_all_scans: bool = False  # every robot's lidar hits in the recording, not the leader's
    viewer_url: str | None = None  # also stream the recording to this rerun gRPC proxy
    # Robots whose sensors go out after the tick's recording frame and truth message, the
    # others' before (`swarm up`: the robots pinned to the world's CPU; see _publish_tick).
    sensors_last: frozenset[int] = frozenset()
    # called once the Zenoh session and the recording are open (their threads started)
    on_started: Callable[[], None] | None = None


class Doorbell:
    """A wake-up for one waiting thread: `ring` from any thread, `wait` for a ring or a timeout.

    What `threading.Event` does with `set`, `wait` and `clear`, in C (a `queue.SimpleQueue` of
    tokens) instead of a Python condition variable: the world's main thread waits on it every
    tick and a Zenoh thread rings it. A ring may be left over from before a wait (the waiter
    then re-checks its condition and waits again), and `wait` takes every ring there is.
    """

    def __init__(self) -> None:
        self._rings: queue.SimpleQueue[None] = queue.SimpleQueue()

    def ring(self) -> None:
        self._rings.put(None)

    def wait(self, timeout_s: float) -> bool:
        """Whether it rang (since the last wait) within `timeout_s`."""
        try:
            self._rings.get(timeout=max(timeout_s, 0.0))
        except queue.Empty:
            return False
        while not self._rings.empty():  # rings that came together are one wake-up
            try:
                self._rings.get_nowait()
            except queue.Empty:
                break
        return True


@dataclass
class _Inbox:
    """What the Zenoh callbacks hand to the main loop (callbacks run on Zenoh threads)."""

    cmds: list[tuple[CmdMsg, float]] = field(default_factory=list)  # (command, arrival)
    # Robots whose command for tick `awaited_tick` has not come yet: the callback that takes
    # the last one wakes the main loop once (`cmds_ready`), not once per command.
    awaited: set[int] = field(default_factory=set)
    awaited_tick: int = -1
    cmds_ready: Doorbell = field(default_factory=Doorbell)
    alive: set[int] = field(default_factory=set)
    alive_changed: threading.Event = field(default_factory=threading.Event)
    formation: FormationMsg | None = None
    events: list[EventMsg] = field(default_factory=list)
    rejected: dict[str, int] = field(default_factory=dict)
    publishers: dict[tuple[int, int], list] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def reject(self, what: str, err: Exception) -> None:
        with self.lock:
            n = self.rejected.get(what, 0) + 1
            self.rejected[what] = n
        if n & (n - 1) == 0:  # 1, 2, 4, 8 ...: bounded-rate logging
            log.warning("dropped malformed %s message (%d so far): %s", what, n, err)


class WorldProcess:
    """Runs one scenario over Zenoh until success, failure, timeout or a stop signal."""

    def __init__(self, cfg: WorldConfig) -> None:
        self.cfg = cfg
        sc = cfg.scenario
        self.keys = Keys(sc.mission.swarm_id)
        self.inbox = _Inbox()
        self.stop_requested = threading.Event()
        self.stop_reason = ""
        starts = np.array([[s.x, s.y, s.theta] for s in sc.mission.starts], dtype=float)
        self.sim = WorldSim(
            sc.mission.robot,
            list(sc.mission.nrids),
            starts,
            sc.polygons,
            sc.circles,
            sc.mission.dt_s,
            np.random.default_rng(cfg.seed),
        )
        self.recorder = RunRecorder(sc, cfg.out_dir)
        self.index = {n: i for i, n in enumerate(sc.mission.nrids)}
        self.dead: set[int] = set()
        self.formation_guard = FormationGuard(sc.mission, 0)  # the world is no robot: nRID 0
        self.stats: dict = {"round_trip_s": [], "late_cmds": 0, "missed_ticks": 0}
        self.recording: RecordingWorker | None = None
        self.encoder = np.zeros((len(self.index), 2), dtype=np.int64)  # ticks of the last step
        self.last_cmd_seq: dict[int, int] = {}
        self.resumed: list[dict] = []
        self._seq_at_resume: dict[int, int] | None = None
        self._answered: set[int] = set()
        self._applied_tick: dict[int, int] = {}  # nRID -> tick of its command last applied
        self._checkpoint_file: CheckpointFile | None = None
        self._ck_cache = _CheckpointCache()
        self._history_log: HistoryLog | None = None
        if cfg.resume:
            self._restore(cfg.out_dir)

    # -- Zenoh callbacks ---------------------------------------------------------------------
    def _on_cmd(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(CmdMsg, sample.payload.to_bytes())
        except DecodeError as err:
            self.inbox.reject("cmd", err)
            return
        if nrid_from_key(str(sample.key_expr)) != msg.nrid or msg.nrid not in self.index:
            self.inbox.reject("cmd", DecodeError(f"cmd for nRID {msg.nrid} on {sample.key_expr}"))
            return
        ib = self.inbox
        with ib.lock:
            ib.cmds.append((msg, time.monotonic()))
            if msg.tick == ib.awaited_tick and msg.nrid in ib.awaited:
                ib.awaited.discard(msg.nrid)
                if not ib.awaited:
                    ib.cmds_ready.ring()

    def _on_alive(self, sample: zenoh.Sample) -> None:
        nrid = nrid_from_key(str(sample.key_expr))
        if nrid is None:
            return
        with self.inbox.lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                self.inbox.alive.discard(nrid)
                self.inbox.awaited.discard(nrid)
                if not self.inbox.awaited:
                    self.inbox.cmds_ready.ring()  # a lockstep tick stops waiting for it
            else:
                self.inbox.alive.add(nrid)
        self.inbox.alive_changed.set()

    def _on_formation(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(FormationMsg, sample.payload.to_bytes())
        except DecodeError as err:
            self.inbox.reject("formation", err)
            return
        with self.inbox.lock:
            cur = self.inbox.formation
            why = self.formation_guard.check(
                msg,
                alive=self.inbox.alive,
                obeyed_epoch=cur.epoch if cur is not None else 0,
                peer_epoch=0,
                now_t=self.sim.t,
            )
        if why is not None:  # a forged state must not score the run (nor fill `publishers`)
            self.inbox.reject("formation", DecodeError(f"FormationMsg: {why}"))
            return
        with self.inbox.lock:
            # Who published which epoch, and when: a split brain shows up here.
            seen = self.inbox.publishers.setdefault((msg.leader, msg.epoch), [msg.t, msg.t, 0])
            seen[0], seen[1], seen[2] = min(seen[0], msg.t), max(seen[1], msg.t), seen[2] + 1
            if supersedes(msg, self.inbox.formation):
                self.inbox.formation = msg

    def _on_event(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(EventMsg, sample.payload.to_bytes())
        except DecodeError as err:
            self.inbox.reject("event", err)
            return
        with self.inbox.lock:
            self.inbox.events.append(msg)

    def _on_formation_query(self, query: zenoh.Query) -> None:
        """The formation state the world obeys: the world is connected to every robot, so a
        robot back from a freeze or a cut learns the current epoch even before its links to
        the other robots are up again."""
        with self.inbox.lock:
            f = self.inbox.formation
        if f is not None:
            query.reply(self.keys.formation, encode(f))

    def _on_mission_query(self, query: zenoh.Query) -> None:
        """The mission, with every robot's start set to where it is now: a robot that comes
        back (restarted, or after the world resumed) starts its odometry from its true pose,
        as a real robot would from a localisation fix."""
        poses = self.sim.poses.copy()
        starts = tuple(
            RobotStart(n, float(poses[i, 0]), float(poses[i, 1]), float(poses[i, 2]))
            for n, i in self.index.items()
        )
        mission = replace(self.cfg.scenario.mission, starts=starts)
        query.reply(self.keys.mission, encode(MissionMsg(mission)))

    # -- checkpoint --------------------------------------------------------------------------
    def _checkpoint(self) -> None:
        """The state after this step, never half of it (see `CheckpointFile`).

        Written every tick, before the next sensors go out: a resumed world must continue
        from where the robots' odometry is, or their dead reckoning would be ahead of the
        world by what happened since. The events and the formation state are serialised once
        each (`_CheckpointCache`): re-encoding a list of up to MAX_CHECKPOINT_EVENTS events
        every tick made the checkpoint's cost grow with the length of the run."""
        cache = self._ck_cache
        with self.inbox.lock:
            formation = self.inbox.formation
            events = cache.list_json("events", self.inbox.events, vars, MAX_CHECKPOINT_EVENTS)
        recorder = self.recorder.state_dict()
        # The report's mode and leader changes are only appended to: serialised once each.
        modes = cache.list_json("modes", recorder.pop("modes"))
        leaders = cache.list_json("leaders", recorder.pop("leaders"))
        state = {
            "schema": CHECKPOINT_SCHEMA,
            "scenario": str(self.cfg.scenario.path),
            "seed": self.cfg.seed,
            "sim": self.sim.state_dict(packed=True),
            "encoder": self.encoder.tolist(),
            "dead": sorted(self.dead),
            "formation": cache.formation_b64(formation),
            "recorder": recorder,
            "last_cmd_seq": {str(k): v for k, v in self.last_cmd_seq.items()},
            "resumed": self.resumed,
        }
        if self._checkpoint_file is None:
            self._checkpoint_file = CheckpointFile(self.cfg.out_dir)
        body = _COMPACT_JSON.encode(state).encode()
        self._checkpoint_file.write(
            body[:-1]
            + b',"events":'
            + events
            + b',"recorder_modes":'
            + modes
            + b',"recorder_leaders":'
            + leaders
            + b"}"
        )
        if self._history_log is None:
            self._history_log = HistoryLog(self.cfg.out_dir / CHECKPOINT_HISTORY)
        self._history_log.append(self.recorder)

    def _restore(self, run_dir: Path) -> None:
        sc = self.cfg.scenario
        state = read_checkpoint(run_dir)
        if state.get("schema") not in (1, CHECKPOINT_SCHEMA):
            raise ResumeError(f"{run_dir}: unknown checkpoint schema {state.get('schema')!r}")
        for part in ("modes", "leaders"):  # schema 2 keeps them beside the recorder's state
            if f"recorder_{part}" in state:
                state["recorder"][part] = state[f"recorder_{part}"]
        self.sim = WorldSim.from_state_dict(state["sim"], sc.mission.robot, sc.polygons, sc.circles)
        self.encoder = np.asarray(state["encoder"], dtype=np.int64).reshape(-1, 2)
        self.dead = set(state["dead"])
        if state["formation"] is not None:
            f = decode(FormationMsg, base64.b64decode(state["formation"]))
            self.inbox.formation = f
        self.recorder.load_state(state["recorder"])
        rows = read_history(
            self.cfg.out_dir / CHECKPOINT_HISTORY, self.recorder.row_width, self.sim.t
        )
        self.recorder.restore_history(rows)
        # what the dead world appended after its last checkpoint goes: we step it again
        self._history_log = HistoryLog(self.cfg.out_dir / CHECKPOINT_HISTORY, keep_rows=len(rows))
        self.inbox.events = [EventMsg(**e) for e in state["events"]]
        self.last_cmd_seq = {int(k): v for k, v in state["last_cmd_seq"].items()}
        self._seq_at_resume = dict(self.last_cmd_seq)
        self.resumed = list(state.get("resumed", []))
        self.resumed.append({"t": round(self.sim.t, 3), "tick": self.sim.tick})

    # -- main loop ---------------------------------------------------------------------------
    def run(self) -> int:
        """Run to the end; returns the exit code (0 success, 1 failure)."""
        sc = self.cfg.scenario
        wall0 = time.monotonic()
        note = kernels_note()
        if note:
            log.warning("%s", note)
        outcome = "interrupted"
        rrd = self.cfg.out_dir / "run.rrd"
        if self.resumed and rrd.exists():  # keep the recording of the part before the crash
            rrd.replace(self.cfg.out_dir / f"run.until-tick-{self.resumed[-1]['tick']}.rrd")
        if self.cfg.record:
            self.recording = RecordingWorker.start(
                sc,
                self.cfg.out_dir,
                all_scans=self.cfg.record_all_scans,
                viewer_url=self.cfg.viewer_url,
            )
        try:
            with open_session(self.cfg.zenoh) as session:
                if self.cfg.on_started is not None:
                    self.cfg.on_started()
                entities = [
                    session.declare_subscriber(self.keys.all_cmds, direct(self._on_cmd)),
                    session.liveliness().declare_subscriber(
                        self.keys.all_alive, direct(self._on_alive), history=True
                    ),
                    session.declare_subscriber(self.keys.formation, direct(self._on_formation)),
                    session.declare_subscriber(self.keys.events, self._on_event),
                    session.declare_queryable(self.keys.mission, self._on_mission_query),
                    session.declare_queryable(self.keys.formation, self._on_formation_query),
                ]
                self._publish = _Publishers(session, self.keys, sc.mission.nrids)
                try:
                    outcome = self._wait_for_robots()
                    if outcome == "ready":
                        outcome = self._wait_for_observer()
                    if outcome == "ready":
                        outcome = self._loop()
                finally:
                    self._publish.event(self.sim.t, "world", "end", outcome)
                    for ent in entities:
                        ent.undeclare()
        except Exception as err:  # a failure still writes the report
            log.exception("world failed")
            outcome = f"error: {err}"
        finally:
            if self._checkpoint_file is not None:
                self._checkpoint_file.close()
            if self._history_log is not None:
                self._history_log.close()
            if self.recording is not None:
                self.stats["recording_dropped_ticks"] = self.recording.dropped_ticks
            report = self.recorder.finish(
                sim=self.sim,
                outcome=outcome,
                wall_time_s=time.monotonic() - wall0,
                events=self.inbox.events,
                rejected=self.inbox.rejected,
                dead=self.dead,
                stats=self.stats,
                publishers=self.inbox.publishers,
                resumed=self.resumed,
            )
            if self.recording is not None:
                self.recording.close(outcome, self.inbox.events)
            if self.cfg.record:
                write_plots(self.cfg.out_dir, sc, report)  # never raises: the report is safe
        return 0 if report["success"] else 1

    def _wait_for_observer(self) -> str:
        """Hold the first tick until someone subscribes to the truth (bounded): the faults
        `swarm up` executes are timed by it, and a launcher whose session came up after the
        robots' would otherwise run them late, all at once (docs/decisions.md)."""
        deadline = time.monotonic() + self.cfg.await_observer_s
        while self.cfg.await_observer_s > 0 and not self._publish.truth_matched():
            if self.stop_requested.is_set():
                return "interrupted"
            if time.monotonic() > deadline:
                log.warning(
                    "nobody subscribed to %s within %.0f s: starting without",
                    self.keys.truth,
                    self.cfg.await_observer_s,
                )
                break
            self.stop_requested.wait(OBSERVER_POLL_S)
        return "ready"

    def _wait_for_robots(self) -> str:
        need = set(self.cfg.scenario.mission.nrids) - self.dead
        deadline = time.monotonic() + self.cfg.startup_timeout_s
        while not self.stop_requested.is_set():
            with self.inbox.lock:
                missing = need - self.inbox.alive
            if not missing:
                return "ready"
            if time.monotonic() > deadline:
                text = (
                    f"robots {sorted(missing)} did not come up within "
                    f"{self.cfg.startup_timeout_s:.0f} s (no liveliness token on "
                    f"{self.keys.all_alive})"
                )
                log.error(text)
                return "error: " + text
            self.inbox.alive_changed.wait(0.1)
            self.inbox.alive_changed.clear()
        return "interrupted"

    def _live(self) -> set[int]:
        with self.inbox.lock:
            alive = set(self.inbox.alive)
        lost = (set(self.index) - alive) - self.dead
        for nrid in sorted(lost):
            self.dead.add(nrid)
            self.sim.mark_dead(nrid)
            self._publish.event(self.sim.t, "world", "robot_lost", f"robot {nrid} lost")
        back = alive & self.dead
        for nrid in sorted(back):
            self.dead.discard(nrid)
            self.sim.alive[self.index[nrid]] = True
            self._publish.event(self.sim.t, "world", "robot_back", f"robot {nrid} is back")
        return alive & set(self.index)

    def _loop(self) -> str:
        sc = self.cfg.scenario
        dt = sc.mission.dt_s
        mode = "realtime" if self.cfg.realtime else "lockstep"
        if self.recording is not None:
            # Its start-up (imports, the opening frame) would otherwise share the cores with
            # the first ticks: the robots are up by now, and it has been starting meanwhile.
            self.recording.wait_ready()
        self._publish.refresh()  # the observers waited for get the first tick's truth too
        scans = self.sim.scan()
        if self.resumed:
            text = f"resumed from the checkpoint at tick {self.sim.tick} (t = {self.sim.t:.1f} s)"
            self._publish.event(self.sim.t, "world", "resumed", text)
        last_cmd_wall = dict.fromkeys(self.index, time.monotonic())
        held_since: float | None = None
        blocked_since: float | None = None
        period = dt / max(self.cfg.speed, 1e-6)
        next_wall = time.monotonic()
        live = self._live()
        started_at = self._publish_tick(live, scans, dt, mode)
        self._publish_sensors(live & self.cfg.sensors_last, scans)
        published_at = time.monotonic()  # every sensors message of the tick is out
        while not self.stop_requested.is_set():
            tick = self.sim.tick
            if self.cfg.realtime:
                next_wall += period
                if started_at > next_wall:
                    self.stats["missed_ticks"] += 1  # this tick started after its slot ended
                self._collect_until(next_wall, tick, live, last_cmd_wall, lockstep=False)
                now = time.monotonic()
                for nrid, seen in last_cmd_wall.items():
                    if now - seen > self.cfg.stale_cmd_s:
                        self.sim.set_wheels(nrid, 0.0, 0.0)
            else:
                answered = self._collect_until(
                    time.monotonic() + self.cfg.cmd_timeout_s,
                    tick,
                    live,
                    last_cmd_wall,
                    lockstep=True,
                )
                if answered is not None:
                    self.stats["round_trip_s"].append(answered - published_at)
                for nrid in live - self._answered:
                    self.sim.set_wheels(nrid, 0.0, 0.0)  # no command for this tick: stop
            for nrid in self.dead:
                self.sim.set_wheels(nrid, 0.0, 0.0)
            result = self.sim.step()
            self.encoder = result.encoder_ticks
            scans = result.scans
            for kind, a, b in result.new_collisions:
                what = (
                    f"robot {a} hit an obstacle"
                    if kind == "robot_obstacle"
                    else (f"robots {a} and {b} touched")
                )
                self._publish.event(result.t, "world", "collision", what)
            with self.inbox.lock:
                formation = self.inbox.formation
            self.recorder.tick(self.sim, formation, live)
            self._checkpoint()
            ending = None
            if self.recorder.mission_done(self.sim, formation, live):
                held_since = result.t if held_since is None else held_since
                if result.t - held_since >= END_HOLD_S:
                    ending = "goal reached"
            else:
                held_since = None
            if formation is not None and formation.sigma == -1 and formation.stopped:
                blocked_since = result.t if blocked_since is None else blocked_since
                if ending is None and result.t - blocked_since >= BLOCKED_HOLD_S:
                    ending = (
                        formation.reason
                        if formation.reason.startswith("blocked")
                        else (f"blocked: {formation.reason}")
                    )
            else:
                blocked_since = None
            if ending is None and result.t >= sc.duration_s:
                ending = f"duration {sc.duration_s:.0f} s exceeded"
            stepped_live, live = live, self._live()
            if ending is None and not live:
                live = self._await_a_robot(ALL_LOST_HOLD_S)
                if not live:
                    ending = "all robots lost"
                next_wall = time.monotonic()  # realtime: the clock goes on from now
            # The next tick starts here (unless this step was the last), before the recording
            # frame and the truth message: those only observe, and the robots compute meanwhile.
            if ending is None:
                started_at = self._publish_tick(live, scans, dt, mode)
            if self.recording is not None:
                self.recording.tick(self.sim, formation, stepped_live, scans, self.inbox.events)
            if self._publish.truth_observed():  # built only for someone (see _Publishers)
                self._publish.truth(
                    TruthMsg(
                        result.tick,
                        result.t,
                        tuple(self.index),
                        self.sim.poses.copy(),
                        tuple(bool(a) for a in self.sim.alive),
                        int(self.sim.collisions["robot_obstacle"]),
                        int(self.sim.collisions["robot_robot"]),
                    )
                )
            if ending is not None:
                return ending
            self._publish_sensors(live & self.cfg.sensors_last, scans)
            published_at = time.monotonic()
        return "interrupted"

    def _await_a_robot(self, hold_s: float) -> set[int]:
        """With every robot lost, wait (wall time, not stepping) up to `hold_s` for one to be
        live again; returns who is live then (empty: none came back, or a stop request)."""
        deadline = time.monotonic() + hold_s
        while not self.stop_requested.is_set():
            live = self._live()
            remaining = deadline - time.monotonic()
            if live or remaining <= 0:
                return live
            self.inbox.alive_changed.wait(min(remaining, 0.1))
            self.inbox.alive_changed.clear()
        return set()

    def _publish_tick(self, live: set[int], scans: np.ndarray, dt: float, mode: str) -> float:
        """Start the tick at the world's state: the clock, then the sensors of every live robot
        not in `sensors_last`; returns when (monotonic) the tick started.

        Called after the checkpoint of that state (a resumed world continues from where the
        robots' odometry is) and before the tick's recording frame and truth message. The
        robots of `sensors_last` get theirs after those (`_publish_sensors`): pinned to the
        world's core, they could not compute before the world waits anyway, and the robots on
        the other cores start sooner (docs/decisions.md, "A tick starts as soon as its state
        is checkpointed")."""
        tick, t = self.sim.tick, self.sim.t
        with self.inbox.lock:  # before the sensors go out: an answer may beat us back
            self.inbox.awaited_tick, self.inbox.awaited = tick, set(live)
        if self._publish.clock_observed():
            self._publish.clock(ClockMsg(tick, t, dt, mode))
        self._publish_sensors(live - self.cfg.sensors_last, scans)
        return time.monotonic()

    def _publish_sensors(self, nrids: set[int], scans: np.ndarray) -> None:
        if not nrids:
            return
        tick, t = self.sim.tick, self.sim.t
        # Python ints, and one float32 copy of these robots' rows (a tick's two calls convert
        # each row once): numpy scalars and a copy per robot were a third of this.
        ticks, counts = self.encoder.tolist(), self.sim.encoder_count.tolist()
        order = sorted(nrids)
        rows = [self.index[n] for n in order]
        ranges = scans[rows].astype(np.float32)
        for k, (nrid, i) in enumerate(zip(order, rows, strict=True)):
            (n_l, n_r), (c_l, c_r) = ticks[i], counts[i]
            self._publish.sensors(SensorsMsg(nrid, tick, t, n_l, n_r, ranges[k], c_l, c_r))

    def _note_seq(self, msg: CmdMsg) -> None:
        """Track each robot's command sequence; after a resume, record how far it moved on:
        a robot that acted while the world was gone would show a gap of more than one step."""
        if self._seq_at_resume is not None and msg.nrid in self._seq_at_resume:
            before = self._seq_at_resume.pop(msg.nrid)
            self.resumed[-1].setdefault("cmd_seq_gap", {})[str(msg.nrid)] = msg.seq - before
        self.last_cmd_seq[msg.nrid] = msg.seq

    def _collect_until(
        self,
        deadline: float,
        tick: int,
        live: set[int],
        last_cmd_wall: dict[int, float],
        *,
        lockstep: bool,
    ) -> float | None:
        """Apply commands as they arrive; in lockstep stop as soon as every live robot answered.

        Returns when (monotonic) the last live robot answered this tick, None if one did not.
        """
        ib = self.inbox
        waiting = set(live)
        self._answered = set()
        last = None
        while True:
            with ib.lock:
                arrived, ib.cmds = ib.cmds, []
            for msg, seen in arrived:
                if msg.tick > tick or msg.tick < self._applied_tick.get(msg.nrid, -1):
                    # For a tick not given yet, or older than the robot's command last
                    # applied: no robot sends either, a replay or a forgery does (in
                    # realtime, where a late command still counts, it would steer a robot).
                    # A second one for the tick last applied is let through: the robot's own
                    # may follow a stranger's (swarm.guard.OPEN_NETWORK_LIMITS).
                    self.inbox.reject(
                        "cmd", DecodeError(f"cmd of nRID {msg.nrid} for tick {msg.tick} at {tick}")
                    )
                    continue
                if msg.tick != tick:
                    self.stats["late_cmds"] += 1
                    if lockstep:
                        continue  # a late answer to an earlier tick: stale
                self._applied_tick[msg.nrid] = msg.tick
                last = seen
                self.sim.set_wheels(msg.nrid, msg.w_left, msg.w_right)
                last_cmd_wall[msg.nrid] = seen
                waiting.discard(msg.nrid)
                self._answered.add(msg.nrid)
                self._note_seq(msg)
            if lockstep:
                with ib.lock:
                    waiting &= ib.alive  # a robot whose token went mid-tick is not waited for
                if not waiting:
                    return last
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            # Woken once, by the last awaited command or a token going (in lockstep the short
            # timeout is only a safety net; in realtime the tick ends at its deadline).
            ib.cmds_ready.wait(min(remaining, LOSS_POLL_S) if lockstep else remaining)


class _CheckpointCache:
    """The checkpoint's parts that rarely change, serialised once: each event's JSON (events
    are only appended), and the formation state's base64 (until the state changes)."""

    def __init__(self) -> None:
        # name -> (the list, JSON of each of its items so far): lists only appended to
        self._lists: dict[str, tuple[list, list[bytes]]] = {}
        self._formation: tuple[FormationMsg | None, str | None] = (None, None)

    def list_json(
        self,
        name: str,
        items: list,
        to_json: Callable[[Any], Any] = lambda item: item,
        keep: int | None = None,
    ) -> bytes:
        """JSON array of the last `keep` (all if None) of `items`, a list only appended to;
        each item is serialised once (`to_json` makes it JSON-able)."""
        seen, done = self._lists.get(name, (None, []))
        if items is not seen or len(items) < len(done):
            done = []  # a new list (restored): start over
        done += [_COMPACT_JSON.encode(to_json(item)).encode() for item in items[len(done) :]]
        self._lists[name] = (items, done)
        return b"[" + b",".join(done if keep is None else done[-keep:]) + b"]"

    def formation_b64(self, formation: FormationMsg | None) -> str | None:
        if formation is None:
            return None
        if self._formation[0] is not formation:
            self._formation = (formation, base64.b64encode(encode(formation)).decode())
        return self._formation[1]


class CheckpointFile:
    """The world's per-tick state in a run folder, surviving a process killed at any instant.

    Two slot files (CHECKPOINT_SLOTS) are written in turn, each in place with one pwrite,
    padded with spaces (JSON allows them) to its length so that no stale tail remains. A slot
    is ``{"seq":N,"crc32":C,"state":STATE}``, C the CRC-32 of STATE's bytes: a write torn by a
    kill fails the check, and the other slot still holds the state before it. No file is
    created or renamed after the first two writes (a rename cost 0.2-0.6 ms a tick, measured),
    whatever the state's size. Neither slot is fsynced: a power loss of the host may lose
    them, a process crash never. `read_checkpoint` returns the newest whole state.
    """

    def __init__(self, run_dir: Path) -> None:
        self.paths = tuple(run_dir / name for name in CHECKPOINT_SLOTS)
        self._fds: list[int | None] = [None, None]
        self._lens = [0, 0]  # [bytes] of each slot as last written
        self._seq = 0

    def write(self, state: bytes) -> None:
        """Write `state` (JSON bytes of an object) to the older slot."""
        self._seq += 1
        slot = self._seq % 2
        fd = self._fds[slot]
        if fd is None:
            fd = os.open(self.paths[slot], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            self._fds[slot] = fd
        data = b'{"seq":%d,"crc32":%d,"state":%s}' % (self._seq, zlib.crc32(state), state)
        os.pwrite(fd, data.ljust(self._lens[slot]), 0)
        self._lens[slot] = max(self._lens[slot], len(data))

    def close(self) -> None:
        for i, fd in enumerate(self._fds):
            if fd is not None:
                os.close(fd)
                self._fds[i] = None


class HistoryLog:
    """The per-tick history the report is made of, appended to a file tick by tick: the
    checkpoint's copy of it, for `swarm world --resume`.

    A header (HISTORY_MAGIC and the row width), then one row of float64 per tick
    (`RunRecorder.history_rows`). Each tick appends its row with one write, where a whole
    history rewritten every 50 ticks (an npz) cost more the longer the run, and lost up to 49
    ticks on a resume. A row torn by a kill is ignored by `read_history`.
    """

    def __init__(self, path: Path, keep_rows: int | None = None) -> None:
        self.path = path
        self.written = keep_rows or 0  # rows of the recorder already in the file
        self._fd: int | None = None
        self._keep_rows = keep_rows  # on a resume: truncate the file to this many rows first

    def append(self, recorder: RunRecorder) -> None:
        rows = recorder.history_rows(self.written)
        if self._fd is None:
            self._open(recorder.row_width)
        if len(rows):
            os.write(self._fd, rows.astype("<f8").tobytes())  # type: ignore[arg-type]
            self.written += len(rows)

    def _open(self, width: int) -> None:
        header = HISTORY_MAGIC + struct.pack("<q", width)
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT, 0o644)
        if self._keep_rows is None:
            os.ftruncate(fd, 0)
            os.write(fd, header)
        else:
            os.ftruncate(fd, len(header) + self._keep_rows * width * 8)
        os.lseek(fd, 0, os.SEEK_END)
        self._fd = fd

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


HISTORY_MAGIC = b"swarm-history-1\n"


def read_history(path: Path, width: int, up_to_t: float) -> np.ndarray:
    """The rows of a HistoryLog file up to simulated time `up_to_t` (none if no such file)."""
    empty = np.empty((0, width))
    try:
        data = path.read_bytes()
    except OSError:
        return empty
    head = len(HISTORY_MAGIC) + 8
    if len(data) < head or not data.startswith(HISTORY_MAGIC):
        return empty
    (stored,) = struct.unpack("<q", data[len(HISTORY_MAGIC) : head])
    if stored != width:
        raise ResumeError(f"{path}: history rows of {stored} values, expected {width}")
    whole = (len(data) - head) // (8 * width)  # a torn last row is left out
    rows = np.frombuffer(data, dtype="<f8", count=whole * width, offset=head).reshape(-1, width)
    return rows[rows[:, 0] <= up_to_t + 1e-9].copy()


_SLOT_HEAD = re.compile(rb'\A\{"seq":(\d+),"crc32":(\d+),"state":')


def _read_slot(path: Path) -> tuple[int, dict] | None:
    """(sequence number, state) of one slot, None if missing, torn or not a checkpoint."""
    try:
        data = path.read_bytes().rstrip()
    except OSError:
        return None
    head = _SLOT_HEAD.match(data)
    if head is None or not data.endswith(b"}"):
        return None
    state = data[head.end() : -1]
    if zlib.crc32(state) != int(head.group(2)):
        return None
    try:
        parsed = json.loads(state)
    except ValueError:
        return None
    return (int(head.group(1)), parsed) if isinstance(parsed, dict) else None


def read_checkpoint(run_dir: Path) -> dict:
    """The newest whole state `CheckpointFile` left in `run_dir`; ResumeError if none."""
    slots = [s for s in (_read_slot(run_dir / name) for name in CHECKPOINT_SLOTS) if s]
    if not slots:
        names = " or ".join(CHECKPOINT_SLOTS)
        raise ResumeError(f"{run_dir}: no whole checkpoint ({names})")
    return max(slots, key=lambda s: s[0])[1]


class ResumeError(RuntimeError):
    """The run folder has no usable checkpoint to resume from."""


class _Publishers:
    """Declared publishers: sensors and truth drop under congestion (newest wins).

    The clock and the truth go out every tick, but only where a subscriber matches them
    (`clock_observed`, `truth_observed`), and a run nobody watches does not build, encode and
    drop two messages a tick (~30 µs of the world's tick in `benchmarks/bench_mission.py`,
    docs/decisions.md). Whether one matches is kept by a matching listener of each publisher
    (Zenoh calls it when the answer changes, about a millisecond after its routing knows):
    asking the matching status itself cost ~9 µs a tick on the world's cold caches.
    `refresh` reads the status itself, as `truth_matched` does, for the waits before the first
    tick.
    """

    def __init__(self, session: zenoh.Session, keys: Keys, nrids: tuple[int, ...]) -> None:
        drop = zenoh.CongestionControl.DROP
        self._sensors = {
            n: session.declare_publisher(keys.sensors(n), congestion_control=drop) for n in nrids
        }
        self._clock = session.declare_publisher(keys.clock, congestion_control=drop)
        self._truth = session.declare_publisher(keys.truth, congestion_control=drop)
        self._events = session.declare_publisher(keys.events)
        self._observed = {"clock": False, "truth": False}
        self._listeners = [
            pub.declare_matching_listener(direct(functools.partial(self._on_matching, name)))
            for name, pub in (("clock", self._clock), ("truth", self._truth))
        ]
        self.refresh()

    def _on_matching(self, name: str, status: zenoh.MatchingStatus) -> None:
        self._observed[name] = bool(status.matching)

    def refresh(self) -> None:
        """Both answers from the matching status itself (a listener's may lag by a moment)."""
        self._observed["clock"] = bool(self._clock.matching_status.matching)
        self._observed["truth"] = self.truth_matched()

    def sensors(self, msg: SensorsMsg) -> None:
        self._sensors[msg.nrid].put(encode(msg))

    def clock(self, msg: ClockMsg) -> None:
        self._clock.put(encode(msg))

    def truth(self, msg: TruthMsg) -> None:
        self._truth.put(encode(msg))

    def truth_matched(self) -> bool:
        """Whether a subscriber of the truth is known to this session, asked of Zenoh now."""
        return bool(self._truth.matching_status.matching)

    def truth_observed(self) -> bool:
        """Whether a subscriber of the truth is known to this session (as last told)."""
        return self._observed["truth"]

    def clock_observed(self) -> bool:
        """Whether a subscriber of the clock is known to this session (as last told)."""
        return self._observed["clock"]

    def event(self, t: float, source: str, kind: str, text: str) -> None:
        log.info("%s: %s", kind, text)
        self._events.put(encode(EventMsg(t, source, kind, text)))


KERNELS = (
    "sim_world._lidar_kernel",
    "sim_world._physics_kernel",
    "agents._avoidance_kernel",
    "swarm._perception_kernel",
    "swarm._wire_kernel",
)


def missing_kernels() -> list[str]:
    """The optional C kernels (setup.py) this install did not build."""
    return [name for name in KERNELS if importlib.util.find_spec(name) is None]


def kernels_note() -> str | None:
    """What the world's log and `swarm up` say when this install built only some of the C
    kernels, or none; None when it built them all."""
    missing = missing_kernels()
    if not missing:
        return None
    return (
        f"C kernels not built ({', '.join(missing)}): their numpy or Python code runs instead, "
        "the same results more slowly; with a C compiler, reinstall (pip install -e .) to build "
        "them"
    )


def install_stop_handlers(stop: Callable[[str], None]) -> None:
    """SIGINT and SIGTERM end the run cleanly: the report is still written."""

    def handler(signum: int, _frame: object) -> None:
        stop(signal.Signals(signum).name)

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def run_world(cfg: WorldConfig) -> int:
    world = WorldProcess(cfg)

    def stop(why: str) -> None:
        world.stop_reason = why
        world.stop_requested.set()

    install_stop_handlers(stop)
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    (cfg.out_dir / "scenario.json").write_text(
        json.dumps({"name": cfg.scenario.name, "path": str(cfg.scenario.path)}, indent=2)
    )
    return world.run()
