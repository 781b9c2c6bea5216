"""Kinematics and odometry (eq. 1-11)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm.kinematics import (
    Pose2D,
    body_from_wheels,
    odometry_step,
    robot_to_world,
    unicycle_step,
    wheel_travel_to_ticks,
    wheels_from_body,
    world_to_robot,
    wrap_angle,
)

R_WHEEL, HALF_AXLE, LINES = 0.05, 0.15, 1024
finite = st.floats(-50, 50, allow_nan=False)


@given(st.floats(-100, 100, allow_nan=False))
def test_wrap_angle_range_and_equivalence(a):
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


@given(finite, finite, st.floats(-4, 4), finite, finite)
def test_robot_world_round_trip(x, y, th, px, py):
    pose = Pose2D(x, y, th)
    back = world_to_robot(pose, robot_to_world(pose, [px, py]))
    assert np.allclose(back, [px, py], atol=1e-9)


def test_eq1_known_point():
    # robot at (2, 1) facing +y: a point 1 m ahead and 0.5 m left is at (1.5, 2).
    assert np.allclose(robot_to_world(Pose2D(2, 1, math.pi / 2), [1.0, 0.5]), [1.5, 2.0])


def test_unicycle_exact_arc_full_circle():
    # v / omega = radius 2 m: after 2 pi / omega seconds in 100 steps the robot is home.
    x, y, th = 0.0, 0.0, 0.0
    v, w = 0.5, 0.25
    steps = 100
    dt = (2 * math.pi / w) / steps
    for _ in range(steps):
        x, y, th = unicycle_step(x, y, th, v, w, dt)
    assert abs(x) < 1e-9 and abs(y) < 1e-9 and abs(wrap_angle(th)) < 1e-9


def test_unicycle_quarter_arc_lands_on_circle():
    x, y, th = unicycle_step(0.0, 0.0, 0.0, 1.0, 0.5, math.pi)  # quarter of a circle, radius 2
    assert np.allclose([x, y, th], [2.0, 2.0, math.pi / 2])


def test_unicycle_straight_line_is_exact():
    x, y, th = unicycle_step(1.0, 1.0, math.pi / 4, 2.0, 0.0, 0.5)
    assert np.allclose([x, y, th], [1 + math.sqrt(0.5), 1 + math.sqrt(0.5), math.pi / 4])


def test_unicycle_vectorised_matches_scalar():
    xs, ys, ths = unicycle_step([0.0, 1.0], [0.0, 2.0], [0.0, 1.0], [0.3, 0.5], [0.2, -0.7], 0.1)
    x1, y1, t1 = unicycle_step(1.0, 2.0, 1.0, 0.5, -0.7, 0.1)
    assert np.allclose([xs[1], ys[1], ths[1]], [x1, y1, t1])


@given(st.floats(-30, 30), st.floats(-30, 30))
def test_wheels_body_wheels_round_trip(wl, wr):
    v, w = body_from_wheels(wl, wr, R_WHEEL, HALF_AXLE)
    wl2, wr2 = wheels_from_body(v, w, R_WHEEL, HALF_AXLE)
    assert math.isclose(wl2, wl, abs_tol=1e-9) and math.isclose(wr2, wr, abs_tol=1e-9)


def test_wheel_sign_positive_omega_is_counter_clockwise():
    v, w = body_from_wheels(5.0, 10.0, R_WHEEL, HALF_AXLE)  # right wheel faster
    assert v == pytest.approx(0.375) and w == pytest.approx(0.05 * 5 / 0.3)
    assert w > 0


def test_odometry_from_quantised_ticks_closes_a_lap_within_1cm():
    """Drive a 2 m radius circle; ticks quantised at Z = 1024 (eq. 8-11)."""
    v, omega, dt = 0.5, 0.25, 0.1
    wl, wr = wheels_from_body(v, omega, R_WHEEL, HALF_AXLE)
    steps = round(2 * math.pi / omega / dt)
    rem = np.zeros(2)
    pose = Pose2D(0.0, 0.0, 0.0)
    tx, ty, tth = 0.0, 0.0, 0.0
    for _ in range(steps):
        ticks, rem = wheel_travel_to_ticks(np.array([wl, wr]) * dt, rem, LINES)
        pose = odometry_step(pose, int(ticks[0]), int(ticks[1]), R_WHEEL, HALF_AXLE, LINES)
        tx, ty, tth = unicycle_step(tx, ty, tth, v, omega, dt)
    assert math.hypot(pose.x - float(tx), pose.y - float(ty)) < 0.01
    assert abs(wrap_angle(pose.theta - float(tth))) < 0.01


def test_odometry_midpoint_heading():
    # Equal and opposite ticks: pure rotation, no translation.
    p = odometry_step(Pose2D(1, 1, 0), -100, 100, R_WHEEL, HALF_AXLE, LINES)
    ds = 2 * math.pi * R_WHEEL * 100 / LINES
    assert p.x == pytest.approx(1) and p.y == pytest.approx(1)
    assert p.theta == pytest.approx(ds / HALF_AXLE)


@given(st.floats(0, 20), st.integers(1, 500))
def test_tick_remainder_never_drifts(rate, steps):
    rem = np.zeros(1)
    total = 0
    for _ in range(steps):
        ticks, rem = wheel_travel_to_ticks(np.array([rate * 0.1]), rem, LINES)
        total += int(ticks[0])
    exact = rate * 0.1 * steps * LINES / (2 * math.pi)
    assert abs(total - exact) < 1.0 + 1e-6


def test_pose_is_immutable():
    p = Pose2D(0, 0, 0)
    with pytest.raises(AttributeError):
        p.x = 1.0  # type: ignore[misc]


# -- the scalar fast paths agree with the array paths ------------------------------------------
@given(st.floats(-100, 100, allow_nan=False))
def test_wrap_angle_scalar_path_matches_array_path(a):
    assert isinstance(wrap_angle(a), float)
    assert wrap_angle(a) == pytest.approx(float(wrap_angle(np.array([a]))[0]), abs=1e-12)


@given(finite, finite, st.floats(-4, 4), st.floats(-2, 2), st.floats(-5, 5), st.floats(0, 1))
def test_unicycle_step_scalar_path_matches_array_path(x, y, th, v, w, dt):
    scalar = unicycle_step(x, y, th, v, w, dt)
    array = unicycle_step(np.array([x]), np.array([y]), np.array([th]), [v], [w], dt)
    assert all(isinstance(c, float) for c in scalar)
    for s, a in zip(scalar[:2], array[:2], strict=True):
        assert s == pytest.approx(float(a[0]), abs=1e-9)
    assert math.cos(scalar[2] - float(array[2][0])) == pytest.approx(1.0, abs=1e-12)


@given(st.floats(-2, 2), st.floats(-5, 5))
def test_wheels_from_body_scalar_path_matches_array_path(v, w):
    scalar = wheels_from_body(v, w, R_WHEEL, HALF_AXLE)
    array = wheels_from_body(np.array([v]), np.array([w]), R_WHEEL, HALF_AXLE)
    assert scalar == pytest.approx((float(array[0][0]), float(array[1][0])), abs=1e-12)


@given(finite, finite, st.floats(-4, 4), finite, finite)
def test_world_to_robot_single_point_matches_array_path(x, y, th, px, py):
    pose = Pose2D(x, y, th)
    one = world_to_robot(pose, [px, py])
    many = world_to_robot(pose, np.array([[px, py]]))[0]
    assert one.shape == (2,)
    np.testing.assert_allclose(one, many, atol=1e-9)
