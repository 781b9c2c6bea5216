"""Wire messages and their msgpack codec (DESIGN.md §5): the only message <-> model conversion.

Every payload is a msgpack map with the schema version ``"v"`` and the message ``"type"``;
the other keys are the dataclass fields (except `PoseMsg.v`, sent as ``"vel"`` because ``"v"``
is the schema version). `encode` never validates (a sender's bug is caught by
every receiver); `decode` validates everything and raises only `DecodeError`, whose message
names the message type and the field, so a bad message never crashes a process and never moves
a robot. Unknown extra keys are ignored (forward compatibility).

>>> msg = CmdMsg(nrid=2, seq=7, tick=7, w_left=1.5, w_right=-0.5)
>>> decode(CmdMsg, encode(msg)) == msg
True
>>> decode(CmdMsg, encode(CmdMsg(nrid=0, seq=7, tick=7, w_left=1.5, w_right=-0.5)))
Traceback (most recent call last):
...
swarm.messages.DecodeError: CmdMsg.nrid: expected an nRID (integer 1..65535), got 0
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, TypeVar

import msgpack
import numpy as np
from numpy.typing import NDArray

from swarm.formation import SHAPES, FormationError, FormationMatrix
from swarm.keys import validate_swarm_id
from swarm.params import LidarSpec, Mission, RobotParams, RobotStart

SCHEMA_VERSION = 1

# -- bounds ------------------------------------------------------------------------------------
MAX_PAYLOAD_BYTES = 4 * 1024 * 1024  # [B] checked before unpacking
MAX_BEAMS = 100_000  # lidar beams per scan
MAX_ROBOTS = 4096  # columns of a matrix, robots of a truth message or mission
MAX_ROUTE = 10_000  # waypoints of a route
MAX_NAME = 256  # [chars] short strings: shape, source, kind, mission name
MAX_TEXT = 4096  # [chars] free text: reason, event text
NRID_MAX = 65535
INT_MAX = 2**63 - 1  # counters (seq, tick, epoch) are non-negative int64
INT_MIN = -(2**63)
ROLES = ("leader", "follower")
CLOCK_MODES = ("lockstep", "realtime")

_INF = math.inf
_F32_INF_BITS = 0x7F800000
_MAX_U32 = np.maximum.reduce


class DecodeError(ValueError):
    """A malformed payload; the message names the message type and the bad field."""


# -- messages ----------------------------------------------------------------------------------


def _fields_equal(a: object, b: object) -> bool:
    """Field-wise equality for messages that carry numpy arrays (compared with array_equal)."""
    if type(a) is not type(b):
        return NotImplemented  # type: ignore[return-value]
    for f in fields(a):  # type: ignore[arg-type]
        x, y = getattr(a, f.name), getattr(b, f.name)
        same = np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y
        if not same:
            return False
    return True


@dataclass(frozen=True)
class PoseMsg:
    """A robot's pose estimate and twist (key robot/<nrid>/pose)."""

    nrid: int
    seq: int
    t: float  # [s] simulation time
    x: float  # [m]
    y: float  # [m]
    theta: float  # [rad]
    v: float  # [m/s]
    omega: float  # [rad/s]
    role: str  # "leader" | "follower"
    leader: int  # effective leader nRID, 0 for the formation leader
    epoch: int  # formation epoch it obeys (0: none yet)
    error: float  # [m] formation error, >= 0


@dataclass(frozen=True)
class CmdMsg:
    """Wheel angular speeds for one tick (key robot/<nrid>/cmd)."""

    nrid: int
    seq: int
    tick: int
    w_left: float  # [rad/s]
    w_right: float  # [rad/s]


@dataclass(frozen=True, eq=False)
class SensorsMsg:
    """Encoder ticks and lidar scan of one tick (key robot/<nrid>/sensors).

    `ranges` [m] travels as raw little-endian float32; a decoded array is read-only.
    """

    nrid: int
    tick: int
    t: float  # [s]
    ticks_left: int  # N_L in this step
    ticks_right: int  # N_R in this step
    ranges: NDArray[np.float32]  # (beams,) [m], finite, >= 0
    # The encoders' running counts (every step's N, this one's included): a robot that lost
    # a message still gets the wheels' travel through it (agents.brain.RobotBrain.advance).
    count_left: int
    count_right: int

    def __eq__(self, other: object) -> bool:
        return _fields_equal(self, other)


