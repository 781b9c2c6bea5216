"""The robot process (`swarm robot --nrid N`): one Zenoh session, one robot.

It asks the world's queryable for its parameters and mission, declares its liveliness token,
then answers every sensor message with a pose and a wheel command (DESIGN.md §5-6). Bad
messages are dropped and counted; they never crash the process or move the robot.

Malformed payloads fail `swarm.messages.decode`; well-formed ones that cannot be right on an
open network fail the checks of `swarm.guard`. Both are counted per reason
(``<key>_malformed`` or a reason of `swarm.guard.REASONS`), logged at a bounded rate, logged
once more at exit, and published on the events key as an `EventMsg` of kind ``rejected``
whose text is the counters as one JSON line (at most every REJECT_REPORT_S of simulated time,
only when they changed, and at exit): the world keeps them in the run's ``events.jsonl``.

Queries (the mission, the formation state) ask every queryable and keep every reply
(``QueryTarget.ALL``, no consolidation): with zenoh's defaults one "complete" queryable of a
stranger would be the only one asked. Two different well-formed missions are a conflict: the
robot retries, and fails rather than fly a mission it cannot trust.
"""

from __future__ import annotations

import collections
import faulthandler
import functools
import json
import logging
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import zenoh

from agents.brain import RobotBrain, TickOutput
from agents.resume import MESH_FORM_S, RESUME_GAP_S, ResumeGrace
from swarm.guard import FormationGuard, PoseGuard, RejectCounter, SensorsGuard, source_key
from swarm.keys import Keys, nrid_from_key
from swarm.kinematics import Pose2D
from swarm.messages import (
    CmdMsg,
    DecodeError,
    EventMsg,
    FormationMsg,
    MissionMsg,
    PoseMsg,
    SensorsMsg,
    decode,
    encode,
)
from swarm.params import Mission
from swarm.strategy import ENUMERATE_MAX
from swarm.transport import ZenohOptions, direct, open_session

log = logging.getLogger("swarm.robot")

MISSION_RETRY_S = 0.1  # [s] between queries while the world is not up yet
FORMATION_QUERY_S = 0.5  # [s] at most, for the formation state after such a gap
IDLE_DRAIN_S = 0.05  # [s] while no sensors come, the mailboxes are still emptied this often
SENSORS_QUEUE = 64  # sensor messages waiting for the tick's thread; beyond, they are dropped
MAILBOX = 1024  # samples a mailbox holds between two drains; beyond, the oldest are dropped
POSE_KEEP_S = 5.0  # [s] wall clock a pose subscription outlives the need for it
REJECT_REPORT_S = 2.0  # [s] simulated, at most this often: the rejected counters as an event
RECENT_FORMATIONS = 16  # formation payloads remembered: our own puts (a subscriber hears
# them back) and states already accepted (the same state by put and by query reply)


def _preload_leading(done: threading.Event) -> None:
    """Import what leading a large team needs (scipy.optimize, ~45 MB and ~0.3 s) ahead of a
    take-over; teams of up to ENUMERATE_MAX + 1 robots never need it."""
    done.set()
    import scipy.optimize  # noqa: F401


