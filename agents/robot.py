"""The robot process (`swarm robot --nrid N`): one Zenoh session, one robot.

It asks the world's queryable for its parameters and mission, declares its liveliness token,
then answers every sensor message with a pose and a wheel command (DESIGN.md §5-6). Bad
messages are dropped and counted; they never crash the process or move the robot.
"""

from __future__ import annotations

import logging
import queue
import signal
import threading
import time
from dataclasses import dataclass, field

import zenoh

from agents.brain import RobotBrain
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
from swarm.transport import ZenohOptions, open_session

log = logging.getLogger("swarm.robot")

MISSION_RETRY_S = 0.5  # [s] between queries while the world is not up yet
PEER_WAIT_S = 5.0  # [s] at most, for the other robots' tokens before acting


class RobotError(RuntimeError):
    """A robot cannot start (for example, no world answered); exit code 1."""


@dataclass
class _Inbox:
    sensors: queue.Queue = field(default_factory=lambda: queue.Queue(maxsize=64))
    peers: dict[int, PoseMsg] = field(default_factory=dict)
    heard: dict[int, float] = field(default_factory=dict)  # wall clock of the newest pose
    alive: set[int] = field(default_factory=set)
    formations: list[FormationMsg] = field(default_factory=list)
    rejected: dict[str, int] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)
    pose_writer: dict[int, str] = field(default_factory=dict)

    def reject(self, what: str, err: Exception) -> None:
        with self.lock:
            n = self.rejected.get(what, 0) + 1
            self.rejected[what] = n
        if n & (n - 1) == 0:
            log.warning("dropped malformed %s message (%d so far): %s", what, n, err)


def fetch_mission(session: zenoh.Session, keys: Keys, timeout_s: float) -> Mission:
    """Ask the world's queryable for the mission, retrying until `timeout_s` runs out."""
    deadline = time.monotonic() + timeout_s
    last = "no reply"
    while time.monotonic() < deadline:
        for reply in session.get(keys.mission, timeout=min(2.0, timeout_s)):
            if reply.ok is None:
                last = "error reply"
                continue
            try:
                return decode(MissionMsg, reply.ok.payload.to_bytes()).mission
            except DecodeError as err:
                last = str(err)
        time.sleep(MISSION_RETRY_S)
    raise RobotError(f"no world answered on {keys.mission} within {timeout_s:.0f} s ({last})")


