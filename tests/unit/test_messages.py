"""Wire codec: valid messages round-trip exactly; anything else raises DecodeError only."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from swarm.formation import SHAPES, FormationError, FormationMatrix, library_shape
from swarm.messages import (
    MAX_BEAMS,
    MAX_PAYLOAD_BYTES,
    MAX_TEXT,
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    ClockMsg,
    CmdMsg,
    DecodeError,
    EventMsg,
    FormationMsg,
    MissionMsg,
    PoseMsg,
    SensorsMsg,
    TruthMsg,
    decode,
    encode,
)
from swarm.params import LidarSpec, Mission, RobotParams, RobotStart

FAST = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# -- strategies of valid messages ------------------------------------------------------------

nrids = st.integers(1, 65535)
counters = st.integers(0, 2**63 - 1)
reals = st.floats(allow_nan=False, allow_infinity=False)
nonneg = st.floats(min_value=0.0, allow_nan=False, allow_infinity=False)
positive = st.floats(min_value=1e-9, max_value=1e9, allow_nan=False)
texts = st.text(max_size=40)
points = st.tuples(reals, reals)
routes = st.lists(points, max_size=6).map(tuple)


@st.composite
def matrices(draw: st.DrawFn) -> FormationMatrix:
    """Library shapes over random nRIDs, or random valid trees (explicit matrices)."""
    ids = draw(st.lists(nrids, min_size=1, max_size=9, unique=True))
    if draw(st.booleans()):
        shape = draw(st.sampled_from(SHAPES))
        return library_shape(shape, ids, draw(st.floats(0.05, 20.0)))
    cols = [[ids[0], 0, 0.0, 0.0]]
    for j in range(1, len(ids)):
        cols.append(
            [
                ids[j],
                ids[draw(st.integers(0, j - 1))],
                draw(st.floats(1e-3, 50.0)),
                draw(st.floats(-4.0, 4.0)),
            ]
        )
    try:
        return FormationMatrix.from_columns(draw(st.permutations(cols)))
    except FormationError as e:  # two robots in one slot: not a formation (test_formation.py)
        assume("share a slot" not in str(e))
        raise


shapes = st.none() | st.sampled_from(SHAPES)
rho_like = st.just(math.inf) | nonneg

poses = st.builds(
    PoseMsg,
    nrid=nrids,
    seq=counters,
    t=reals,
    x=reals,
    y=reals,
    theta=reals,
    v=reals,
    omega=reals,
    role=st.sampled_from(["leader", "follower"]),
    leader=st.integers(0, 65535),
    epoch=counters,
    error=nonneg,
)
cmds = st.builds(CmdMsg, nrid=nrids, seq=counters, tick=counters, w_left=reals, w_right=reals)
ranges = hnp.arrays(
    np.float32,
    st.integers(0, 400),
    elements=st.floats(0.0, 1e6, width=32),
)
sensors = st.builds(
    SensorsMsg,
    nrid=nrids,
    tick=counters,
    t=reals,
    ticks_left=st.integers(-(2**63), 2**63 - 1),
    ticks_right=st.integers(-(2**63), 2**63 - 1),
    ranges=ranges,
    count_left=st.integers(-(2**63), 2**63 - 1),
    count_right=st.integers(-(2**63), 2**63 - 1),
)


@st.composite
def formations(draw: st.DrawFn) -> FormationMsg:
    route = draw(routes)
    return FormationMsg(
        epoch=draw(st.integers(1, 2**63 - 1)),
        leader=draw(nrids),
        sigma=draw(st.integers(-1, 3)),
        rho=draw(rho_like),
        d_max=draw(rho_like),
        scale=draw(positive),
        matrix=draw(matrices()),
        shape=draw(shapes),
        nominal=draw(matrices()),
        nominal_shape=draw(shapes),
        spacing=draw(positive),
        waypoint=draw(st.none() | points),
        goal=draw(points),
        route=route,
        route_index=draw(st.integers(0, len(route))),
        reason=draw(texts),
        t=draw(reals),
        stopped=draw(st.booleans()),
    )


clocks = st.builds(
    ClockMsg,
    tick=counters,
    t=reals,
    dt=positive,
    mode=st.sampled_from(["lockstep", "realtime"]),
)


@st.composite
def truths(draw: st.DrawFn) -> TruthMsg:
    ids = draw(st.lists(nrids, max_size=12, unique=True))
    n = len(ids)
    return TruthMsg(
        tick=draw(counters),
        t=draw(reals),
        nrids=tuple(ids),
        poses=draw(hnp.arrays(np.float64, (n, 3), elements=reals)),
        alive=tuple(draw(st.lists(st.booleans(), min_size=n, max_size=n))),
        robot_obstacle=draw(counters),
        robot_robot=draw(counters),
    )


events = st.builds(EventMsg, t=reals, source=texts, kind=texts, text=st.text(max_size=200))
swarm_ids = st.text(
    st.characters(categories=["L", "N"], include_characters="-_.:"), min_size=1, max_size=20
)
lidars = st.builds(
    LidarSpec,
    beams=st.integers(1, MAX_BEAMS),
    range_m=positive,
    fov_rad=positive,
    noise_m=nonneg,
)
robot_params = st.builds(
    RobotParams,
    wheel_radius_m=positive,
    half_axle_m=positive,
    encoder_lines=st.integers(1, 2**31 - 1),
    width_m=positive,
    safety_m=nonneg,
    v_max=positive,
    w_max=positive,
    lidar=lidars,
    sensing_range_m=st.none() | positive,
)


@st.composite
def missions(draw: st.DrawFn) -> MissionMsg:
    formation = draw(matrices())
    starts = tuple(RobotStart(n, draw(reals), draw(reals), draw(reals)) for n in formation.nrids)
    return MissionMsg(
        Mission(
            name=draw(texts),
            swarm_id=draw(swarm_ids),
            dt_s=draw(positive),
            robot=draw(robot_params),
            formation=formation,
            shape=draw(shapes),
            spacing_m=draw(positive),
            starts=starts,
            goal=draw(points),
            route=draw(routes),
            goal_tolerance_m=draw(positive),
        )
    )


VALID: dict[type, st.SearchStrategy[Any]] = {
    PoseMsg: poses,
    CmdMsg: cmds,
    SensorsMsg: sensors,
    FormationMsg: formations(),
    ClockMsg: clocks,
    TruthMsg: truths(),
    EventMsg: events,
    MissionMsg: missions(),
}
assert set(VALID) == set(MESSAGE_TYPES)
CLASSES = list(VALID)

# -- junk ------------------------------------------------------------------------------------

junk_scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()  # includes NaN and +-inf
    | st.text(max_size=10)
    | st.binary(max_size=16)
)
junk = st.recursive(
    junk_scalars,
    lambda kids: (
        st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4)
    ),
    max_leaves=8,
)


def decode_or_reject(cls: type, data: bytes) -> Any:
    """Decode; a DecodeError is fine (and must come from a validator, not a gap)."""
    try:
        return decode(cls, data)
    except DecodeError as e:
        assert "internal error" not in str(e), str(e)
        assert str(e).startswith(cls.__name__), str(e)
        return None


def as_map(msg: Any) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


def mutate(draw: st.DrawFn, obj: Any) -> Any:
    """Replace, delete or corrupt one node somewhere inside a decoded message map."""
    if draw(st.integers(0, 3)) == 0:
        return draw(junk)
    if isinstance(obj, dict) and obj:
        out = dict(obj)
        key = draw(st.sampled_from(sorted(out)))
        if draw(st.integers(0, 4)) == 0:
            del out[key]
        else:
            out[key] = mutate(draw, out[key])
        return out
    if isinstance(obj, list) and obj:
        out = list(obj)
        i = draw(st.integers(0, len(out) - 1))
        out[i] = mutate(draw, out[i])
        return out
    if isinstance(obj, bytes):
        return draw(st.binary(max_size=len(obj) + 8))
    return draw(junk)


# -- properties ------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@FAST
@given(data=st.data())
def test_valid_messages_round_trip_exactly(cls: type, data: st.DataObject) -> None:
    msg = data.draw(VALID[cls])
    out = decode(cls, encode(msg))
    assert type(out) is cls
    assert out == msg
    assert encode(out) == encode(msg)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@FAST
@given(raw=st.binary(max_size=256))
def test_random_bytes_raise_only_decode_error(cls: type, raw: bytes) -> None:
    decode_or_reject(cls, raw)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@settings(FAST, max_examples=120)
@given(data=st.data(), typed=st.booleans())
def test_random_maps_raise_only_decode_error(cls: type, data: st.DataObject, typed: bool) -> None:
    """Maps with the message's own keys (and others) holding junk: wrong types, NaN, huge..."""
    keys = st.sampled_from(sorted(as_map(EXAMPLES[cls]))) | st.text(max_size=6)
    m = data.draw(st.dictionaries(keys, junk, max_size=12))
    if typed:
        m = {**m, "v": SCHEMA_VERSION, "type": as_type_name(cls)}
    decode_or_reject(cls, msgpack.packb(m))


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@FAST
@given(data=st.data())
def test_corrupted_valid_messages_raise_only_decode_error(cls: type, data: st.DataObject) -> None:
    m = as_map(data.draw(VALID[cls]))
    for _ in range(data.draw(st.integers(1, 3))):
        m = mutate(data.draw, m)
    out = decode_or_reject(cls, msgpack.packb(m))
    if out is not None:  # the corruption happened to be valid: then it is a sound message
        assert decode(cls, encode(out)) == out


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@settings(FAST, max_examples=60)
@given(data=st.data(), extra=st.dictionaries(st.text(min_size=12, max_size=16), junk, max_size=3))
def test_unknown_extra_fields_are_ignored(cls: type, data: st.DataObject, extra: dict) -> None:
    msg = data.draw(VALID[cls])
    m = {**extra, **as_map(msg)}
    assert decode(cls, msgpack.packb(m)) == msg