@dataclass(frozen=True)
class FormationMsg:
    """The formation state published by the formation leader (key formation).

    `rho` and `d_max` [m] may be +inf (open space ahead); `sigma` -1 means blocked.
    `route_index` is the index in `route` of the next waypoint (len(route): heading to `goal`).
    """

    epoch: int  # >= 1
    leader: int  # nRID of the formation leader
    sigma: int  # -1 (blocked), 0 keep, 1 isomorphic, 2 heterogeneous, 3 scatter
    rho: float  # >= 0, may be +inf
    d_max: float  # [m] >= 0, may be +inf
    scale: float  # > 0
    matrix: FormationMatrix
    shape: str | None
    nominal: FormationMatrix  # the mission's original formation (restore, re-forming)
    nominal_shape: str | None
    spacing: float  # [m] > 0, library spacing of the nominal formation
    waypoint: tuple[float, float] | None  # [m] safe waypoint of the passage ahead
    goal: tuple[float, float]  # [m]
    route: tuple[tuple[float, float], ...]  # [m]
    route_index: int
    reason: str
    t: float  # [s]
    stopped: bool  # the leader reached the goal or is blocked


@dataclass(frozen=True)
class ClockMsg:
    """World clock (key world/clock)."""

    tick: int
    t: float  # [s]
    dt: float  # [s] > 0
    mode: str  # "lockstep" | "realtime"


@dataclass(frozen=True, eq=False)
class TruthMsg:
    """Ground truth of the world (key world/truth): poses (n, 3) rows [x, y, theta]."""

    tick: int
    t: float  # [s]
    nrids: tuple[int, ...]
    poses: NDArray[np.float64]  # (n, 3) [m, m, rad], read-only when decoded
    alive: tuple[bool, ...]
    robot_obstacle: int  # collision count so far
    robot_robot: int  # collision count so far

    def __eq__(self, other: object) -> bool:
        return _fields_equal(self, other)


@dataclass(frozen=True)
class EventMsg:
    """A decision or a fault, one line (key events)."""

    t: float  # [s]
    source: str
    kind: str
    text: str


@dataclass(frozen=True)
class MissionMsg:
    """The mission served by the world's queryable (key world/mission)."""

    mission: Mission


T = TypeVar("T")

# -- field readers (decode) --------------------------------------------------------------------

_MISSING = object()


def _short(v: Any) -> str:
    r = repr(v)
    return r if len(r) <= 60 else r[:57] + "..."


def _bad(where: str, expected: str, v: Any) -> DecodeError:
    if v is _MISSING:
        return DecodeError(f"{where}: missing field")
    return DecodeError(f"{where}: expected {expected}, got {_short(v)}")


def _get(m: dict, where: str, name: str) -> Any:
    v = m.get(name, _MISSING)
    if v is _MISSING:
        raise DecodeError(f"{where}.{name}: missing field")
    return v


def _as_int(v: Any, where: str, lo: int, hi: int, what: str | None = None) -> int:
    if type(v) is not int or not lo <= v <= hi:
        raise _bad(where, what or f"an integer in {lo}..{hi}", v)
    return v


def _as_real(
    v: Any,
    where: str,
    lo: float = -_INF,
    *,
    lo_open: bool = False,
    allow_inf: bool = False,
) -> float:
    """A finite float (ints accepted) >= lo (> lo if lo_open); +inf too when allow_inf."""
    t = type(v)
    if t is int:
        v = float(v)
    elif t is not float:
        raise _bad(where, "a number", v)
    if v != v or v == -_INF or (v == _INF and not allow_inf):
        raise _bad(where, "a finite number" + (" or +inf" if allow_inf else ""), v)
    if v < lo or (lo_open and v == lo):
        raise _bad(where, f"a number {'>' if lo_open else '>='} {lo:g}", v)
    return v


def _as_str(v: Any, where: str, max_len: int, choices: tuple[str, ...] | None = None) -> str:
    if type(v) is not str or len(v) > max_len:
        raise _bad(where, f"a string of at most {max_len} characters", v)
    if choices is not None and v not in choices:
        raise _bad(where, f"one of {choices}", v)
    return v


def _as_bool(v: Any, where: str) -> bool:
    if type(v) is not bool:
        raise _bad(where, "a boolean", v)
    return v


