"""Local avoidance (agents.avoidance): the clearance kernel and what it guarantees."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import agents.avoidance as avoidance_mod
from agents.avoidance import (
    _V_FRACTIONS,
    AvoidanceParams,
    _one_arc,
    arc_rollout,
    avoid,
    clearance_along,
    command_clearance,
    keeps_clear,
    reach_m,
    window_rollout,
)
from swarm.kinematics import Twist

PARAMS = AvoidanceParams(body_radius_m=0.2, margin_m=0.2, v_max=0.5, w_max=2.0)


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.tuples(st.floats(0, 0.5), st.floats(-2, 2)), min_size=1, max_size=20),
    st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=0, max_size=60),
)
def test_clearance_along_is_the_smallest_point_to_path_distance(twists, points):
    v, w = np.array(twists).T
    paths = arc_rollout(v, w, 1.5, 8)
    pts = np.array(points).reshape(-1, 2)
    for compiled in (True, False):
        got = clearance_along(paths, pts, compiled=compiled)
        for k in range(len(v)):
            want = min((math.dist(q, p) for q in paths[k] for p in pts), default=math.inf)
            assert got[k] == pytest.approx(want, abs=1e-6)


needs_kernel = pytest.mark.skipif(
    avoidance_mod._KERNEL is None, reason="agents._avoidance_kernel not built (no C compiler)"
)


@needs_kernel
@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-1.0, 1.0), st.floats(-3, 3)), min_size=1, max_size=80),
    st.integers(1, 12),
    st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=1, max_size=200),
)
def test_the_clearance_kernel_gives_the_numpy_doubles_bit_for_bit(twists, steps, points):
    v, w = np.array(twists).T
    paths = arc_rollout(v, w, 1.5, steps)
    pts = np.array(points)
    np.testing.assert_array_equal(
        clearance_along(paths, pts), clearance_along(paths, pts, compiled=False)
    )


@needs_kernel
def test_the_clearance_kernel_rejects_buffers_of_the_wrong_size():
    """A size mismatch is a ValueError, never a read past an array."""
    paths, pts = np.zeros((3, 8, 2)), np.zeros((5, 2))
    with pytest.raises(ValueError, match="3 paths of 8 steps"):
        avoidance_mod._KERNEL.clearance_along(np.empty(2), paths, pts, 3, 8)
    with pytest.raises(ValueError, match="points 24 bytes"):
        avoidance_mod._KERNEL.clearance_along(np.empty(3), paths, np.zeros(3), 3, 8)


def test_avoid_keeps_a_clear_command_and_turns_away_from_a_wall_ahead():
    cmd = Twist(0.5, 0.0)
    assert avoid(cmd, np.array([2.0, 0.0]), np.array([[0.0, 2.5]]), PARAMS) == (cmd, False)
    wall = np.column_stack([np.full(41, 0.6), np.linspace(-1.0, 1.0, 41)])
    safe, changed = avoid(cmd, np.array([2.0, 0.0]), wall, PARAMS)
    assert changed
    # whatever it chose keeps the body clear of the wall over the horizon
    path = arc_rollout(np.array([safe.v]), np.array([safe.omega]), 1.5, 8)
    assert clearance_along(path, wall)[0] >= PARAMS.body_radius_m


@settings(max_examples=200, deadline=None)
@given(
    v_top=st.floats(0.0, 2.0),
    w_max=st.floats(0.1, 4.0),
    samples=st.integers(1, 31),
    horizon=st.floats(0.1, 3.0),
    steps=st.integers(1, 12),
)
def test_the_window_of_candidates_is_the_general_rollout(v_top, w_max, samples, horizon, steps):
    """`avoid`'s candidates, from sines and cosines kept per parameter set: the twists it
    always tried (every v fraction, yaw rates evenly from -w_max to w_max, 0 among them for
    an odd count) and bit for bit their `arc_rollout` paths."""
    p = AvoidanceParams(0.2, 0.1, 1.0, w_max, horizon_s=horizon, steps=steps, omega_samples=samples)
    vs, ws, paths = window_rollout(v_top, p)
    np.testing.assert_array_equal(vs, np.repeat(_V_FRACTIONS * v_top, samples))
    np.testing.assert_array_equal(ws, np.tile(np.linspace(-w_max, w_max, samples), 5))
    np.testing.assert_array_equal(paths, arc_rollout(vs, ws, horizon, steps))
    assert window_rollout(v_top, p)[2] is not paths  # the paths are the caller's to keep


@settings(max_examples=200, deadline=None)
@given(
    v=st.floats(-2.0, 2.0),
    w=st.one_of(st.floats(-3.0, 3.0), st.floats(-1e-8, 1e-8), st.just(0.0)),
    horizon=st.floats(0.1, 3.0),
    steps=st.integers(1, 12),
)
def test_the_single_arc_of_the_fast_path_is_the_general_rollout(v, w, horizon, steps):
    """The per-tick check of the command rolls it out with `_one_arc`: bit for bit the
    positions `arc_rollout` gives for that twist, straight lines (w ~ 0) included."""
    general = arc_rollout(np.array([v]), np.array([w]), horizon, steps)
    np.testing.assert_array_equal(_one_arc(v, w, horizon, steps), general)


@settings(max_examples=200, deadline=None)
@given(
    cmd=st.tuples(st.floats(0.0, 0.5), st.floats(-2.0, 2.0)),
    goal=st.one_of(st.none(), st.tuples(st.floats(-3, 3), st.floats(-3, 3))),
    polar=st.lists(
        st.tuples(st.floats(0.05, 4.0), st.floats(-math.pi, math.pi)), min_size=0, max_size=80
    ),
    escape=st.sampled_from([0.0, 1.0, -1.0]),
)
def test_hits_beyond_the_reach_never_change_the_twist(cmd, goal, polar, escape):
    """The brain makes points only of the hits within `reach_m` (a hair more): the others
    must be ones `avoid` would leave out itself, whatever the command, goal and escape."""
    r, a = np.array(polar).reshape(-1, 2).T
    pts = np.column_stack([r * np.cos(a), r * np.sin(a)])
    near = r < reach_m(PARAMS) * (1.0 + 1e-9)
    g = None if goal is None else np.array(goal)
    assert avoid(Twist(*cmd), g, pts[near], PARAMS, escape) == avoid(
        Twist(*cmd), g, pts, PARAMS, escape
    )


scans = st.integers(1, 90).flatmap(
    lambda beams: st.tuples(
        st.lists(st.floats(0.0, 6.0, width=32), min_size=beams, max_size=beams),
        st.floats(0.0, 2 * math.pi, exclude_min=True),
    )
)


def _scan(ranges: list[float], fov: float, dtype: type) -> tuple[np.ndarray, np.ndarray]:
    a = np.linspace(-fov / 2, fov / 2, len(ranges))
    return np.array(ranges, dtype=dtype), np.column_stack([np.cos(a), np.sin(a)])


@settings(max_examples=300, deadline=None)
@given(
    scan=scans,
    dtype=st.sampled_from([np.float32, np.float64]),
    cmd=st.tuples(st.floats(-0.5, 0.5), st.floats(-2.0, 2.0)),
    bound=st.floats(0.0, 7.0),
    escape=st.sampled_from([0.0, 1.0, -1.0]),
)
def test_the_command_clearance_is_what_avoid_decides_a_clear_command_by(
    scan, dtype, cmd, bound, escape
):
    """The brain's one-call check of its command: kernel and numpy give the same double;
    where it says the command keeps clear, `avoid` on the same points keeps it unchanged; and
    `avoid` told this clearance (as the brain tells it) decides as it does measuring its own."""
    ranges, units = _scan(*scan, dtype)
    twist = Twist(*cmd)
    got = command_clearance(ranges, units, bound, twist, PARAMS)
    assert got == command_clearance(ranges, units, bound, twist, PARAMS, compiled=False)
    r = ranges.astype(float)
    pts = r[r < bound, None] * units[r < bound]
    if keeps_clear(got, PARAMS):
        assert avoid(twist, None, pts, PARAMS, escape) == (twist, False)
    else:
        assert avoid(twist, None, pts, PARAMS, escape)[1] is True
    goal = np.array([1.0, 0.3])
    told = avoid(twist, goal, pts, PARAMS, escape, nominal_clearance_m=got)
    assert told == avoid(twist, goal, pts, PARAMS, escape)
    want = min(
        (
            math.dist(q, p)
            for q in _one_arc(*cmd, 1.5, 8)[0]
            for p in pts
            if math.hypot(*p) < reach_m(PARAMS)
        ),
        default=math.inf,
    )
    assert got == pytest.approx(want, abs=1e-9)


@needs_kernel
def test_the_command_clearance_kernel_rejects_buffers_of_the_wrong_size():
    times = np.linspace(0.1, 1.5, 8)
    kernel = avoidance_mod._KERNEL
    with pytest.raises(ValueError, match="command_clearance"):  # 3 ranges, 4 unit vectors
        kernel.command_clearance(np.ones(3, np.float32), 4, np.ones((4, 2)), 1, 1, 0, 0, times)
    with pytest.raises(ValueError, match="command_clearance"):  # no such float
        kernel.command_clearance(np.ones(3, np.float32), 2, np.ones((3, 2)), 1, 1, 0, 0, times)
    with pytest.raises(ValueError, match="at most 256"):
        kernel.command_clearance(np.ones(3), 8, np.ones((3, 2)), 1, 1, 0, 0, np.ones(257))


@needs_kernel
@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=64))
def test_numpy_sin_and_cos_are_the_c_librarys_here(xs):
    """The command's arc is rolled out in C with the C library's sin and cos; numpy's float64
    ufuncs must give the same doubles for the kernel to match the numpy code bit for bit."""
    x = np.array(xs)
    assert np.sin(x).tolist() == [math.sin(v) for v in xs]
    assert np.cos(x).tolist() == [math.cos(v) for v in xs]


def _wall_facing(side: float, gap_m: float) -> np.ndarray:
    """A straight wall `gap_m` from the robot's centre that it faces at 75 degrees to its
    heading, on `side` (+1 left): every forward arc closes in on it."""
    a = side * math.radians(75.0)
    normal, along = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    return gap_m * normal + np.linspace(-1.5, 1.5, 61)[:, None] * along


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_a_robot_pinned_to_a_wall_turns_toward_its_goal_not_always_clockwise(side):
    """Closer to the wall than any twist may keep (even turning in place), the robot turns in
    place toward the open side where its goal is. Every turn in place has the same clearance,
    and taking the first of them turned it clockwise whichever side the wall was on."""
    wall = _wall_facing(side, PARAMS.body_radius_m + 0.04)  # under the 5 cm floor
    goal = np.array([1.5, -side * 1.0])  # ahead, away from the wall
    safe, changed = avoid(Twist(0.4, 0.0), goal, wall, PARAMS)
    assert changed and safe.v == 0.0
    assert math.copysign(1.0, safe.omega) == -side  # away from the wall, toward the goal


@pytest.mark.parametrize("escape", [1.0, -1.0])
def test_a_pinned_robot_keeps_the_escape_it_committed_to(escape):
    """A robot already turning out of a wedge one way is not swung the other way by a tick
    in which no twist keeps clear (the two directions alternated, and it stayed put)."""
    wall = _wall_facing(1.0, PARAMS.body_radius_m + 0.04)
    safe, changed = avoid(Twist(0.4, 0.0), np.array([1.5, -1.0]), wall, PARAMS, escape)
    assert changed and safe.v == 0.0 and math.copysign(1.0, safe.omega) == escape