def as_type_name(cls: type) -> str:
    return as_map(EXAMPLES[cls])["type"]


# -- explicit rejects ------------------------------------------------------------------------

M = library_shape("triangle", 3, 1.3)
EXAMPLES: dict[type, Any] = {
    PoseMsg: PoseMsg(2, 5, 0.5, 1.0, 2.0, 0.3, 0.4, 0.1, "follower", 1, 1, 0.05),
    CmdMsg: CmdMsg(2, 5, 5, 1.0, -1.0),
    SensorsMsg: SensorsMsg(2, 5, 0.5, 10, -3, np.array([1.0, 2.5, 8.0], np.float32), 4000, -77),
    FormationMsg: FormationMsg(
        epoch=1,
        leader=1,
        sigma=0,
        rho=math.inf,
        d_max=math.inf,
        scale=1.0,
        matrix=M,
        shape="triangle",
        nominal=M,
        nominal_shape="triangle",
        spacing=1.3,
        waypoint=None,
        goal=(25.0, 25.0),
        route=((5.0, 5.0), (12.0, 12.0)),
        route_index=0,
        reason="open",
        t=0.0,
        stopped=False,
    ),
    ClockMsg: ClockMsg(5, 0.5, 0.1, "lockstep"),
    TruthMsg: TruthMsg(5, 0.5, (1, 2), np.zeros((2, 3)), (True, False), 0, 1),
    EventMsg: EventMsg(0.5, "robot-1", "sigma", "sigma 0 -> 1"),
    MissionMsg: MissionMsg(
        Mission(
            name="demo",
            swarm_id="default",
            dt_s=0.1,
            robot=RobotParams(),
            formation=M,
            shape="triangle",
            spacing_m=1.3,
            starts=(RobotStart(1, 0, 0, 0), RobotStart(2, -1, 0.5, 0), RobotStart(3, -1, -1, 0)),
            goal=(25.0, 25.0),
        )
    ),
}