class Planner:
    """Runs the leader's after-command work (`RobotBrain.plan` and what it publishes) on a
    thread of its own at the lowest CPU priority, raised to normal while the tick waits for it.

    The plan steers the next tick, not this one, so it has until the next sensors come. At
    normal priority it would share a core with the followers still computing this tick's
    commands and delay the tick's end; at nice 19 it takes the core once they are done (the
    world then steps, so there is time). When the next sensors come before it is over, the
    tick cannot go on without it, and at nice 19 it would wait for every follower on the core
    to finish first: `wait(needed=True)` then gives it normal priority (where the OS lets a
    process raise a thread's priority: root, or CAP_SYS_NICE; elsewhere it stays at 19).
    """

    def __init__(self, name: str) -> None:
        self._tid: list[int] = []  # the planner thread's native id, once it runs
        self._pool = ThreadPoolExecutor(1, thread_name_prefix=name, initializer=self._start_thread)
        self._pending: Future | None = None
        self._raised = False
        self._may_raise = sys.platform.startswith("linux") and hasattr(os, "setpriority")

    def _start_thread(self) -> None:
        self._tid.append(threading.get_native_id())
        lowest_priority()

    def submit(self, work: Callable[[], None]) -> None:
        """Run `work` on the planner thread; the previous work must be over (`wait`)."""
        if self._raised:
            self._set_nice(LOWEST_NICE)
            self._raised = False
        self._pending = self._pool.submit(work)

    def wait(self, needed: bool = False) -> None:
        """Until the submitted work is over; re-raises what it raised (once). `needed`: the
        tick waits for it now, so it runs at normal priority until the next `submit`."""
        pending, self._pending = self._pending, None
        if pending is None:
            return
        if needed and not pending.done() and self._may_raise and self._tid:
            self._raised = self._set_nice(0)
        pending.result()

    def _set_nice(self, nice: int) -> bool:
        try:
            os.setpriority(os.PRIO_PROCESS, self._tid[0], nice)
        except OSError as err:  # not allowed to raise a priority here: keep nice 19
            log.info("planner priority unchanged: %s", err)
            self._may_raise = False
            return False
        return True

    def close(self) -> None:
        self._pool.shutdown(wait=True)


LOWEST_NICE = 19
STOP_TRACE_AFTER_S = 3.0  # [s] after SIGTERM/SIGINT: every thread's stack to stderr
# [s] how long a thread waits for the GIL before it asks the holder to let go (CPython's
# default is 5 ms). The leader's planner holds the GIL for its 0.5-3 ms plan; the next tick's
# sensors callback then waited up to 5 ms to start (docs/decisions.md, "A robot's threads
# hand the GIL over within 0.5 ms").
GIL_SWITCH_S = 0.0005


def lowest_priority() -> None:
    """Nice 19 for the calling thread (Linux: the nice value is per thread; elsewhere this
    is the whole process, so it is left alone there)."""
    if sys.platform.startswith("linux") and hasattr(os, "setpriority"):
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), LOWEST_NICE)
        except OSError as err:  # a sandbox may forbid it; the plan then runs at normal priority
            log.info("planner priority unchanged: %s", err)


class TickHandOff:
    """Runs each tick on the thread that brought its sensors (a Zenoh thread), one at a time.

    Handing the sensors to a thread of our own cost the tick a wake-up and a GIL hand-over on
    its critical path (docs/decisions.md, "A tick runs where its sensors arrive"). Sensors that
    come while a tick is under way, on whichever thread, wait here (up to `capacity`; beyond,
    `on_full` is told and they are dropped), and the thread of that tick runs the next tick on
    all of them at once when it is done: `tick` gets them in order, acts on the newest and
    dead-reckons through the others (in realtime a robot acts on the latest state, but every
    step's encoder ticks count). Every holder of `lock` calls `pump` after releasing it.
    Sensors for which `must_wait()` holds (the robot was away: it must ask for the formation
    state first, a blocking query that must not run on a Zenoh thread) go to `to_main`
    instead. An exception of a tick here goes to `on_error`, which must end the process: it
    would otherwise be lost in Zenoh's callback.
    """

    def __init__(
        self,
        tick: Callable[[list[SensorsMsg]], None],
        must_wait: Callable[[], bool],
        to_main: Callable[[SensorsMsg], None],
        on_error: Callable[[BaseException], None],
        stopped: Callable[[], bool],
        capacity: int = SENSORS_QUEUE,
        on_full: Callable[[], None] = lambda: None,
    ) -> None:
        self.lock = threading.Lock()
        self._tick, self._must_wait, self._to_main = tick, must_wait, to_main
        self._on_error, self._stopped = on_error, stopped
        self._capacity, self._on_full = capacity, on_full
        self._left: list[SensorsMsg] = []

    def offer(self, sensors: SensorsMsg) -> None:
        """New sensors, on the thread that received them: tick now, or leave them."""
        if len(self._left) >= self._capacity:
            self._on_full()
            return
        self._left.append(sensors)
        self.pump()

    def take_left(self) -> list[SensorsMsg]:
        """The sensors left here, oldest first (lock held); none are left after."""
        left, self._left = self._left, []
        return left

    def run_left(self) -> None:
        """The ticks of the sensors left here (lock held)."""
        while self._left and not self._stopped():
            batch = self.take_left()
            if self._must_wait():
                for sensors in batch:
                    self._to_main(sensors)
                return
            self._tick(batch)

    def pump(self) -> None:
        """Run the sensors left here unless a tick is under way (its thread then does)."""
        while self._left and not self._stopped():
            if not self.lock.acquire(blocking=False):
                return
            try:
                self.run_left()
            except BaseException as err:  # handed on to on_error, never swallowed
                self._on_error(err)
                return
            finally:
                self.lock.release()