def _as_list(v: Any, where: str, max_len: int) -> list:
    if type(v) is not list or len(v) > max_len:
        raise _bad(where, f"a list of at most {max_len} items", v)
    return v


def _as_point(v: Any, where: str) -> tuple[float, float]:
    if type(v) is not list or len(v) != 2:
        raise _bad(where, "a point [x, y]", v)
    return (_as_real(v[0], f"{where}[0]"), _as_real(v[1], f"{where}[1]"))


def _as_route(v: Any, where: str) -> tuple[tuple[float, float], ...]:
    pts = _as_list(v, where, MAX_ROUTE)
    return tuple(_as_point(p, f"{where}[{i}]") for i, p in enumerate(pts))


def _as_shape(v: Any, where: str) -> str | None:
    return None if v is None else _as_str(v, where, MAX_NAME, SHAPES)


def _as_nrid(v: Any, where: str) -> int:
    return _as_int(v, where, 1, NRID_MAX, "an nRID (integer 1..65535)")


MATRIX_CACHE_SIZE = 64


@functools.lru_cache(maxsize=MATRIX_CACHE_SIZE)
def _matrix_of(key: tuple[tuple[Any, ...], ...]) -> FormationMatrix:
    """Matrices already decoded, by `_matrix_key`. A leader republishes its formation state
    every second and every robot decodes it: validating its two matrices was two thirds of a
    FormationMsg's ~70 us decode. Thread-safe (the world decodes on several Zenoh threads);
    a FormationError is not cached."""
    return FormationMatrix.from_columns(tuple(k[:4] for k in key))


def _matrix_key(cols: list) -> tuple[tuple[Any, ...], ...]:
    """The columns, with the sign of each float: 0.0 == -0.0 and both hash alike, and a
    matrix cached with one must not answer for the other (its state would re-encode to
    other bytes)."""
    return tuple(
        (c[0], c[1], c[2], c[3], math.copysign(1.0, c[2]), math.copysign(1.0, c[3])) for c in cols
    )


def _as_matrix(v: Any, where: str) -> FormationMatrix:
    cols = _as_list(v, where, MAX_ROBOTS)
    for j, c in enumerate(cols):
        w = f"{where}[{j}]"
        if type(c) is not list or len(c) != 4:
            raise _bad(w, "a column [nRID, leader, l_d, phi_d]", c)
        _as_nrid(c[0], f"{w}[0] (nRID)")
        _as_int(c[1], f"{w}[1] (leader)", 0, NRID_MAX, "a leader nRID (integer 0..65535)")
        _as_real(c[2], f"{w}[2] (l_d)", 0.0)
        _as_real(c[3], f"{w}[3] (phi_d)")
    # The checks above fixed every value's type (ints, finite floats): equal keys are equal
    # matrices, and the matrix is immutable, so one instance serves every copy.
    try:
        return _matrix_of(_matrix_key(cols))
    except FormationError as e:
        raise DecodeError(f"{where}: {e}") from None


def _as_ranges(v: Any, where: str) -> NDArray[np.float32]:
    if type(v) is not bytes or len(v) % 4 or len(v) > 4 * MAX_BEAMS:
        raise _bad(where, f"float32 bytes for at most {MAX_BEAMS} beams", v)
    a = np.frombuffer(v, dtype="<f4")
    # One reduction on every tick's scan: as unsigned integers, the non-negative finite
    # float32s are exactly those below +inf's bits (0x7F800000). Anything else (the sign bit
    # set, inf, NaN) takes the exact test, which lets -0.0 through and names the culprit.
    if len(a) and _MAX_U32(a.view("<u4")) >= _F32_INF_BITS:
        ok = (a >= 0) & (a < _INF)  # NaN fails both comparisons
        if not ok.all():
            bad = int(np.flatnonzero(~ok)[0])
            raise _bad(f"{where}[{bad}]", "a finite range >= 0", float(a[bad]))
    return a


# -- decoders ----------------------------------------------------------------------------------