def _set(key: str, value: Any) -> Callable[[dict], None]:
    def f(m: dict) -> None:
        *path, last = key.split(".")
        for p in path:
            m = m[int(p)] if isinstance(m, list) else m[p]
        if value is _DELETE:
            del m[last]
        elif isinstance(m, list):
            m[int(last)] = value
        else:
            m[last] = value

    return f


_DELETE = object()
NAN = math.nan
INF = math.inf

REJECTS = [
    # (class, field path to change, new value, text the error must contain)
    (PoseMsg, "nrid", 0, "PoseMsg.nrid"),
    (PoseMsg, "nrid", 65536, "PoseMsg.nrid"),
    (PoseMsg, "nrid", True, "PoseMsg.nrid"),
    (PoseMsg, "nrid", 2.0, "PoseMsg.nrid"),
    (PoseMsg, "seq", -1, "PoseMsg.seq"),
    (PoseMsg, "x", NAN, "PoseMsg.x"),
    (PoseMsg, "y", INF, "PoseMsg.y"),
    (PoseMsg, "theta", "0.3", "PoseMsg.theta"),
    (PoseMsg, "vel", None, "PoseMsg.v"),
    (PoseMsg, "omega", _DELETE, "PoseMsg.omega: missing field"),
    (PoseMsg, "role", "boss", "PoseMsg.role"),
    (PoseMsg, "leader", -1, "PoseMsg.leader"),
    (PoseMsg, "epoch", -1, "PoseMsg.epoch"),
    (PoseMsg, "error", -0.1, "PoseMsg.error"),
    (PoseMsg, "v", 2, "PoseMsg.v"),
    (PoseMsg, "v", _DELETE, "PoseMsg.v: missing schema version"),
    (PoseMsg, "type", "cmd", "PoseMsg.type"),
    (PoseMsg, "type", _DELETE, "PoseMsg.type: missing"),
    (CmdMsg, "tick", -1, "CmdMsg.tick"),
    (CmdMsg, "tick", 1.5, "CmdMsg.tick"),
    (CmdMsg, "w_left", NAN, "CmdMsg.w_left"),
    (CmdMsg, "w_right", -INF, "CmdMsg.w_right"),
    (SensorsMsg, "ranges", np.array([1, NAN], "<f4").tobytes(), "SensorsMsg.ranges[1]"),
    (SensorsMsg, "ranges", np.array([INF], "<f4").tobytes(), "SensorsMsg.ranges[0]"),
    (SensorsMsg, "ranges", np.array([1, 2, -1], "<f4").tobytes(), "SensorsMsg.ranges[2]"),
    (SensorsMsg, "ranges", b"\x00" * 5, "SensorsMsg.ranges"),
    (SensorsMsg, "ranges", b"\x00" * 4 * (MAX_BEAMS + 1), "SensorsMsg.ranges"),
    (SensorsMsg, "ranges", [1.0, 2.0], "SensorsMsg.ranges"),
    (SensorsMsg, "ticks_left", 0.0, "SensorsMsg.ticks_left"),
    (SensorsMsg, "count_right", 1.5, "SensorsMsg.count_right"),
    (FormationMsg, "epoch", 0, "FormationMsg.epoch"),
    (FormationMsg, "leader", 0, "FormationMsg.leader"),
    (FormationMsg, "sigma", 4, "FormationMsg.sigma"),
    (FormationMsg, "sigma", -2, "FormationMsg.sigma"),
    (FormationMsg, "rho", NAN, "FormationMsg.rho"),
    (FormationMsg, "rho", -INF, "FormationMsg.rho"),
    (FormationMsg, "d_max", -1.0, "FormationMsg.d_max"),
    (FormationMsg, "scale", 0.0, "FormationMsg.scale"),
    (FormationMsg, "scale", INF, "FormationMsg.scale"),
    (FormationMsg, "matrix", [], "FormationMsg.matrix"),
    (FormationMsg, "matrix.0.0", 1.0, "FormationMsg.matrix[0][0]"),
    (FormationMsg, "matrix.1.2", NAN, "FormationMsg.matrix[1][2]"),
    (FormationMsg, "matrix.1.2", -1.0, "FormationMsg.matrix[1][2]"),
    (FormationMsg, "matrix.1", [2, 1, 1.0], "FormationMsg.matrix[1]"),
    (FormationMsg, "matrix.1.0", 3, "FormationMsg.matrix: formation matrix column 2: duplicate"),
    (FormationMsg, "matrix.0.1", 2, "FormationMsg.matrix: formation matrix"),  # no root
    (FormationMsg, "nominal.2.1", 9, "FormationMsg.nominal: formation matrix column 2"),
    (FormationMsg, "shape", "blob", "FormationMsg.shape"),
    (FormationMsg, "nominal_shape", 3, "FormationMsg.nominal_shape"),
    (FormationMsg, "spacing", 0.0, "FormationMsg.spacing"),
    (FormationMsg, "waypoint", [1.0], "FormationMsg.waypoint"),
    (FormationMsg, "goal", [1.0, NAN], "FormationMsg.goal[1]"),
    (FormationMsg, "route.1", [1.0, "x"], "FormationMsg.route[1][1]"),
    (FormationMsg, "route", [[0.0, 0.0]] * 10_001, "FormationMsg.route"),
    (FormationMsg, "route_index", 3, "FormationMsg.route_index"),
    (FormationMsg, "reason", "x" * (MAX_TEXT + 1), "FormationMsg.reason"),
    (FormationMsg, "stopped", 1, "FormationMsg.stopped"),
    (FormationMsg, "t", _DELETE, "FormationMsg.t: missing field"),
    (ClockMsg, "mode", "fast", "ClockMsg.mode"),
    (ClockMsg, "dt", 0.0, "ClockMsg.dt"),
    (ClockMsg, "tick", -5, "ClockMsg.tick"),
    (TruthMsg, "poses", b"\x00" * 40, "TruthMsg.poses"),
    (TruthMsg, "poses", np.array([[0, 0, 0], [0, NAN, 0]], "<f8").tobytes(), "TruthMsg.poses"),
    (TruthMsg, "nrids", [1, 1], "TruthMsg.nrids"),
    (TruthMsg, "nrids.1", 0, "TruthMsg.nrids[1]"),
    (TruthMsg, "alive", [True], "TruthMsg.alive"),
    (TruthMsg, "alive.0", 1, "TruthMsg.alive[0]"),
    (TruthMsg, "robot_robot", -1, "TruthMsg.robot_robot"),
    (EventMsg, "source", 7, "EventMsg.source"),
    (EventMsg, "text", "x" * (MAX_TEXT + 1), "EventMsg.text"),
    (MissionMsg, "mission", [], "MissionMsg.mission"),
    (MissionMsg, "mission.swarm_id", "a/b", "MissionMsg.mission.swarm_id"),
    (MissionMsg, "mission.dt_s", -0.1, "MissionMsg.mission.dt_s"),
    (MissionMsg, "mission.robot.lidar.beams", 0, "MissionMsg.mission.robot.lidar.beams"),
    (MissionMsg, "mission.robot.encoder_lines", 1024.0, "MissionMsg.mission.robot.encoder_lines"),
    (MissionMsg, "mission.robot.sensing_range_m", _DELETE, "mission.robot.sensing_range_m"),
    (MissionMsg, "mission.starts.1.0", 1, "MissionMsg.mission.starts"),
    (MissionMsg, "mission.starts.1.2", INF, "MissionMsg.mission.starts[1][2]"),
    (MissionMsg, "mission.formation.1.1", 2, "MissionMsg.mission.formation"),
    (MissionMsg, "mission.goal", None, "MissionMsg.mission.goal"),
]


