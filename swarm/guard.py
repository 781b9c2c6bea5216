"""What a robot can check about incoming messages on an open network, without credentials.

The decoders of `swarm.messages` reject what is malformed. These guards reject what is
well-formed but cannot be right (DESIGN.md §5, issue 6). Each check returns None (accept) or
a short reason (reject) from `REASONS`; the caller counts the reasons, drops the message and
never lets it reach the brain, so a rejected message never crashes a process or moves a robot.
The guards are plain state over plain values (no Zenoh, no clocks: wall times are passed in), so
they are unit-tested directly.

Who published a pose. A Zenoh sample carries no authenticated sender: ``sample.source_info``
is whatever the publisher chose to attach (None by default). Robots attach their pose
publisher's `EntityGlobalId` (zid + entity id) and the pose seq; `PoseGuard` pins each nRID to
the first source seen while that nRID's liveliness token is up and rejects poses of that nRID
from any other source ("a second publisher"), and poses from the owner whose seq does not grow
(replays, or two interleaved streams under one id). A pose without source_info is source None:
it is pinned like any other, so a robot implementation that attaches nothing still works, and
two such streams for one nRID are caught by the seq rule. This is a claim, not a proof: see
`OPEN_NETWORK_LIMITS`.

Rules and constants (each rejection names one reason):

========================== =====================================================================
reason                     rejected when
========================== =====================================================================
pose_wrong_key             the pose's nRID is not the nRID of its key
pose_unknown_nrid          the nRID is not one of the mission's robots
pose_implausible           |v| > 1.5 v_max + 0.05 m/s or |omega| > 1.5 (max turn rate) + 0.05
pose_second_publisher      the nRID is owned by another source (owner's token up, heard within
                           OWNER_SILENT_S wall seconds)
pose_replay                from the owner, seq not greater than the newest seq accepted
sensors_wrong_nrid         a sensor message for another nRID
sensors_bad_time           t != tick * dt (the world's clock is t = tick * dt)
sensors_implausible        encoder ticks beyond what the wheel limit allows in one step (x1.5
                           + 2), or a scan with the wrong beam count or ranges beyond range_m
sensors_replay             tick not greater than the newest tick accepted
sensors_tick_jump          tick more than MAX_TICK_JUMP ahead while the stream is live; a jump
                           is accepted only as a continued stream (two consecutive ticks) after
                           SENSORS_RESYNC_S wall seconds without an accepted message
formation_leader_not_alive the leader nRID holds no liveliness token
formation_unknown_leader   the leader is not one of the mission's robots
formation_foreign_nrid     the matrix or nominal formation names a robot outside the mission
formation_wrong_goal       the goal is not the mission's goal
formation_claims_me        names this robot as leader, but this robot did not publish it
formation_epoch_jump       epoch > reference + MAX_EPOCH_JUMP; the reference is the highest of
                           the epoch this robot obeys and the epochs its live peers report
formation_stale_epoch      epoch below the epoch this robot obeys (replayed or superseded)
formation_replay           same (epoch, leader) as an accepted state, t not newer
formation_future           t more than FUTURE_T_S ahead of this robot's newest known time (0 s
                           while it knows none)
========================== =====================================================================
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

from swarm.messages import FormationMsg, PoseMsg, SensorsMsg
from swarm.params import Mission

MAX_EPOCH_JUMP = 16  # epochs: a takeover adds 1; more than 16 at once is a forgery, not a
# partition (an honest leader could never out-bid a forged epoch of 2**62 again)
OWNER_SILENT_S = 2.0  # [s] wall: a pose source silent this long gives its nRID up
MAX_TICK_JUMP = 50  # ticks: the most a live sensor stream may skip (realtime drops)
SENSORS_RESYNC_S = 1.0  # [s] wall without accepted sensors before a tick jump may be taken
FUTURE_T_S = 5.0  # [s] simulated: how far ahead of this robot a formation state may be
TWIST_MARGIN = 1.5  # poses' twist may exceed the limits by this factor (plus 0.05)
TICKS_MARGIN = 1.5  # encoder counts may exceed the wheel limit by this factor (plus 2)
RANGE_SLACK_M = 1e-3  # [m] ranges beyond range_m + this are implausible
MAX_CANDIDATES = 64  # tick-jump candidates remembered

REASONS = (
    "pose_wrong_key",
    "pose_unknown_nrid",
    "pose_implausible",
    "pose_second_publisher",
    "pose_replay",
    "sensors_wrong_nrid",
    "sensors_bad_time",
    "sensors_implausible",
    "sensors_replay",
    "sensors_tick_jump",
    "formation_leader_not_alive",
    "formation_unknown_leader",
    "formation_foreign_nrid",
    "formation_wrong_goal",
    "formation_claims_me",
    "formation_epoch_jump",
    "formation_stale_epoch",
    "formation_replay",
    "formation_future",
)

OPEN_NETWORK_LIMITS = """\
Without the secure profile, a stranger on the network can still (none of it is detectable
without credentials): publish a well-formed formation state with a live leader nRID, the
mission's goal and robots, and an epoch up to MAX_EPOCH_JUMP above the current one, which every
robot but the named leader obeys; publish a cmd with the current tick for a live robot, which
the world applies (within the wheel limits) if it arrives before the robot's own; publish
sensors with the next tick, which the robot integrates; copy a robot's source id (visible in
every pose it publishes) and publish its poses with higher seqs, which hijacks that nRID's pose
stream; win the start-up race for an nRID's pose stream before its robot publishes; declare
liveliness tokens for mission nRIDs (a dead robot looks alive, its pose goes stale); answer the
mission query with a well-formed mission; forge world truth and events (the launcher times
faults from truth, the report lists fault events)."""


@dataclass
class _Owner:
    source: str | None
    seq: int
    wall: float  # [s] wall clock of the newest accepted pose


@dataclass
class PoseGuard:
    """Who may publish each nRID's pose (first source while its token is up), and in order."""

    mission: Mission
    owners: dict[int, _Owner] = field(default_factory=dict)

    def __post_init__(self) -> None:
        p = self.mission.robot
        self._nrids = frozenset(self.mission.nrids)
        self._v_lim = TWIST_MARGIN * p.v_max + 0.05
        turn = max(p.w_max, p.v_max / p.half_axle_m)  # spinning on the spot at the wheel limit
        self._w_lim = TWIST_MARGIN * turn + 0.05

    def pin(self, nrid: int, source: str | None, wall: float) -> None:
        """Own `nrid` by `source` from the start (a robot pins its own nRID to itself)."""
        self.owners[nrid] = _Owner(source, -1, wall)

    def forget(self, nrid: int) -> None:
        """The nRID's liveliness token went away: the next source to publish it owns it."""
        self.owners.pop(nrid, None)

    def check(self, msg: PoseMsg, key_nrid: int | None, source: str | None, wall: float):
        """None to accept `msg` (and record it), else the reason to reject it."""
        if key_nrid != msg.nrid:
            return "pose_wrong_key"
        if msg.nrid not in self._nrids:
            return "pose_unknown_nrid"
        if abs(msg.v) > self._v_lim or abs(msg.omega) > self._w_lim:
            return "pose_implausible"
        own = self.owners.get(msg.nrid)
        if own is not None and own.source != source:
            if wall - own.wall < OWNER_SILENT_S:
                return "pose_second_publisher"
            own = None  # the owner went silent: a new process (new session) takes over
        if own is None:
            self.owners[msg.nrid] = _Owner(source, msg.seq, wall)
            return None
        if msg.seq <= own.seq:
            return "pose_replay"
        own.seq, own.wall = msg.seq, wall
        return None