def _dec_pose(m: dict) -> PoseMsg:
    g = m.get
    return PoseMsg(
        nrid=_as_nrid(g("nrid", _MISSING), "PoseMsg.nrid"),
        seq=_as_int(g("seq", _MISSING), "PoseMsg.seq", 0, INT_MAX),
        t=_as_real(g("t", _MISSING), "PoseMsg.t"),
        x=_as_real(g("x", _MISSING), "PoseMsg.x"),
        y=_as_real(g("y", _MISSING), "PoseMsg.y"),
        theta=_as_real(g("theta", _MISSING), "PoseMsg.theta"),
        v=_as_real(g("vel", _MISSING), "PoseMsg.v (wire key 'vel')"),
        omega=_as_real(g("omega", _MISSING), "PoseMsg.omega"),
        role=_as_str(g("role", _MISSING), "PoseMsg.role", MAX_NAME, ROLES),
        leader=_as_int(g("leader", _MISSING), "PoseMsg.leader", 0, NRID_MAX),
        epoch=_as_int(g("epoch", _MISSING), "PoseMsg.epoch", 0, INT_MAX),
        error=_as_real(g("error", _MISSING), "PoseMsg.error", 0.0),
    )


def _dec_cmd(m: dict) -> CmdMsg:
    g = m.get
    return CmdMsg(
        nrid=_as_nrid(g("nrid", _MISSING), "CmdMsg.nrid"),
        seq=_as_int(g("seq", _MISSING), "CmdMsg.seq", 0, INT_MAX),
        tick=_as_int(g("tick", _MISSING), "CmdMsg.tick", 0, INT_MAX),
        w_left=_as_real(g("w_left", _MISSING), "CmdMsg.w_left"),
        w_right=_as_real(g("w_right", _MISSING), "CmdMsg.w_right"),
    )


def _dec_sensors(m: dict) -> SensorsMsg:
    g = m.get
    return SensorsMsg(
        nrid=_as_nrid(g("nrid", _MISSING), "SensorsMsg.nrid"),
        tick=_as_int(g("tick", _MISSING), "SensorsMsg.tick", 0, INT_MAX),
        t=_as_real(g("t", _MISSING), "SensorsMsg.t"),
        ticks_left=_as_int(g("ticks_left", _MISSING), "SensorsMsg.ticks_left", INT_MIN, INT_MAX),
        ticks_right=_as_int(g("ticks_right", _MISSING), "SensorsMsg.ticks_right", INT_MIN, INT_MAX),
        ranges=_as_ranges(g("ranges", _MISSING), "SensorsMsg.ranges"),
        count_left=_as_int(g("count_left", _MISSING), "SensorsMsg.count_left", INT_MIN, INT_MAX),
        count_right=_as_int(g("count_right", _MISSING), "SensorsMsg.count_right", INT_MIN, INT_MAX),
    )


def _dec_formation(m: dict) -> FormationMsg:
    w = "FormationMsg"
    route = _as_route(_get(m, w, "route"), f"{w}.route")
    waypoint = _get(m, w, "waypoint")
    return FormationMsg(
        epoch=_as_int(_get(m, w, "epoch"), f"{w}.epoch", 1, INT_MAX),
        leader=_as_nrid(_get(m, w, "leader"), f"{w}.leader"),
        sigma=_as_int(_get(m, w, "sigma"), f"{w}.sigma", -1, 3),
        rho=_as_real(_get(m, w, "rho"), f"{w}.rho", 0.0, allow_inf=True),
        d_max=_as_real(_get(m, w, "d_max"), f"{w}.d_max", 0.0, allow_inf=True),
        scale=_as_real(_get(m, w, "scale"), f"{w}.scale", 0.0, lo_open=True),
        matrix=_as_matrix(_get(m, w, "matrix"), f"{w}.matrix"),
        shape=_as_shape(_get(m, w, "shape"), f"{w}.shape"),
        nominal=_as_matrix(_get(m, w, "nominal"), f"{w}.nominal"),
        nominal_shape=_as_shape(_get(m, w, "nominal_shape"), f"{w}.nominal_shape"),
        spacing=_as_real(_get(m, w, "spacing"), f"{w}.spacing", 0.0, lo_open=True),
        waypoint=None if waypoint is None else _as_point(waypoint, f"{w}.waypoint"),
        goal=_as_point(_get(m, w, "goal"), f"{w}.goal"),
        route=route,
        route_index=_as_int(
            _get(m, w, "route_index"),
            f"{w}.route_index",
            0,
            len(route),
            f"an index in 0..{len(route)} (len(route))",
        ),
        reason=_as_str(_get(m, w, "reason"), f"{w}.reason", MAX_TEXT),
        t=_as_real(_get(m, w, "t"), f"{w}.t"),
        stopped=_as_bool(_get(m, w, "stopped"), f"{w}.stopped"),
    )