@pytest.mark.parametrize(
    ("cls", "path", "value", "expected"),
    REJECTS,
    ids=[f"{c.__name__}.{p}={str(v)[:12]}" for c, p, v, _ in REJECTS],
)
def test_malformed_field_is_rejected_naming_the_field(
    cls: type, path: str, value: Any, expected: str
) -> None:
    m = as_map(EXAMPLES[cls])
    _set(path, value)(m)
    with pytest.raises(DecodeError) as err:
        decode(cls, msgpack.packb(m))
    assert expected in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (b"", "not a valid msgpack payload"),
        (b"\xc1", "not a valid msgpack payload"),  # reserved byte
        (msgpack.packb({"v": 1}) + b"\x00", "not a valid msgpack payload"),  # extra data
        (b"\x91" * 5000, "not a valid msgpack payload"),  # deep nesting
        (msgpack.packb(msgpack.ExtType(1, b"xy")), "not a valid msgpack payload"),
        (msgpack.packb({1: 2}, strict_types=False), "not a valid msgpack payload"),
        (msgpack.packb([1, 2]), "expected a msgpack map"),
        (b"\x00" * (MAX_PAYLOAD_BYTES + 1), "exceeds"),
        ("a string", "expected bytes"),
    ],
)
def test_malformed_payload_is_rejected(data: Any, expected: str) -> None:
    with pytest.raises(DecodeError, match=expected):
        decode(PoseMsg, data)