def source_key(source_info: object) -> str | None:
    """A hashable name of a Zenoh sample's `source_info` (its EntityGlobalId), None if absent."""
    if source_info is None:
        return None
    sid = getattr(source_info, "source_id", None)
    if sid is None:
        return None
    return f"{sid.zid}/{sid.eid}"


def max_ticks_per_step(mission: Mission) -> int:
    """The most encoder ticks one wheel can plausibly count in one step (with a margin)."""
    p = mission.robot
    per_step = p.wheel_speed_max * mission.dt_s * p.encoder_lines / (2.0 * math.pi)
    return math.ceil(TICKS_MARGIN * per_step) + 2


@dataclass
class SensorsGuard:
    """Sensor messages for one robot: its own nRID, the world's clock, plausible content,
    ticks strictly increasing without absurd jumps."""

    mission: Mission
    nrid: int
    last_tick: int | None = None
    last_wall: float = -math.inf
    candidates: dict[int, float] = field(default_factory=dict)  # tick -> wall seen

    def __post_init__(self) -> None:
        p = self.mission.robot
        self._dt = self.mission.dt_s
        self._max_ticks = max_ticks_per_step(self.mission)
        self._beams = p.lidar.beams
        self._range = p.lidar.range_m + RANGE_SLACK_M

    def check(self, msg: SensorsMsg, wall: float):
        if msg.nrid != self.nrid:
            return "sensors_wrong_nrid"
        if abs(msg.t - msg.tick * self._dt) > 1e-6 * max(1.0, abs(msg.t)):
            return "sensors_bad_time"
        if (
            abs(msg.ticks_left) > self._max_ticks
            or abs(msg.ticks_right) > self._max_ticks
            or len(msg.ranges) != self._beams
            or (len(msg.ranges) and float(msg.ranges.max()) > self._range)
        ):
            return "sensors_implausible"
        last = self.last_tick
        if last is not None and msg.tick <= last:
            return "sensors_replay"
        base = 0 if last is None else last  # a mission starts at tick 0
        if msg.tick > base + MAX_TICK_JUMP:
            continued = (msg.tick - 1) in self.candidates
            if not (continued and wall - self.last_wall >= SENSORS_RESYNC_S):
                self._remember(msg.tick, wall)
                return "sensors_tick_jump"
        self.last_tick, self.last_wall = msg.tick, wall
        self.candidates.clear()
        return None

    def _remember(self, tick: int, wall: float) -> None:
        if len(self.candidates) >= MAX_CANDIDATES:
            oldest = min(self.candidates, key=self.candidates.__getitem__)
            del self.candidates[oldest]
        self.candidates[tick] = wall


