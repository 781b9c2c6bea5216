"""Control law: virtual follower (eq. 13), tracking error (eq. 16-17), saturation (eq. 34),
closed-loop convergence of the follower and the leader's go-to."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm.control import (
    ControlGains,
    Limits,
    follow_command,
    formation_error,
    goto_command,
    kanayama,
    saturate,
    tracking_error,
    virtual_follower,
    virtual_follower_twist,
)
from swarm.kinematics import Pose2D, Twist, unicycle_step, wheels_from_body, wrap_angle
from swarm.params import RobotParams

DT_S = 0.1  # [s] paper §5.1
L_D = 1.3  # [m]
PHI_D = 3 * math.pi / 4  # [rad]
LIMITS = Limits(
    v_max=0.7, w_max=1.0, wheel_speed_max=0.7 / 0.05, wheel_radius_m=0.05, half_axle_m=0.15
)
GAINS = ControlGains()
TOL_M = 0.05


def step(pose: Pose2D, cmd: Twist) -> Pose2D:
    x, y, th = unicycle_step(pose.x, pose.y, pose.theta, cmd.v, cmd.omega, DT_S)
    return Pose2D(float(x), float(y), float(th))


def simulate(leader, follower, leader_twist_at, duration_s, l_d=L_D, phi_d=PHI_D):
    """Closed loop in pure numpy; returns (errors [m] per step, final follower, final leader)."""
    errors = []
    for k in range(round(duration_s / DT_S)):
        tw = leader_twist_at(k * DT_S)
        errors.append(formation_error(follower, virtual_follower(leader, l_d, phi_d)))
        cmd = follow_command(follower, leader, tw, l_d, phi_d, GAINS, LIMITS)
        leader, follower = step(leader, tw), step(follower, cmd)
    errors.append(formation_error(follower, virtual_follower(leader, l_d, phi_d)))
    return np.array(errors), follower, leader


def within_limits(cmd: Twist, limits: Limits, eps: float = 1e-9) -> bool:
    w_l, w_r = wheels_from_body(cmd.v, cmd.omega, limits.wheel_radius_m, limits.half_axle_m)
    return (
        -eps <= cmd.v <= limits.v_max + eps
        and abs(cmd.omega) <= limits.w_max + eps
        and max(abs(w_l), abs(w_r)) <= limits.wheel_speed_max + eps
    )


# -- virtual follower (eq. 13) -------------------------------------------------------------


def test_virtual_follower_straight_behind_is_l_behind_leader():
    vf = virtual_follower(Pose2D(0.0, 0.0, 0.0), 2.0, math.pi)
    assert vf.x == pytest.approx(-2.0)
    assert vf.y == pytest.approx(0.0, abs=1e-12)


def test_virtual_follower_paper_offset_is_rear_left():
    leader = Pose2D(1.0, 2.0, math.pi / 4)
    vf = virtual_follower(leader, L_D, PHI_D)
    # theta_L + phi_d = pi: 1.3 m straight along -x from the leader.
    assert vf.x == pytest.approx(1.0 - 1.3)
    assert vf.y == pytest.approx(2.0, abs=1e-12)
    assert vf.theta == leader.theta
    assert math.hypot(vf.x - leader.x, vf.y - leader.y) == pytest.approx(L_D)


def test_virtual_follower_twist_turns_with_leader():
    ref = virtual_follower_twist(Twist(0.5, 0.1), L_D, PHI_D)
    assert ref.omega == 0.1
    assert ref.v == pytest.approx(0.5 - 0.1 * 1.3 * math.sin(PHI_D))
    assert ref.v == pytest.approx(0.408076, abs=1e-6)


# -- tracking error (eq. 16-17) ------------------------------------------------------------


def test_tracking_error_is_in_follower_frame():
    # Follower facing +y; target 1 m ahead (+y) and 0.5 m to its right (+x).
    e = tracking_error(Pose2D(0.0, 0.0, math.pi / 2), Pose2D(0.5, 1.0, math.pi / 2))
    assert e == pytest.approx((1.0, -0.5, 0.0), abs=1e-12)


def test_tracking_error_rotated_and_translated():
    e_x, e_y, e_th = tracking_error(Pose2D(1.0, 1.0, math.pi), Pose2D(0.0, 3.0, 0.5))
    assert e_x == pytest.approx(1.0)
    assert e_y == pytest.approx(-2.0)
    assert e_th == pytest.approx(0.5 - math.pi)


def test_tracking_error_heading_is_wrapped():
    _, _, e_th = tracking_error(Pose2D(0, 0, 3.0), Pose2D(0, 0, -3.0))
    assert e_th == pytest.approx(2 * math.pi - 6.0)
    assert -math.pi < e_th <= math.pi


def test_kanayama_zero_error_feeds_reference_forward():
    assert kanayama((0.0, 0.0, 0.0), Twist(0.4, 0.2), GAINS) == Twist(0.4, 0.2)


def test_kanayama_corrects_each_error_component():
    g = ControlGains(k_x=1.0, k_y=9.0, k_theta=6.0)
    cmd = kanayama((0.2, 0.1, 0.3), Twist(0.5, 0.1), g)
    assert cmd.v == pytest.approx(0.5 * math.cos(0.3) + 0.2)
    assert cmd.omega == pytest.approx(0.1 + 0.5 * (0.9 + 6.0 * math.sin(0.3)))


# -- saturation (eq. 34) -------------------------------------------------------------------


def test_limits_from_params_uses_robot_geometry():
    lim = Limits.from_params(RobotParams())
    assert (lim.v_max, lim.w_max, lim.wheel_radius_m, lim.half_axle_m) == (0.7, 1.0, 0.05, 0.15)
    assert lim.wheel_speed_max == pytest.approx(14.0)


def test_gains_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        GAINS.k_x = 2.0  # type: ignore[misc]


def test_saturate_never_reverses_and_clamps_turn_rate():
    assert saturate(Twist(-0.3, 0.0), LIMITS) == Twist(0.0, 0.0)
    assert saturate(Twist(0.0, -5.0), LIMITS) == Twist(0.0, -1.0)


def test_saturate_wheel_limit_keeps_curvature():
    cmd = saturate(Twist(0.7, 1.0), LIMITS)
    # w_R = (0.7 + 0.15) / 0.05 = 17 rad/s > 14: both scaled by 14/17.
    assert cmd.v == pytest.approx(0.7 * 14 / 17)
    assert cmd.omega == pytest.approx(14 / 17)
    assert cmd.omega / cmd.v == pytest.approx(1.0 / 0.7)


def test_saturate_non_finite_gives_stop():
    assert saturate(Twist(math.nan, 0.5), LIMITS) == Twist(0.0, 0.0)


finite = st.floats(min_value=-50, max_value=50, allow_nan=False)


@given(v=finite, w=finite)
def test_saturated_twist_obeys_all_limits(v, w):
    cmd = saturate(Twist(v, w), LIMITS)
    assert within_limits(cmd, LIMITS)
    assert cmd.omega * w >= 0  # never turns the other way


@given(v=st.floats(0.0, 0.7), w=st.floats(-1.0, 1.0))
def test_twist_within_limits_is_unchanged(v, w):
    cmd = Twist(v, w)
    if within_limits(cmd, LIMITS, eps=0.0):
        assert saturate(cmd, LIMITS) == cmd


# -- closed loop ---------------------------------------------------------------------------


def constant_turn(t):
    return Twist(0.5, 0.1)


def varying_turn(t):
    return Twist(0.5, 0.1 + 0.25 * math.sin(0.08 * t))  # |w| <= 0.35 rad/s


START_OFFSETS = [  # (dx [m], dy [m], heading [rad]) of the follower from its slot, 2 m away
    (0.0, 2.0, 0.0),
    (0.0, -2.0, 0.0),
    (-2.0, 0.0, 0.0),
    (2.0, 0.0, 0.0),  # ahead of its slot: must wait
    (math.sqrt(2), math.sqrt(2), 1.0),
    (0.0, 2.0, math.pi),  # facing backwards
]


@pytest.mark.parametrize("leader_twist_at", [constant_turn, varying_turn])
@pytest.mark.parametrize("offset", START_OFFSETS)
def test_follower_converges_to_slot_and_stays(offset, leader_twist_at):
    leader = Pose2D(0.0, 0.0, 0.0)
    slot = virtual_follower(leader, L_D, PHI_D)
    follower = Pose2D(slot.x + offset[0], slot.y + offset[1], offset[2])
    errors, _, _ = simulate(leader, follower, leader_twist_at, duration_s=120.0)
    assert errors[0] == pytest.approx(2.0)
    converged = int(np.argmax(errors < TOL_M))
    assert errors[converged] < TOL_M
    assert converged * DT_S < 20.0  # within 20 s
    settled = converged + int(10.0 / DT_S)  # and from 10 s later on, never beyond tolerance
    assert errors[settled:].max() < TOL_M
    assert errors[-200:].max() < 0.03  # steady tracking on the curved path


def test_follower_tracks_constant_turn_without_steady_error():
    # Starting on the slot with the leader's heading (eq. 13): the slot also slides sideways
    # at w_L l_d cos(phi_d) = -0.092 m/s, so the follower settles at a heading offset and
    # then tracks exactly (no steady lateral error).
    leader = Pose2D(0.0, 0.0, 0.0)
    follower = virtual_follower(leader, L_D, PHI_D)
    errors, follower, leader = simulate(leader, follower, constant_turn, duration_s=60.0)
    assert errors.max() < 0.03
    assert errors[-1] < 1e-6
    offset = math.atan2(0.1 * L_D * math.cos(PHI_D), 0.5 - 0.1 * L_D * math.sin(PHI_D))
    assert wrap_angle(follower.theta - leader.theta) == pytest.approx(offset, abs=1e-6)


@pytest.mark.parametrize(
    "offset",
    [(0.0, 1.5, 0.0), (-1.5, 0.0, 0.0), (1.5, 0.0, 0.0), (1.06, 1.06, 2.0), (0.0, -1.5, math.pi)],
)
def test_follower_reaches_slot_when_leader_is_stationary(offset):
    leader = Pose2D(2.0, -1.0, 0.7)
    slot = virtual_follower(leader, L_D, PHI_D)
    follower = Pose2D(slot.x + offset[0], slot.y + offset[1], offset[2])
    errors, follower, _ = simulate(leader, follower, lambda t: Twist(0.0, 0.0), 60.0)
    assert errors[0] == pytest.approx(1.5, abs=1e-3)
    assert errors[-1] < TOL_M
    assert abs(wrap_angle(follower.theta - leader.theta)) < 0.1
    # No chattering at the end: the follower is at rest.
    cmd = follow_command(follower, leader, Twist(0.0, 0.0), L_D, PHI_D, GAINS, LIMITS)
    assert abs(cmd.v) < 1e-3
    assert abs(cmd.omega) < 0.05


def test_follower_settles_when_leader_stops():
    def drive_then_stop(t):
        return Twist(0.5, 0.2) if t < 20.0 else Twist(0.0, 0.0)

    leader = Pose2D(0.0, 0.0, 0.0)
    follower = Pose2D(-2.0, 0.5, 0.0)
    errors, follower, leader = simulate(leader, follower, drive_then_stop, 60.0)
    assert errors[-1] < TOL_M
    assert abs(wrap_angle(follower.theta - leader.theta)) < 0.1


def test_follow_command_is_always_within_limits():
    rng = np.random.default_rng(7)
    for _ in range(500):
        f = Pose2D(*rng.uniform(-3, 3, 2), rng.uniform(-math.pi, math.pi))
        lead = Pose2D(*rng.uniform(-3, 3, 2), rng.uniform(-math.pi, math.pi))
        tw = Twist(rng.uniform(0, 0.7), rng.uniform(-1, 1))
        assert within_limits(follow_command(f, lead, tw, L_D, PHI_D, GAINS, LIMITS), LIMITS)


def test_follow_command_is_continuous_in_leader_speed():
    follower = Pose2D(-1.0, 1.2, 0.3)
    leader = Pose2D(0.0, 0.0, 0.0)
    cmds = [
        follow_command(follower, leader, Twist(v, 0.0), L_D, PHI_D, GAINS, LIMITS)
        for v in np.linspace(0.0, 0.2, 401)
    ]
    dv = np.abs(np.diff([c.v for c in cmds]))
    dw = np.abs(np.diff([c.omega for c in cmds]))
    assert dv.max() < 0.02
    assert dw.max() < 0.05


# -- go-to (leader) ------------------------------------------------------------------------


@pytest.mark.parametrize("heading", [0.0, 1.5, math.pi, -2.5])
def test_goto_reaches_target_and_stops(heading):
    pose = Pose2D(0.0, 0.0, heading)
    target = (4.0, 3.0)
    for _ in range(400):
        cmd = goto_command(pose, target, 0.5, LIMITS)
        assert within_limits(cmd, LIMITS)
        pose = step(pose, cmd)
    assert math.hypot(pose.x - 4.0, pose.y - 3.0) < 0.05
    assert goto_command(pose, target, 0.5, LIMITS) == Twist(0.0, 0.0)


def test_goto_turns_in_place_when_target_is_behind():
    cmd = goto_command(Pose2D(0.0, 0.0, 0.0), (-5.0, 0.1), 0.5, LIMITS)
    assert cmd.v == 0.0
    assert cmd.omega == pytest.approx(1.0)  # saturated at w_max, turning left


def test_goto_cruises_far_away_and_slows_near():
    far = goto_command(Pose2D(0.0, 0.0, 0.0), (10.0, 0.0), 0.5, LIMITS)
    near = goto_command(Pose2D(0.0, 0.0, 0.0), (0.4, 0.0), 0.5, LIMITS)
    assert far == Twist(0.5, 0.0)
    assert near.v == pytest.approx(0.2)


def test_formation_error_is_euclidean_position_error():
    assert formation_error(Pose2D(1.0, 1.0, 0.0), Pose2D(4.0, 5.0, 2.0)) == pytest.approx(5.0)