@given(
    bits=hnp.arrays(
        np.uint32,
        st.integers(0, 64),
        elements=st.one_of(
            st.integers(0, 2**32 - 1),  # any float32 at all, NaNs and negatives included
            st.sampled_from([0x00000000, 0x80000000, 0x7F7FFFFF, 0x7F800000, 0xFF800000]),
        ),
    )
)
def test_ranges_are_accepted_exactly_when_finite_and_not_negative(bits: np.ndarray) -> None:
    """The decoder's one-reduction test on the bits agrees with the plain comparison, -0.0
    included; a rejection names the first bad beam."""
    ranges = bits.astype("<u4").view("<f4")
    msg = dataclasses.replace(EXAMPLES[SensorsMsg], ranges=ranges)
    with np.errstate(invalid="ignore"):
        good = (ranges >= 0) & (ranges < np.inf)
    if good.all():
        decoded = decode(SensorsMsg, encode(msg))
        assert decoded.ranges.view("<u4").tolist() == bits.tolist()
    else:
        with pytest.raises(
            DecodeError, match=rf"SensorsMsg\.ranges\[{int(np.flatnonzero(~good)[0])}\]"
        ):
            decode(SensorsMsg, encode(msg))


def test_decode_accepts_bytearray_and_memoryview() -> None:
    raw = encode(EXAMPLES[PoseMsg])
    assert decode(PoseMsg, bytearray(raw)) == EXAMPLES[PoseMsg]
    assert decode(PoseMsg, memoryview(raw)) == EXAMPLES[PoseMsg]