class RobotProcess:
    def __init__(self, nrid: int, opts: ZenohOptions, mission_timeout_s: float = 30.0) -> None:
        self.nrid = nrid
        self.opts = opts
        self.keys = Keys(opts.swarm_id)
        self.inbox = _Inbox()
        self.stop = threading.Event()
        self.mission_timeout_s = mission_timeout_s

    # -- callbacks (Zenoh threads) -------------------------------------------------------
    def _on_sensors(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(SensorsMsg, sample.payload.to_bytes())
        except DecodeError as err:
            self.inbox.reject("sensors", err)
            return
        if msg.nrid != self.nrid:
            self.inbox.reject("sensors", DecodeError(f"sensors for nRID {msg.nrid}"))
            return
        try:
            self.inbox.sensors.put_nowait(msg)
        except queue.Full:
            self.inbox.reject("sensors", DecodeError("sensor queue full"))

    def _on_pose(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(PoseMsg, sample.payload.to_bytes())
        except DecodeError as err:
            self.inbox.reject("pose", err)
            return
        if nrid_from_key(str(sample.key_expr)) != msg.nrid:
            self.inbox.reject("pose", DecodeError(f"pose of {msg.nrid} on {sample.key_expr}"))
            return
        with self.inbox.lock:
            old = self.inbox.peers.get(msg.nrid)
            if old is None or msg.t >= old.t or msg.seq < 3:
                self.inbox.peers[msg.nrid] = msg
                self.inbox.heard[msg.nrid] = time.monotonic()

    def _on_alive(self, sample: zenoh.Sample) -> None:
        nrid = nrid_from_key(str(sample.key_expr))
        if nrid is None:
            return
        with self.inbox.lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                self.inbox.alive.discard(nrid)
            else:
                self.inbox.alive.add(nrid)

    def _on_formation(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(FormationMsg, sample.payload.to_bytes())
        except DecodeError as err:
            self.inbox.reject("formation", err)
            return
        with self.inbox.lock:
            self.inbox.formations.append(msg)

    def _await_peers(self, mission: Mission) -> None:
        """Wait (bounded) until the other robots' tokens are visible: the peer mesh forms by
        gossip after the world connection, and acting before it has formed would make a
        follower take the leader it cannot hear yet for lost."""
        deadline = time.monotonic() + PEER_WAIT_S
        want = set(mission.nrids)
        while not self.stop.is_set() and time.monotonic() < deadline:
            with self.inbox.lock:
                if want <= self.inbox.alive:
                    return
            time.sleep(0.02)  # polling a set filled by Zenoh's callback thread
        with self.inbox.lock:
            missing = sorted(want - self.inbox.alive)
        if missing:
            log.warning("robot %d: no liveliness token yet from %s; going on", self.nrid, missing)

    # -- main ----------------------------------------------------------------------------
    def run(self) -> int:
        with open_session(self.opts) as session:
            mission = fetch_mission(session, self.keys, self.mission_timeout_s)
            start = mission.start_of(self.nrid)
            brain = RobotBrain(mission, self.nrid, Pose2D(start.x, start.y, start.theta))
            me = self.nrid
            drop = zenoh.CongestionControl.DROP
            pose_pub = session.declare_publisher(self.keys.pose(me), congestion_control=drop)
            cmd_pub = session.declare_publisher(self.keys.cmd(me))
            formation_pub = session.declare_publisher(self.keys.formation)
            events_pub = session.declare_publisher(self.keys.events)
            entities = [
                session.declare_subscriber(self.keys.sensors(me), self._on_sensors),
                session.declare_subscriber(self.keys.all_poses, self._on_pose),
                session.declare_subscriber(self.keys.formation, self._on_formation),
                session.liveliness().declare_subscriber(
                    self.keys.all_alive, self._on_alive, history=True
                ),
            ]
            latest: dict[str, bytes] = {}

            def on_formation_query(query: zenoh.Query) -> None:
                if "formation" in latest:
                    query.reply(self.keys.formation, latest["formation"])

            entities.append(session.declare_queryable(self.keys.formation, on_formation_query))
            # A late joiner learns the current formation state before it acts.
            for reply in session.get(self.keys.formation, timeout=1.0):
                if reply.ok is not None:
                    try:
                        brain.offer_formation(decode(FormationMsg, reply.ok.payload.to_bytes()))
                    except DecodeError as err:
                        self.inbox.reject("formation", err)
            token = session.liveliness().declare_token(self.keys.alive(me))
            self._await_peers(mission)
            log.info("robot %d up in mission %s", me, mission.name)
            try:
                while not self.stop.is_set():
                    try:
                        sensors = self.inbox.sensors.get(timeout=0.2)
                    except queue.Empty:
                        continue
                    while not self.inbox.sensors.empty():  # realtime: act on the newest
                        try:
                            sensors = self.inbox.sensors.get_nowait()
                        except queue.Empty:
                            break
                    with self.inbox.lock:
                        incoming, self.inbox.formations = self.inbox.formations, []
                        peers = dict(self.inbox.peers)
                        alive = set(self.inbox.alive)
                        now = time.monotonic()
                        ages = {n: now - seen for n, seen in self.inbox.heard.items()}
                    for f in incoming:
                        brain.offer_formation(f)
                    out = brain.step(sensors, peers, alive, ages)
                    pose_pub.put(encode(out.pose))
                    cmd_pub.put(encode(CmdMsg(me, out.pose.seq, sensors.tick, *out.wheels)))
                    if out.formation is not None:
                        payload = encode(out.formation)
                        latest["formation"] = payload
                        formation_pub.put(payload)
                    for kind, text in out.events:
                        log.info("%s: %s", kind, text)
                        events_pub.put(encode(EventMsg(sensors.t, f"robot/{me}", kind, text)))
            finally:
                token.undeclare()
                for ent in entities:
                    ent.undeclare()
        return 0


def run_robot(nrid: int, opts: ZenohOptions, mission_timeout_s: float = 30.0) -> int:
    proc = RobotProcess(nrid, opts, mission_timeout_s)

    def handler(_signum: int, _frame: object) -> None:
        proc.stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return proc.run()