def _dec_clock(m: dict) -> ClockMsg:
    w = "ClockMsg"
    return ClockMsg(
        tick=_as_int(_get(m, w, "tick"), f"{w}.tick", 0, INT_MAX),
        t=_as_real(_get(m, w, "t"), f"{w}.t"),
        dt=_as_real(_get(m, w, "dt"), f"{w}.dt", 0.0, lo_open=True),
        mode=_as_str(_get(m, w, "mode"), f"{w}.mode", MAX_NAME, CLOCK_MODES),
    )


def _dec_truth(m: dict) -> TruthMsg:
    w = "TruthMsg"
    nrids = _as_list(_get(m, w, "nrids"), f"{w}.nrids", MAX_ROBOTS)
    for i, n in enumerate(nrids):
        _as_nrid(n, f"{w}.nrids[{i}]")
    if len(set(nrids)) != len(nrids):
        raise _bad(f"{w}.nrids", "unique nRIDs", nrids)
    n = len(nrids)
    raw = _get(m, w, "poses")
    if type(raw) is not bytes or len(raw) != 24 * n:
        raise _bad(f"{w}.poses", f"float64 bytes for {n} poses [x, y, theta]", raw)
    poses = np.frombuffer(raw, dtype="<f8").reshape(n, 3)
    if not np.isfinite(poses).all():
        raise _bad(f"{w}.poses", "finite poses", poses.tolist())
    alive = _as_list(_get(m, w, "alive"), f"{w}.alive", MAX_ROBOTS)
    if len(alive) != n:
        raise _bad(f"{w}.alive", f"{n} booleans (one per nRID)", alive)
    for i, a in enumerate(alive):
        _as_bool(a, f"{w}.alive[{i}]")
    return TruthMsg(
        tick=_as_int(_get(m, w, "tick"), f"{w}.tick", 0, INT_MAX),
        t=_as_real(_get(m, w, "t"), f"{w}.t"),
        nrids=tuple(nrids),
        poses=poses,
        alive=tuple(alive),
        robot_obstacle=_as_int(_get(m, w, "robot_obstacle"), f"{w}.robot_obstacle", 0, INT_MAX),
        robot_robot=_as_int(_get(m, w, "robot_robot"), f"{w}.robot_robot", 0, INT_MAX),
    )


def _dec_event(m: dict) -> EventMsg:
    w = "EventMsg"
    return EventMsg(
        t=_as_real(_get(m, w, "t"), f"{w}.t"),
        source=_as_str(_get(m, w, "source"), f"{w}.source", MAX_NAME),
        kind=_as_str(_get(m, w, "kind"), f"{w}.kind", MAX_NAME),
        text=_as_str(_get(m, w, "text"), f"{w}.text", MAX_TEXT),
    )


def _as_map(v: Any, where: str) -> dict:
    if type(v) is not dict:
        raise _bad(where, "a map", v)
    return v


def _dec_lidar(v: Any, w: str) -> LidarSpec:
    m = _as_map(v, w)
    return LidarSpec(
        beams=_as_int(_get(m, w, "beams"), f"{w}.beams", 1, MAX_BEAMS),
        range_m=_as_real(_get(m, w, "range_m"), f"{w}.range_m", 0.0, lo_open=True),
        fov_rad=_as_real(_get(m, w, "fov_rad"), f"{w}.fov_rad", 0.0, lo_open=True),
        noise_m=_as_real(_get(m, w, "noise_m"), f"{w}.noise_m", 0.0),
    )