def test_open_space_rho_and_d_max_may_be_infinite() -> None:
    out = decode(FormationMsg, encode(EXAMPLES[FormationMsg]))
    assert out.rho == math.inf and out.d_max == math.inf


def test_ints_are_accepted_for_float_fields() -> None:
    m = as_map(EXAMPLES[PoseMsg])
    m["x"] = 3
    assert decode(PoseMsg, msgpack.packb(m)).x == 3.0


def test_decoded_arrays_are_read_only() -> None:
    s = decode(SensorsMsg, encode(EXAMPLES[SensorsMsg]))
    assert s.ranges.dtype == np.float32 and s.ranges.ndim == 1
    with pytest.raises(ValueError):
        s.ranges[0] = 1.0
    t = decode(TruthMsg, encode(EXAMPLES[TruthMsg]))
    assert t.poses.shape == (2, 3)
    with pytest.raises(ValueError):
        t.poses[0, 0] = 1.0


def test_messages_are_immutable() -> None:
    for msg in EXAMPLES.values():
        field = dataclasses.fields(msg)[0].name
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(msg, field, None)


def test_payload_carries_schema_version_and_type() -> None:
    names = set()
    for cls, msg in EXAMPLES.items():
        m = as_map(msg)
        assert m["v"] == SCHEMA_VERSION
        names.add(m["type"])
        with pytest.raises(DecodeError, match="type"):
            other = next(c for c in CLASSES if c is not cls)
            decode(other, encode(msg))
    assert len(names) == len(EXAMPLES)