class RobotError(RuntimeError):
    """A robot cannot start (for example, no world answered); exit code 1."""


@dataclass
class _Inbox:
    # C-implemented, no Condition to take at each put and get: the tick's own hand-off. None
    # is no sensors but a wake-up (`RobotProcess.request_stop`).
    sensors: queue.SimpleQueue[SensorsMsg | None] = field(default_factory=queue.SimpleQueue)
    peers: dict[int, PoseMsg] = field(default_factory=dict)
    heard: dict[int, float] = field(default_factory=dict)  # wall clock of the newest pose
    alive: set[int] = field(default_factory=set)
    formations: list[FormationMsg] = field(default_factory=list)
    counter: RejectCounter = field(default_factory=RejectCounter)
    lock: threading.Lock = field(default_factory=threading.Lock)
    obeyed_epoch: int = 0  # the epoch the brain obeys (updated every tick)
    now_t: float | None = None  # [s] newest simulated time known (own sensors, peers' poses)
    own_formations: collections.deque = field(
        default_factory=lambda: collections.deque(maxlen=RECENT_FORMATIONS)
    )
    seen_formations: collections.deque = field(
        default_factory=lambda: collections.deque(maxlen=RECENT_FORMATIONS)
    )

    @property
    def rejected(self) -> dict[str, int]:
        with self.lock:
            return dict(self.counter.counts)

    def reject(self, reason: str, err: Exception | str) -> None:
        """Count one dropped message; logs the 1st, 2nd, 4th, 8th... of each reason."""
        with self.lock:
            n = self.counter.add(reason)
        if n & (n - 1) == 0:
            log.warning("dropped %s message (%d so far): %s", reason, n, err)


def query_all(session: zenoh.Session, key: str, timeout_s: float) -> list[bytes]:
    """Payloads of every reply from every queryable on `key` (no consolidation)."""
    out = []
    for reply in session.get(
        key,
        target=zenoh.QueryTarget.ALL,
        consolidation=zenoh.ConsolidationMode.NONE,
        timeout=timeout_s,
    ):
        if reply.ok is not None:
            out.append(reply.ok.payload.to_bytes())
    return out


def fetch_mission(
    session: zenoh.Session, keys: Keys, timeout_s: float, inbox: _Inbox | None = None
) -> Mission:
    """Ask the world's queryable for the mission, retrying until `timeout_s` runs out.

    Malformed replies are counted (``mission_malformed``) and skipped; two different
    well-formed missions (``mission_conflict``) are not trusted: ask again.
    """
    inbox = inbox if inbox is not None else _Inbox()
    deadline = time.monotonic() + timeout_s
    last = "no reply"
    while time.monotonic() < deadline:
        found: dict[bytes, Mission] = {}
        for payload in query_all(session, keys.mission, min(2.0, timeout_s)):
            try:
                mission = decode(MissionMsg, payload).mission
            except DecodeError as err:
                inbox.reject("mission_malformed", err)
                last = str(err)
                continue
            found.setdefault(encode(MissionMsg(mission)), mission)
        if len(found) == 1:
            return next(iter(found.values()))
        if len(found) > 1:
            last = f"{len(found)} different missions offered"
            inbox.reject("mission_conflict", last)
        time.sleep(MISSION_RETRY_S)
    raise RobotError(f"no world answered on {keys.mission} within {timeout_s:.0f} s ({last})")