def _dec_robot(v: Any, w: str) -> RobotParams:
    m = _as_map(v, w)
    sensing = _get(m, w, "sensing_range_m")
    pos = {"lo": 0.0, "lo_open": True}
    return RobotParams(
        wheel_radius_m=_as_real(_get(m, w, "wheel_radius_m"), f"{w}.wheel_radius_m", **pos),
        half_axle_m=_as_real(_get(m, w, "half_axle_m"), f"{w}.half_axle_m", **pos),
        encoder_lines=_as_int(_get(m, w, "encoder_lines"), f"{w}.encoder_lines", 1, 2**31 - 1),
        width_m=_as_real(_get(m, w, "width_m"), f"{w}.width_m", **pos),
        safety_m=_as_real(_get(m, w, "safety_m"), f"{w}.safety_m", 0.0),
        v_max=_as_real(_get(m, w, "v_max"), f"{w}.v_max", **pos),
        w_max=_as_real(_get(m, w, "w_max"), f"{w}.w_max", **pos),
        lidar=_dec_lidar(_get(m, w, "lidar"), f"{w}.lidar"),
        sensing_range_m=None
        if sensing is None
        else _as_real(sensing, f"{w}.sensing_range_m", **pos),
    )


def _dec_mission(m: dict) -> MissionMsg:
    w = "MissionMsg.mission"
    mm = _as_map(_get(m, "MissionMsg", "mission"), w)
    swarm_id = _as_str(_get(mm, w, "swarm_id"), f"{w}.swarm_id", MAX_NAME)
    try:
        validate_swarm_id(swarm_id)
    except ValueError as e:
        raise DecodeError(f"{w}.swarm_id: {e}") from None
    starts_raw = _as_list(_get(mm, w, "starts"), f"{w}.starts", MAX_ROBOTS)
    starts = []
    for i, s in enumerate(starts_raw):
        ws = f"{w}.starts[{i}]"
        if type(s) is not list or len(s) != 4:
            raise _bad(ws, "[nRID, x, y, theta]", s)
        starts.append(
            RobotStart(
                nrid=_as_nrid(s[0], f"{ws}[0] (nRID)"),
                x=_as_real(s[1], f"{ws}[1] (x)"),
                y=_as_real(s[2], f"{ws}[2] (y)"),
                theta=_as_real(s[3], f"{ws}[3] (theta)"),
            )
        )
    if len({s.nrid for s in starts}) != len(starts):
        raise _bad(f"{w}.starts", "unique nRIDs", [s.nrid for s in starts])
    return MissionMsg(
        Mission(
            name=_as_str(_get(mm, w, "name"), f"{w}.name", MAX_NAME),
            swarm_id=swarm_id,
            dt_s=_as_real(_get(mm, w, "dt_s"), f"{w}.dt_s", 0.0, lo_open=True),
            robot=_dec_robot(_get(mm, w, "robot"), f"{w}.robot"),
            formation=_as_matrix(_get(mm, w, "formation"), f"{w}.formation"),
            shape=_as_shape(_get(mm, w, "shape"), f"{w}.shape"),
            spacing_m=_as_real(_get(mm, w, "spacing_m"), f"{w}.spacing_m", 0.0, lo_open=True),
            starts=tuple(starts),
            goal=_as_point(_get(mm, w, "goal"), f"{w}.goal"),
            route=_as_route(_get(mm, w, "route"), f"{w}.route"),
            goal_tolerance_m=_as_real(
                _get(mm, w, "goal_tolerance_m"), f"{w}.goal_tolerance_m", 0.0, lo_open=True
            ),
        )
    )


# -- encoders ----------------------------------------------------------------------------------


def _cols(m: FormationMatrix) -> list[list[float]]:
    return [[int(c[0]), int(c[1]), float(c[2]), float(c[3])] for c in m.columns()]


def _pt(p: tuple[float, float]) -> list[float]:
    return [float(p[0]), float(p[1])]


def _enc_pose(m: PoseMsg) -> dict:
    return {
        "nrid": int(m.nrid),
        "seq": int(m.seq),
        "t": float(m.t),
        "x": float(m.x),
        "y": float(m.y),
        "theta": float(m.theta),
        "vel": float(m.v),  # "v" is the schema version
        "omega": float(m.omega),
        "role": m.role,
        "leader": int(m.leader),
        "epoch": int(m.epoch),
        "error": float(m.error),
    }


def _enc_cmd(m: CmdMsg) -> dict:
    return {
        "nrid": int(m.nrid),
        "seq": int(m.seq),
        "tick": int(m.tick),
        "w_left": float(m.w_left),
        "w_right": float(m.w_right),
    }