def test_encode_and_decode_reject_non_message_types() -> None:
    with pytest.raises(TypeError):
        encode(object())
    with pytest.raises(TypeError):
        decode(dict, b"\x80")


def test_numpy_scalars_encode_like_python_numbers() -> None:
    msg = CmdMsg(np.int64(3), np.int64(1), np.int64(1), np.float32(0.5), np.float64(1.0))
    assert decode(CmdMsg, encode(msg)) == CmdMsg(3, 1, 1, 0.5, 1.0)


def test_a_republished_formation_state_reuses_its_decoded_matrices() -> None:
    ex = EXAMPLES[FormationMsg]
    first = decode(FormationMsg, encode(ex))
    heartbeat = decode(FormationMsg, encode(dataclasses.replace(ex, t=1.0)))
    assert first == ex and heartbeat.t == 1.0
    assert heartbeat.matrix is first.matrix and heartbeat.nominal is first.matrix
    other = library_shape("column", 3, 1.3)
    changed = decode(FormationMsg, encode(dataclasses.replace(ex, matrix=other)))
    assert changed.matrix == other and changed.matrix is not first.matrix


@pytest.mark.parametrize(
    ("column", "value"),
    [(0, True), (0, 1.0), (1, True), (2, math.nan), (2, -1.0), (3, math.inf)],
)
def test_a_decoded_matrix_does_not_let_a_malformed_copy_through(column: int, value: Any) -> None:
    """The cache is keyed after the type checks: True == 1 and 1.0 == 1 must still fail."""
    ex = EXAMPLES[FormationMsg]
    decode(FormationMsg, encode(ex))  # the valid matrix is known now
    raw = msgpack.unpackb(encode(ex))
    raw["matrix"][1][column] = value  # robot 2's column
    with pytest.raises(DecodeError, match=r"FormationMsg\.matrix"):
        decode(FormationMsg, msgpack.packb(raw))


@pytest.mark.parametrize(("row", "column"), [(0, 2), (0, 3), (1, 3)])  # l_d of the root, phi_d
def test_a_cached_matrix_keeps_the_sign_of_a_zero(row: int, column: int) -> None:
    """0.0 == -0.0 and they hash alike: a matrix cached with one must not answer for the
    other, or the decoded state re-encodes to other bytes (hypothesis found it)."""
    ex = EXAMPLES[FormationMsg]
    raw = msgpack.unpackb(encode(ex))
    raw["matrix"][row][column] = 0.0
    plus = msgpack.packb(raw)
    raw["matrix"][row][column] = -0.0
    minus = msgpack.packb(raw)
    for payload in (plus, minus, plus):
        assert encode(decode(FormationMsg, payload)) == payload


def test_the_matrix_cache_is_bounded() -> None:
    from swarm import messages

    ex = EXAMPLES[FormationMsg]
    for k in range(messages.MATRIX_CACHE_SIZE + 10):
        m = FormationMatrix.from_columns([[1, 0, 0, 0], [2, 1, 1.0 + k / 100, math.pi]])
        decode(FormationMsg, encode(dataclasses.replace(ex, matrix=m, nominal=m)))
    assert messages._matrix_of.cache_info().currsize <= messages.MATRIX_CACHE_SIZE