class PoseMailboxes:
    """The pose subscriptions of one robot: everybody's (one wildcard), or one per nRID.

    Every robot hearing every pose each tick is N² deliveries a tick; a follower only needs
    the poses `RobotBrain.heard_poses` names. The leader and the robot next in line hear
    everybody, and a robot that once did keeps doing so (no switch back, so no sample is ever
    delivered twice). A per-nRID subscription outlives the need for it by POSE_KEEP_S (the
    chain changes back and forth with the strategy); when it goes, that robot's pose is
    forgotten, so that it counts as live by its token rather than lost by a stale pose.
    """

    def __init__(self, session: zenoh.Session, keys: Keys, capacity: int) -> None:
        self.session, self.keys, self.capacity = session, keys, capacity
        self.everybody: zenoh.Subscriber | None = None
        self.single: dict[int, zenoh.Subscriber] = {}
        self.wanted_at: dict[int, float] = {}

    def subscribers(self) -> list[zenoh.Subscriber]:
        return [self.everybody] if self.everybody is not None else list(self.single.values())

    def want(self, nrids: frozenset[int] | None, now: float, drain: Callable[[], None]) -> set[int]:
        """Hear `nrids` (None: everybody) from now on; returns the nRIDs no longer heard."""
        ring = zenoh.handlers.RingChannel
        if self.everybody is not None:
            return set()
        if nrids is None:
            drain()  # what the single subscriptions hold, before they go
            for sub in self.single.values():
                sub.undeclare()
            self.single.clear()
            # not our own poses: the brain skips them, and a delivery back costs a decode
            self.everybody = self.session.declare_subscriber(
                self.keys.all_poses, ring(self.capacity), allowed_origin=zenoh.Locality.REMOTE
            )
            return set()
        for n in nrids:
            self.wanted_at[n] = now
            if n not in self.single:
                self.single[n] = self.session.declare_subscriber(
                    self.keys.pose(n), ring(self.capacity)
                )
        gone = {n for n in self.single if now - self.wanted_at[n] > POSE_KEEP_S}
        if gone:
            drain()
            for n in gone:
                self.single.pop(n).undeclare()
                del self.wanted_at[n]
        return gone

    def close(self) -> None:
        for sub in self.subscribers():
            sub.undeclare()
        self.everybody, self.single = None, {}