def _formation_nrids(msg: FormationMsg) -> Iterable[int]:
    yield from msg.matrix.nrids
    yield from msg.nominal.nrids


@dataclass
class FormationGuard:
    """Formation states a robot may obey: a live mission leader, the mission's goal and robots,
    a plausible epoch, time moving forward."""

    mission: Mission
    nrid: int
    last_t: dict[tuple[int, int], float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._nrids = frozenset(self.mission.nrids)
        self._goal = (float(self.mission.goal[0]), float(self.mission.goal[1]))

    def check(
        self,
        msg: FormationMsg,
        *,
        alive: set[int],
        obeyed_epoch: int,
        peer_epoch: int,
        now_t: float | None,
    ):
        """None to accept (and record), else the reason. `obeyed_epoch` is the epoch this robot
        obeys (0: none yet), `peer_epoch` the highest epoch its live peers' poses report,
        `now_t` [s] its newest known simulated time (None: not known yet, taken as 0: a robot
        that knows no time yet takes no state from far ahead; the next heartbeat comes once
        it has heard the clock)."""
        if msg.leader not in alive:
            return "formation_leader_not_alive"
        if msg.leader not in self._nrids:
            return "formation_unknown_leader"
        if any(n not in self._nrids for n in _formation_nrids(msg)):
            return "formation_foreign_nrid"
        if (float(msg.goal[0]), float(msg.goal[1])) != self._goal:
            return "formation_wrong_goal"
        if msg.leader == self.nrid:
            return "formation_claims_me"  # the caller drops its own echoes before asking
        if msg.epoch > max(obeyed_epoch, peer_epoch) + MAX_EPOCH_JUMP:
            return "formation_epoch_jump"
        if msg.epoch < obeyed_epoch:
            return "formation_stale_epoch"
        if msg.t > (0.0 if now_t is None else now_t) + FUTURE_T_S:
            return "formation_future"
        key = (msg.epoch, msg.leader)
        last = self.last_t.get(key)
        if last is not None and msg.t <= last:
            return "formation_replay"
        self.last_t[key] = msg.t
        for k in [k for k in self.last_t if k[0] < obeyed_epoch]:
            del self.last_t[k]  # bounded: only epochs still worth comparing
        return None


@dataclass
class RejectCounter:
    """Rejections per reason; `changed` tells the robot when to publish them again."""

    counts: dict[str, int] = field(default_factory=dict)
    changed: bool = False

    def add(self, reason: str) -> int:
        n = self.counts.get(reason, 0) + 1
        self.counts[reason] = n
        self.changed = True
        return n

    def snapshot(self) -> dict[str, int]:
        self.changed = False
        return dict(sorted(self.counts.items()))