def _enc_sensors(m: SensorsMsg) -> dict:
    ranges = np.asarray(m.ranges)
    if ranges.ndim != 1:
        raise ValueError(f"SensorsMsg.ranges: expected a 1-D array, got shape {ranges.shape}")
    return {
        "nrid": int(m.nrid),
        "tick": int(m.tick),
        "t": float(m.t),
        "ticks_left": int(m.ticks_left),
        "ticks_right": int(m.ticks_right),
        "ranges": np.ascontiguousarray(ranges, dtype="<f4").tobytes(),
        "count_left": int(m.count_left),
        "count_right": int(m.count_right),
    }


def _enc_formation(m: FormationMsg) -> dict:
    return {
        "epoch": int(m.epoch),
        "leader": int(m.leader),
        "sigma": int(m.sigma),
        "rho": float(m.rho),
        "d_max": float(m.d_max),
        "scale": float(m.scale),
        "matrix": _cols(m.matrix),
        "shape": m.shape,
        "nominal": _cols(m.nominal),
        "nominal_shape": m.nominal_shape,
        "spacing": float(m.spacing),
        "waypoint": None if m.waypoint is None else _pt(m.waypoint),
        "goal": _pt(m.goal),
        "route": [_pt(p) for p in m.route],
        "route_index": int(m.route_index),
        "reason": m.reason,
        "t": float(m.t),
        "stopped": bool(m.stopped),
    }


def _enc_clock(m: ClockMsg) -> dict:
    return {"tick": int(m.tick), "t": float(m.t), "dt": float(m.dt), "mode": m.mode}


def _enc_truth(m: TruthMsg) -> dict:
    poses = np.ascontiguousarray(m.poses, dtype="<f8")
    if poses.shape != (len(m.nrids), 3):
        raise ValueError(f"TruthMsg.poses: expected shape ({len(m.nrids)}, 3), got {poses.shape}")
    return {
        "tick": int(m.tick),
        "t": float(m.t),
        "nrids": [int(n) for n in m.nrids],
        "poses": poses.tobytes(),
        "alive": [bool(a) for a in m.alive],
        "robot_obstacle": int(m.robot_obstacle),
        "robot_robot": int(m.robot_robot),
    }


def _enc_event(m: EventMsg) -> dict:
    return {"t": float(m.t), "source": m.source, "kind": m.kind, "text": m.text}


def _enc_mission(m: MissionMsg) -> dict:
    ms = m.mission
    r = ms.robot
    return {
        "mission": {
            "name": ms.name,
            "swarm_id": ms.swarm_id,
            "dt_s": float(ms.dt_s),
            "robot": {
                "wheel_radius_m": float(r.wheel_radius_m),
                "half_axle_m": float(r.half_axle_m),
                "encoder_lines": int(r.encoder_lines),
                "width_m": float(r.width_m),
                "safety_m": float(r.safety_m),
                "v_max": float(r.v_max),
                "w_max": float(r.w_max),
                "lidar": {
                    "beams": int(r.lidar.beams),
                    "range_m": float(r.lidar.range_m),
                    "fov_rad": float(r.lidar.fov_rad),
                    "noise_m": float(r.lidar.noise_m),
                },
                "sensing_range_m": None if r.sensing_range_m is None else float(r.sensing_range_m),
            },
            "formation": _cols(ms.formation),
            "shape": ms.shape,
            "spacing_m": float(ms.spacing_m),
            "starts": [[int(s.nrid), float(s.x), float(s.y), float(s.theta)] for s in ms.starts],
            "goal": _pt(ms.goal),
            "route": [_pt(p) for p in ms.route],
            "goal_tolerance_m": float(ms.goal_tolerance_m),
        }
    }


# -- codec -------------------------------------------------------------------------------------

_CODECS: dict[type, tuple[str, Callable[[Any], dict], Callable[[dict], Any]]] = {
    PoseMsg: ("pose", _enc_pose, _dec_pose),
    CmdMsg: ("cmd", _enc_cmd, _dec_cmd),
    SensorsMsg: ("sensors", _enc_sensors, _dec_sensors),
    FormationMsg: ("formation", _enc_formation, _dec_formation),
    ClockMsg: ("clock", _enc_clock, _dec_clock),
    TruthMsg: ("truth", _enc_truth, _dec_truth),
    EventMsg: ("event", _enc_event, _dec_event),
    MissionMsg: ("mission", _enc_mission, _dec_mission),
}

MESSAGE_TYPES: tuple[type, ...] = tuple(_CODECS)