class RobotProcess:
    def __init__(self, nrid: int, opts: ZenohOptions, mission_timeout_s: float = 30.0) -> None:
        self.nrid = nrid
        self.opts = opts
        self.keys = Keys(opts.swarm_id)
        self.inbox = _Inbox()
        self.grace = ResumeGrace(nrid)
        self.stop = threading.Event()
        self.mission_timeout_s = mission_timeout_s
        self._mailboxes: list[tuple[zenoh.Subscriber, Callable[[zenoh.Sample], None]]] = []
        self._poses: PoseMailboxes | None = None
        # Once the main loop has run its first tick: the tick on the thread that brings the
        # sensors (`_on_sensors`); before, and after the loop, the sensors wait in the queue.
        self._tick_here: Callable[[SensorsMsg], None] | None = None
        self._tick_error: BaseException | None = None
        # set up in run(), once the mission is known, before any subscriber is declared
        self.pose_guard: PoseGuard
        self.sensors_guard: SensorsGuard
        self.formation_guard: FormationGuard

    def request_stop(self) -> None:
        """End the main loop (the signal handlers call this)."""
        self.stop.set()
        # Wake the loop's SimpleQueue.get too. On CPython 3.11, a get(timeout) that a signal
        # handler interrupts and that is past its deadline when the handler returns then
        # waits for the next put without limit: after the world has gone, forever (the robot
        # ignored SIGTERM in tests/lan; tests/agents/test_stop_handlers.py).
        self.inbox.sensors.put(None)

    # -- callbacks (Zenoh threads) -------------------------------------------------------
    def _on_sensors(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(SensorsMsg, sample.payload.to_bytes())
        except DecodeError as err:
            self.inbox.reject("sensors_malformed", err)
            return
        with self.inbox.lock:
            why = self.sensors_guard.check(msg, time.monotonic())
        if why is not None:
            self.inbox.reject(why, f"sensors nRID {msg.nrid} tick {msg.tick} t {msg.t}")
            return
        tick_here = self._tick_here
        if tick_here is not None:
            tick_here(msg)
            return
        if self.inbox.sensors.qsize() >= SENSORS_QUEUE:
            self.inbox.reject("sensors_queue_full", "sensor queue full")
            return
        self.inbox.sensors.put(msg)

    def _on_pose(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(PoseMsg, sample.payload.to_bytes())
        except DecodeError as err:
            self.inbox.reject("pose_malformed", err)
            return
        key_nrid = nrid_from_key(str(sample.key_expr))
        source = source_key(sample.source_info)
        now = time.monotonic()
        with self.inbox.lock:
            why = self.pose_guard.check(msg, key_nrid, source, now)
            if why is None:
                self.inbox.peers[msg.nrid] = msg
                self.inbox.heard[msg.nrid] = now
                if msg.nrid != self.nrid and msg.nrid in self.inbox.alive:
                    t = self.inbox.now_t
                    self.inbox.now_t = msg.t if t is None else max(t, msg.t)
        if why is not None:
            self.inbox.reject(why, f"pose of nRID {msg.nrid} seq {msg.seq} on {sample.key_expr}")

    def _on_alive(self, sample: zenoh.Sample) -> None:
        nrid = nrid_from_key(str(sample.key_expr))
        if nrid is None:
            return
        with self.inbox.lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                self.inbox.alive.discard(nrid)
                if nrid != self.nrid:
                    self.pose_guard.forget(nrid)
            else:
                self.inbox.alive.add(nrid)

    def _on_formation(self, sample: zenoh.Sample) -> None:
        self._offer_formation_payload(sample.payload.to_bytes())

    def _offer_formation_payload(self, payload: bytes, *, answer: bool = False) -> None:
        """Decode and check a formation state; queue it for the brain if it passes. An
        `answer` to our query after a silence may name a leader whose token is not back yet."""
        with self.inbox.lock:
            if payload in self.inbox.own_formations or payload in self.inbox.seen_formations:
                return  # our own put heard back, or a copy of a state accepted already
        try:
            msg = decode(FormationMsg, payload)
        except DecodeError as err:
            self.inbox.reject("formation_malformed", err)
            return
        if answer and msg.leader == self.nrid:
            return  # the state we led by, held for us by a queryable: news to no one
        with self.inbox.lock:
            ib = self.inbox
            peer_epoch = max(
                (p.epoch for n, p in ib.peers.items() if n != self.nrid and n in ib.alive),
                default=0,
            )
            alive = ib.alive | self.grace.recalled
            why = self.formation_guard.check(
                msg,
                alive=(alive | {msg.leader}) if answer else alive,
                obeyed_epoch=ib.obeyed_epoch,
                peer_epoch=peer_epoch,
                now_t=ib.now_t,
            )
            if why is None:
                ib.formations.append(msg)
                ib.seen_formations.append(payload)
        if why is not None:
            self.inbox.reject(why, f"formation epoch {msg.epoch} leader {msg.leader} t {msg.t}")

    def _drain(self) -> None:
        """Handle what the mailboxes collected since the last drain, on this thread.

        Poses, formation states and liveliness changes wait in Zenoh ring channels instead of
        running a Python callback as they arrive: the receiving thread never takes the GIL from
        the one computing the tick, and a tick reads them all at once.
        """
        boxes = list(self._mailboxes)
        if self._poses is not None:
            boxes += [(sub, self._on_pose) for sub in self._poses.subscribers()]
        for sub, handle in boxes:
            for _ in range(MAILBOX):
                sample = sub.try_recv()
                if sample is None:
                    break
                handle(sample)

    def _report_rejected(self, events_pub, t: float, *, final: bool = False) -> None:
        """Publish the counters (an EventMsg of kind "rejected") if they changed; `final`
        (at exit) also logs them, changed or not, when there are any: the log is the robot's
        own record, where an event on a flooded key may be lost on the way to the world."""
        with self.inbox.lock:
            changed = self.inbox.counter.changed
            if not (changed or final):
                return
            counts = self.inbox.counter.snapshot()
        text = json.dumps(counts, sort_keys=True, separators=(",", ":"))
        if final and counts:
            log.warning("robot %d rejected messages: %s", self.nrid, text)
        if changed:
            events_pub.put(encode(EventMsg(t, f"robot/{self.nrid}", "rejected", text)))

    def _await_peers(self, mission: Mission) -> None:
        """Wait (bounded) until the other robots' tokens are visible: the peer mesh forms by
        gossip after the world connection, and acting before it has formed would make a
        follower take the leader it cannot hear yet for lost."""
        deadline = time.monotonic() + MESH_FORM_S
        want = set(mission.nrids)
        while not self.stop.is_set() and time.monotonic() < deadline:
            self._drain()
            with self.inbox.lock:
                if want <= self.inbox.alive:
                    return
            time.sleep(0.02)  # polling mailboxes filled by Zenoh's threads
        with self.inbox.lock:
            missing = sorted(want - self.inbox.alive)
        if missing:
            log.warning("robot %d: no liveliness token yet from %s; going on", self.nrid, missing)

    def _query_formation(self, session: zenoh.Session) -> list[bytes]:
        """Every formation state the swarm's queryables hold now (bounded wait), undecoded."""
        replies = session.get(self.keys.formation, timeout=FORMATION_QUERY_S)
        return [r.ok.payload.to_bytes() for r in replies if r.ok is not None]

    # -- main ----------------------------------------------------------------------------
    def run(self) -> int:
        with open_session(self.opts) as session:
            mission = fetch_mission(session, self.keys, self.mission_timeout_s, self.inbox)
            start = mission.start_of(self.nrid)
            brain = RobotBrain(mission, self.nrid, Pose2D(start.x, start.y, start.theta))
            me = self.nrid
            drop = zenoh.CongestionControl.DROP
            pose_pub = session.declare_publisher(self.keys.pose(me), congestion_control=drop)
            self.pose_guard = PoseGuard(mission)
            # who we are on the wire: our poses carry it (see swarm.guard)
            pose_pub_id = pose_pub.id
            self.pose_guard.pin(me, f"{pose_pub_id.zid}/{pose_pub_id.eid}", time.monotonic())
            self.sensors_guard = SensorsGuard(mission, me)
            self.formation_guard = FormationGuard(mission, me)
            cmd_pub = session.declare_publisher(self.keys.cmd(me))
            formation_pub = session.declare_publisher(self.keys.formation)
            events_pub = session.declare_publisher(self.keys.events)
            ring = zenoh.handlers.RingChannel
            on_formation = self._on_formation
            self._poses = PoseMailboxes(session, self.keys, MAILBOX)
            self._poses.want(brain.heard_poses(), time.monotonic(), lambda: None)
            mailboxes = [
                (session.declare_subscriber(self.keys.formation, ring(MAILBOX)), on_formation),
                (
                    session.liveliness().declare_subscriber(
                        self.keys.all_alive, ring(MAILBOX), history=True
                    ),
                    self._on_alive,
                ),
            ]
            self._mailboxes = mailboxes
            # Sensors wake the tick: handled where they arrive, then queued for this thread.
            entities = [session.declare_subscriber(self.keys.sensors(me), direct(self._on_sensors))]
            entities += [sub for sub, _ in mailboxes]
            latest: dict[str, bytes] = {}

            def on_formation_query(query: zenoh.Query) -> None:
                if "formation" in latest:
                    query.reply(self.keys.formation, latest["formation"])

            entities.append(session.declare_queryable(self.keys.formation, on_formation_query))
            token = session.liveliness().declare_token(self.keys.alive(me))
            self._await_peers(mission)
            # A late joiner learns the current formation state before it acts (after the
            # peers' tokens are known: a state whose leader holds no token is rejected).
            self._drain()
            for payload in query_all(session, self.keys.formation, 1.0):
                self._offer_formation_payload(payload)
            log.info("robot %d up in mission %s", me, mission.name)
            last_report_t = -REJECT_REPORT_S
            t = 0.0
            last_step_wall = time.monotonic()
            preloaded = threading.Event()
            if len(mission.nrids) - 1 <= ENUMERATE_MAX:
                preloaded.set()  # slots are assigned without scipy: nothing to preload

            def after_command(out: TickOutput, t: float, report_due: bool) -> None:
                """What follows the command: the leader's plan (its decision steers the next
                tick), the formation state and events to publish, whose poses to hear."""
                planned, planned_events = brain.plan()
                formation = planned or out.formation
                if formation is not None:
                    payload = encode(formation)
                    latest["formation"] = payload
                    with self.inbox.lock:
                        self.inbox.own_formations.append(payload)
                    formation_pub.put(payload)
                for kind, text in (*out.events, *planned_events):
                    log.info("%s: %s", kind, text)
                    events_pub.put(encode(EventMsg(t, f"robot/{me}", kind, text)))
                # Whose poses to hear from the next tick on (after publishing: a new
                # subscription is a round of declarations, not for the critical path).
                gone = self._poses.want(brain.heard_poses(), time.monotonic(), self._drain)
                if gone:
                    with self.inbox.lock:
                        for n in gone:
                            self.inbox.peers.pop(n, None)
                            self.inbox.heard.pop(n, None)
                if report_due:
                    self._report_rejected(events_pub, t)

            planner = Planner(f"planner-{me}")

            def must_ask_first() -> bool:
                """A long silence (frozen, or cut off): the swarm may have moved on without
                us, so the formation state in force is asked for before acting."""
                return time.monotonic() - last_step_wall > RESUME_GAP_S and (
                    brain.formation is not None
                )

            def tick(batch: list[SensorsMsg], *, may_ask: bool) -> None:
                """One tick: the brain's act on the newest of `batch` (oldest first) after
                dead reckoning through the others, the pose and the command out, then the
                after-command work (on the planner thread for a leader)."""
                nonlocal t, last_step_wall, last_report_t
                *skipped, sensors = batch
                planner.wait(needed=True)  # the last tick's plan steers this one
                for older in skipped:  # realtime: acting on the newest, every step counts
                    brain.advance(older)
                self._drain()
                with self.inbox.lock:
                    incoming, self.inbox.formations = self.inbox.formations, []
                    peers = dict(self.inbox.peers)
                    alive = set(self.inbox.alive)
                    now = time.monotonic()
                    ages = {n: now - seen for n, seen in self.inbox.heard.items()}
                for f in incoming:
                    brain.offer_formation(f)
                if may_ask and must_ask_first():
                    self.grace.begin(sensors.tick)
                    with self.inbox.lock:  # the clock is the world's: states are this recent
                        now_t = self.inbox.now_t
                        self.inbox.now_t = sensors.t if now_t is None else max(now_t, sensors.t)
                    # The world answers too, being connected to everyone. The answers pass
                    # the formation guard as heartbeats do, but for their leader's token,
                    # which may come back after the world's link.
                    for payload in self._query_formation(session):
                        self._offer_formation_payload(payload, answer=True)
                    with self.inbox.lock:
                        answers, self.inbox.formations = self.inbox.formations, []
                    for f in answers:
                        brain.offer_formation(f)
                    # Our peers' poses are old because *we* were away: until fresh ones
                    # arrive, robots whose token is up count as live, or we would take the
                    # lead from a leader we simply have not heard since. The state in force
                    # names robots whose links to us may come back after the world's.
                    cur = brain.formation
                    members = () if cur is None else (cur.leader, *cur.matrix.nrids)
                    self.grace.start(time.monotonic(), members)
                alive, ages = self.grace.view(time.monotonic(), sensors.tick, alive, ages)
                out = brain.act(sensors, peers, alive, ages)
                last_step_wall = time.monotonic()
                if brain.next_in_line and not preloaded.is_set():
                    preload = threading.Thread(target=_preload_leading, args=(preloaded,))
                    preload.daemon = True
                    preload.start()
                t = sensors.t
                with self.inbox.lock:
                    obeyed = brain.formation
                    self.inbox.obeyed_epoch = obeyed.epoch if obeyed is not None else 0
                    now_t = self.inbox.now_t
                    self.inbox.now_t = t if now_t is None else max(now_t, t)
                # The pose before the command: the peers need it before the next tick.
                source = zenoh.SourceInfo(pose_pub_id, out.pose.seq & 0xFFFFFFFF)  # u32
                pose_pub.put(encode(out.pose), source_info=source)
                cmd_pub.put(encode(CmdMsg(me, out.pose.seq, sensors.tick, *out.wheels)))
                report_due = t - last_report_t >= REJECT_REPORT_S
                if report_due:
                    last_report_t = t
                work = functools.partial(after_command, out, t, report_due)
                if brain.plan_owed:  # the leader: at low priority (see Planner)
                    planner.submit(work)
                else:
                    work()

            def tick_failed(err: BaseException) -> None:
                self._tick_error = err
                self.request_stop()

            hand_off = TickHandOff(
                functools.partial(tick, may_ask=False),
                must_ask_first,
                self.inbox.sensors.put,
                tick_failed,
                self.stop.is_set,
                SENSORS_QUEUE,
                lambda: self.inbox.reject("sensors_queue_full", "sensors left for a tick"),
            )

            try:
                while not self.stop.is_set():
                    try:
                        sensors = self.inbox.sensors.get(timeout=IDLE_DRAIN_S)
                    except queue.Empty:
                        sensors = None
                    with hand_off.lock:
                        if sensors is None:  # no sensors, or a stop's wake-up
                            if time.monotonic() - last_step_wall >= IDLE_DRAIN_S:
                                planner.wait()  # it changes the mailboxes: over before a drain
                                self._drain()
                        else:
                            batch = [sensors]
                            while not self.inbox.sensors.empty():  # realtime: all that came
                                try:
                                    newer = self.inbox.sensors.get_nowait()
                                except queue.Empty:
                                    break
                                if newer is not None:
                                    batch.append(newer)
                            batch += hand_off.take_left()
                            tick(sorted(batch, key=lambda s: s.tick), may_ask=True)
                            # From now on the tick runs on the thread its sensors come on.
                            self._tick_here = hand_off.offer
                        hand_off.run_left()
                    hand_off.pump()
                if self._tick_error is not None:
                    raise self._tick_error
            finally:
                self._tick_here = None  # later sensors wait in the queue, never handled
                with hand_off.lock:  # a tick under way on a Zenoh thread ends first
                    planner.close()
                self._report_rejected(events_pub, t, final=True)
                token.undeclare()
                for ent in entities:
                    ent.undeclare()
                self._poses.close()
        return 0


def run_robot(nrid: int, opts: ZenohOptions, mission_timeout_s: float = 30.0) -> int:
    sys.setswitchinterval(GIL_SWITCH_S)
    proc = RobotProcess(nrid, opts, mission_timeout_s)
    install_stop_handlers(proc.request_stop)
    return proc.run()


def install_stop_handlers(
    stop: Callable[[], None], trace_after_s: float = STOP_TRACE_AFTER_S
) -> None:
    """SIGTERM and SIGINT call `stop`; if the process is still there `trace_after_s` later,
    every thread's stack goes to stderr.

    A stop that hangs (a Zenoh close, a thread that does not end) so says where, before the
    launcher's SIGKILL (TERM_GRACE_S = 5 s) leaves nothing to look at."""

    def handler(_signum: int, _frame: object) -> None:
        stop()
        faulthandler.dump_traceback_later(trace_after_s)

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
