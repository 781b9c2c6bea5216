"""Leader-follower control law (paper eq. 13-17, 34; DESIGN.md §4 "Control law").

The follower tracks its virtual follower (eq. 13) with the Kanayama tracking law, saturated to
the velocity limits of eq. 34 and to the wheel limits. When the reference barely moves (leader
stopped or waiting) the follower blends in a point-stabilising law so it still reaches its slot.
Pure functions over scalars: no I/O, no clocks, no state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm.kinematics import Pose2D, Twist, wheels_from_body, wrap_angle
from swarm.params import RobotParams


@dataclass(frozen=True)
class ControlGains:
    """Gains of the follower law.

    Kanayama tracking (used while the reference moves): k_x [1/s], k_y [1/m^2], k_theta [1/m].
    k_theta = 2 sqrt(k_y) makes the linearised lateral error critically damped at every
    reference speed v_r (characteristic s^2 + v_r k_theta s + v_r^2 k_y); k_y = 9 gives a
    natural frequency 3 v_r (1.5 rad/s at 0.5 m/s, 0.15 rad per 0.1 s step: far from the
    discrete stability limit) and keeps the error on a varying-curvature path under 2 cm.

    Point stabilisation (used while the reference is still, polar law of Astolfi):
    k_rho [1/s], k_alpha [1/s], k_beta [1/s] with k_beta < 0 < k_rho < k_alpha.
    v_blend [m/s]: reference speed above which pure Kanayama is used.
    tolerance_m [m]: position error under which a still follower only aligns its heading.
    """

    k_x: float = 1.0
    k_y: float = 9.0
    k_theta: float = 6.0
    k_rho: float = 0.5
    k_alpha: float = 1.5
    k_beta: float = -0.5
    v_blend: float = 0.05
    tolerance_m: float = 0.02


@dataclass(frozen=True)
class Limits:
    """Velocity limits of eq. 34 and the wheel limit, with the geometry to check it.

    v_max [m/s], w_max [rad/s], wheel_speed_max [rad/s], wheel_radius_m r, half_axle_m R.
    """

    v_max: float
    w_max: float
    wheel_speed_max: float
    wheel_radius_m: float
    half_axle_m: float

    @classmethod
    def from_params(cls, p: RobotParams) -> Limits:
        """Limits of a robot described by `RobotParams`.

        >>> round(Limits.from_params(RobotParams()).wheel_speed_max, 9)
        14.0
        """
        return cls(
            v_max=p.v_max,
            w_max=p.w_max,
            wheel_speed_max=p.wheel_speed_max,
            wheel_radius_m=p.wheel_radius_m,
            half_axle_m=p.half_axle_m,
        )


def virtual_follower(leader: Pose2D, l_d: float, phi_d: float) -> Pose2D:
    """Pose the follower should hold relative to `leader` (eq. 13).

    l_d [m] and phi_d [rad] are the desired distance and bearing, phi_d relative to the
    leader's heading (pi = straight behind). The virtual follower keeps the leader's heading.

    >>> virtual_follower(Pose2D(0, 0, 0), 1.0, math.pi).x
    -1.0
    """
    a = leader.theta + phi_d
    return Pose2D(leader.x + l_d * math.cos(a), leader.y + l_d * math.sin(a), leader.theta)


def virtual_follower_twist(leader_twist: Twist, l_d: float, phi_d: float) -> Twist:
    """Reference motion (v_r [m/s], w_r [rad/s]) of the virtual follower (from eq. 13).

    Differentiating eq. 13: the virtual follower turns with the leader, w_r = w_L, and moves
    along the leader's heading at v_r = v_L - w_L l_d sin(phi_d). (It also slides sideways at
    w_L l_d cos(phi_d); `follow_command` accounts for that, see `virtual_follower_velocity`.)

    >>> virtual_follower_twist(Twist(0.5, 0.1), 1.0, math.pi / 2)
    Twist(v=0.4, omega=0.1)
    """
    return Twist(leader_twist.v - leader_twist.omega * l_d * math.sin(phi_d), leader_twist.omega)


def virtual_follower_velocity(leader_twist: Twist, l_d: float, phi_d: float) -> tuple[float, float]:
    """Velocity [m/s] of the virtual follower in the leader's frame: (along, lateral).

    along = v_L - w_L l_d sin(phi_d) (the v_r of `virtual_follower_twist`),
    lateral = w_L l_d cos(phi_d).

    >>> [round(c, 6) for c in virtual_follower_velocity(Twist(0.5, 0.1), 1.0, math.pi)]
    [0.5, -0.1]
    """
    along = leader_twist.v - leader_twist.omega * l_d * math.sin(phi_d)
    lateral = leader_twist.omega * l_d * math.cos(phi_d)
    return along, lateral


def tracking_error(follower: Pose2D, target: Pose2D) -> tuple[float, float, float]:
    """Tracking error (e_x [m], e_y [m], e_theta [rad]) in the follower's frame (eq. 16-17).

    e = T(theta_F) (P_target - P_F), e_theta = wrap(theta_target - theta_F).

    >>> [round(e, 6) for e in tracking_error(Pose2D(0, 0, math.pi / 2), Pose2D(1, 2, 0))]
    [2.0, -1.0, -1.570796]
    """
    dx = target.x - follower.x
    dy = target.y - follower.y
    c, s = math.cos(follower.theta), math.sin(follower.theta)
    return c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(target.theta - follower.theta))


def kanayama(error: tuple[float, float, float], reference: Twist, gains: ControlGains) -> Twist:
    """Kanayama tracking law (DESIGN.md §4 "Control law"); not saturated.

    v = v_r cos e_theta + k_x e_x, w = w_r + v_r (k_y e_y + k_theta sin e_theta).

    >>> kanayama((0.0, 0.0, 0.0), Twist(0.5, 0.1), ControlGains())
    Twist(v=0.5, omega=0.1)
    """
    e_x, e_y, e_th = error
    v_r, w_r = reference.v, reference.omega
    v = v_r * math.cos(e_th) + gains.k_x * e_x
    w = w_r + v_r * (gains.k_y * e_y + gains.k_theta * math.sin(e_th))
    return Twist(v, w)


def saturate(cmd: Twist, limits: Limits) -> Twist:
    """Clamp to 0 <= v <= v_max, |w| <= w_max (eq. 34), then to the wheel limits.

    The wheel limit |w_L|, |w_R| <= wheel_speed_max scales v and w together, so the curvature
    w / v is kept. Non-finite commands give zero.

    >>> cmd = saturate(Twist(1.0, 2.0), Limits(0.7, 1.0, 14.0, 0.05, 0.15))
    >>> round(cmd.v, 6), round(cmd.omega, 6)
    (0.576471, 0.823529)
    """
    if not (math.isfinite(cmd.v) and math.isfinite(cmd.omega)):
        return Twist(0.0, 0.0)
    v = min(max(cmd.v, 0.0), limits.v_max)
    w = min(max(cmd.omega, -limits.w_max), limits.w_max)
    w_l, w_r = wheels_from_body(v, w, limits.wheel_radius_m, limits.half_axle_m)
    peak = max(abs(w_l), abs(w_r))
    if peak > limits.wheel_speed_max:
        scale = limits.wheel_speed_max / peak
        v, w = v * scale, w * scale
    return Twist(v, w)


def _smoothstep(x: float) -> float:
    """0 for x <= 0, 1 for x >= 1, C1-continuous in between."""
    t = min(max(x, 0.0), 1.0)
    return t * t * (3.0 - 2.0 * t)


def stabilise_command(pose: Pose2D, target: Pose2D, gains: ControlGains) -> Twist:
    """Point stabilisation to a full pose, forward only; not saturated.

    Polar law (Astolfi): rho = distance, alpha = bearing of the target minus heading,
    beta = target heading minus bearing; v = k_rho rho max(cos alpha, 0) (turn in place when
    the target is behind), w = k_alpha alpha + k_beta beta. Inside `gains.tolerance_m` it fades
    (smoothly, no switching) into pure heading alignment w = k_alpha wrap(theta_t - theta), v = 0.

    >>> stabilise_command(Pose2D(0, 0, 0), Pose2D(1, 0, 0), ControlGains())
    Twist(v=0.5, omega=0.0)
    """
    dx, dy = target.x - pose.x, target.y - pose.y
    rho = math.hypot(dx, dy)
    heading_err = float(wrap_angle(target.theta - pose.theta))
    align = Twist(0.0, gains.k_alpha * heading_err)
    if rho == 0.0:
        return align
    bearing = math.atan2(dy, dx)
    alpha = float(wrap_angle(bearing - pose.theta))
    beta = float(wrap_angle(target.theta - bearing))
    v = gains.k_rho * rho * max(math.cos(alpha), 0.0)
    w = gains.k_alpha * alpha + gains.k_beta * beta
    s = _smoothstep(rho / gains.tolerance_m - 0.5)  # 0 below tol/2, 1 above 1.5 tol
    return Twist(s * v, s * w + (1.0 - s) * align.omega)


def follow_command(
    follower: Pose2D,
    leader: Pose2D,
    leader_twist: Twist,
    l_d: float,
    phi_d: float,
    gains: ControlGains,
    limits: Limits,
) -> Twist:
    """Saturated follower command that holds (l_d [m], phi_d [rad]) from `leader` (eq. 13-17, 34).

    Two laws, blended continuously by the virtual follower's along-track speed u (weight
    s = smoothstep(u / gains.v_blend)), so nothing chatters at a threshold:

    - moving reference (u >= v_blend): Kanayama on the virtual follower. Its reference heading
      is the direction the virtual follower actually moves, theta_L + atan2(lateral, along),
      and its reference speed is that velocity's norm: eq. 13 sets theta_FV = theta_L, but
      when the leader turns the virtual follower also slides sideways, which a unicycle
      can only follow at a heading offset; tracking theta_L itself would leave a steady
      lateral error of about k_theta sin(offset) / k_y.
    - still reference (leader stopped or waiting): Kanayama cannot correct e_x (v >= 0) nor
      e_y (its gain is v_r) there, so the follower point-stabilises to the virtual follower's
      pose with `stabilise_command` (drive to the slot, turn in place if it is behind, then
      align to the leader's heading within `gains.tolerance_m`).

    >>> cmd = follow_command(Pose2D(-1, 0, 0), Pose2D(0, 0, 0), Twist(0.5, 0.0), 1.0,
    ...                      math.pi, ControlGains(), Limits(0.7, 1.0, 14.0, 0.05, 0.15))
    >>> round(cmd.v, 9), round(cmd.omega, 9)
    (0.5, 0.0)
    """
    target = virtual_follower(leader, l_d, phi_d)
    along, lateral = virtual_follower_velocity(leader_twist, l_d, phi_d)
    s = _smoothstep(along / gains.v_blend) if gains.v_blend > 0 else float(along > 0)
    still = stabilise_command(follower, target, gains) if s < 1.0 else Twist(0.0, 0.0)
    if s <= 0.0:
        return saturate(still, limits)
    ref_heading = leader.theta + math.atan2(lateral, along)
    ref_pose = Pose2D(target.x, target.y, float(wrap_angle(ref_heading)))
    ref = Twist(math.hypot(along, lateral), leader_twist.omega)
    track = kanayama(tracking_error(follower, ref_pose), ref, gains)
    blended = Twist(s * track.v + (1 - s) * still.v, s * track.omega + (1 - s) * still.omega)
    return saturate(blended, limits)


def goto_command(
    pose: Pose2D,
    target_xy: tuple[float, float],
    v_cruise: float,
    limits: Limits,
    *,
    heading_gain: float = 2.0,
    slow_radius_m: float = 1.0,
    stop_radius_m: float = 0.02,
) -> Twist:
    """Saturated command that drives `pose` to the point `target_xy` [m] (used by the leader).

    w = heading_gain * bearing error; v = v_cruise [m/s] scaled by max(cos(bearing error), 0)
    (turn in place when the target is to the side or behind) and by distance / slow_radius_m
    inside slow_radius_m; zero within stop_radius_m of the point.

    >>> goto_command(Pose2D(0, 0, 0), (5.0, 0.0), 0.5, Limits(0.7, 1.0, 14.0, 0.05, 0.15))
    Twist(v=0.5, omega=0.0)
    >>> goto_command(Pose2D(0, 0, 0), (0.01, 0.0), 0.5, Limits(0.7, 1.0, 14.0, 0.05, 0.15))
    Twist(v=0.0, omega=0.0)
    """
    dx, dy = target_xy[0] - pose.x, target_xy[1] - pose.y
    dist = math.hypot(dx, dy)
    if dist <= stop_radius_m:
        return Twist(0.0, 0.0)
    err = float(wrap_angle(math.atan2(dy, dx) - pose.theta))
    slow = min(1.0, dist / slow_radius_m) if slow_radius_m > 0 else 1.0
    v = v_cruise * slow * max(math.cos(err), 0.0)
    return saturate(Twist(v, heading_gain * err), limits)


def formation_error(follower: Pose2D, target: Pose2D) -> float:
    """Euclidean position error [m] between a follower and its target (virtual follower).

    >>> formation_error(Pose2D(0, 0, 0), Pose2D(3, 4, 1))
    5.0
    """
    return math.hypot(target.x - follower.x, target.y - follower.y)