try:  # the per-tick messages' codec compiled (swarm/_wire_kernel.c), where the install built it
    from swarm import _wire_kernel as _KERNEL  # noqa: N812 (a module held as a constant)
except ImportError:  # no C compiler at install time: the Python decoders alone
    _KERNEL = None
# Which of them `_KERNEL.decode` and `_KERNEL.encode` take. The decoder accepts only payloads
# the Python decoder accepts, to the same message, the encoder writes the Python encoder's
# bytes, and each leaves everything else (None) to Python (tests/unit/test_wire_kernel.py).
_COMPILED: dict[type, int] = {}
if _KERNEL is not None:
    _KERNEL.bind(PoseMsg, CmdMsg, SensorsMsg, functools.partial(np.frombuffer, dtype="<f4"))
    _COMPILED = {PoseMsg: 0, CmdMsg: 1, SensorsMsg: 2}


def encode(msg: Any) -> bytes:
    """msgpack bytes of `msg`: a map with "v" (SCHEMA_VERSION), "type" and the fields.

    Raises TypeError for an object that is not a message; encoding does not validate values.
    """
    which = _COMPILED.get(type(msg))
    if which is not None:
        data = _KERNEL.encode(which, msg)
        if data is not None:
            return data
    return encode_python(msg)


def encode_python(msg: Any) -> bytes:
    """`encode` without the compiled encoders: the same bytes (tests/unit/test_wire_kernel.py)."""
    try:
        name, enc, _ = _CODECS[type(msg)]
    except KeyError:
        raise TypeError(f"encode: not a message type: {type(msg).__name__}") from None
    body = enc(msg)
    body["v"] = SCHEMA_VERSION
    body["type"] = name
    return msgpack.packb(body, use_bin_type=True)


def decode(cls: type[T], data: bytes | bytearray | memoryview) -> T:
    """Decode and validate a `cls` message from msgpack `data`.

    Raises DecodeError (naming the message type and field) for any malformed payload, and
    TypeError only when `cls` is not a message class (a programming error).
    """
    which = _COMPILED.get(cls)
    if which is not None and type(data) is bytes:
        msg = _KERNEL.decode(which, data)
        if msg is not None:
            return msg
    return decode_python(cls, data)


def decode_python(cls: type[T], data: bytes | bytearray | memoryview) -> T:
    """`decode` without the compiled decoders: the judge of everything they decline."""
    try:
        name, _, dec = _CODECS[cls]
    except (KeyError, TypeError):
        raise TypeError(f"decode: not a message class: {cls!r}") from None
    where = cls.__name__
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise DecodeError(
            f"{where}: expected bytes, got {type(data).__name__} (use payload.to_bytes())"
        )
    size = data.nbytes if isinstance(data, memoryview) else len(data)
    if size > MAX_PAYLOAD_BYTES:
        raise DecodeError(f"{where}: payload of {size} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        m = msgpack.unpackb(
            data,
            raw=False,
            strict_map_key=True,
            use_list=True,
            max_str_len=MAX_PAYLOAD_BYTES,
            max_bin_len=MAX_PAYLOAD_BYTES,
            max_array_len=max(MAX_ROUTE, MAX_ROBOTS) * 4,
            max_map_len=4096,
            max_ext_len=0,
        )
    except Exception as e:  # msgpack raises many classes (ExtraData, StackError, ValueError...)
        raise DecodeError(
            f"{where}: not a valid msgpack payload ({type(e).__name__}: {e})"
        ) from None
    if type(m) is not dict:
        raise _bad(where, "a msgpack map", m)
    v = m.get("v", _MISSING)
    if v is _MISSING:
        raise DecodeError(f"{where}.v: missing schema version")
    if type(v) is not int or v != SCHEMA_VERSION:
        raise _bad(f"{where}.v", f"schema version {SCHEMA_VERSION}", v)
    t = m.get("type", _MISSING)
    if t is _MISSING:
        raise DecodeError(f"{where}.type: missing message type")
    if t != name:
        raise _bad(f"{where}.type", repr(name), t)
    try:
        return dec(m)
    except DecodeError:
        raise
    except Exception as e:  # a validator gap must still never escape as another class
        raise DecodeError(
            f"{where}: internal error while decoding ({type(e).__name__}: {e})"
        ) from e
