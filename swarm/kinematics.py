"""Differential-drive kinematics and odometry (paper eq. 1-11).

Pure numpy: scalar or array arguments, no I/O, no clocks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

TWO_PI = 2.0 * math.pi


def wrap_angle(angle: ArrayLike) -> NDArray[np.float64] | float:
    """Wrap an angle [rad] (or an array of them) to (-pi, pi].

    >>> round(wrap_angle(3 * math.pi / 2), 6)
    -1.570796
    >>> wrap_angle(math.pi) == math.pi
    True
    """
    if isinstance(angle, (float, int)):  # scalars: math is ~20x cheaper than a numpy round trip
        return math.pi - ((math.pi - angle) % TWO_PI)
    a = np.asarray(angle, dtype=float)
    wrapped = np.pi - np.mod(np.pi - a, TWO_PI)
    return float(wrapped) if wrapped.ndim == 0 else wrapped


@dataclass(frozen=True, slots=True)
class Pose2D:
    """Planar pose: position [m] in the world frame and heading theta [rad], CCW positive."""

    x: float
    y: float
    theta: float

    def as_array(self) -> NDArray[np.float64]:
        return np.array([self.x, self.y, self.theta], dtype=float)

    def distance_to(self, other: Pose2D) -> float:
        return math.hypot(other.x - self.x, other.y - self.y)


@dataclass(frozen=True, slots=True)
class Twist:
    """Body velocity: forward speed v [m/s] and yaw rate omega [rad/s]."""

    v: float
    omega: float


def robot_to_world(pose: Pose2D, points_robot: ArrayLike) -> NDArray[np.float64]:
    """World coordinates of robot-frame points (eq. 1); points shaped (..., 2).

    >>> robot_to_world(Pose2D(1.0, 2.0, math.pi / 2), [1.0, 0.0]).round(9).tolist()
    [1.0, 3.0]
    """
    p = np.asarray(points_robot, dtype=float)
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    x = pose.x + p[..., 0] * c - p[..., 1] * s
    y = pose.y + p[..., 0] * s + p[..., 1] * c
    return np.stack([x, y], axis=-1)


def world_to_robot(pose: Pose2D, points_world: ArrayLike) -> NDArray[np.float64]:
    """Robot-frame coordinates of world points: the inverse of eq. 1; points shaped (..., 2)."""
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    if isinstance(points_world, (list, tuple)) and len(points_world) == 2:
        dx, dy = float(points_world[0]) - pose.x, float(points_world[1]) - pose.y
        return np.array([c * dx + s * dy, -s * dx + c * dy])
    p = np.asarray(points_world, dtype=float)
    dx = p[..., 0] - pose.x
    dy = p[..., 1] - pose.y
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def unicycle_step(
    x: ArrayLike, y: ArrayLike, theta: ArrayLike, v: ArrayLike, omega: ArrayLike, dt_s: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Integrate eq. 2 exactly over dt_s for constant (v, omega): an arc, not an Euler step.

    Vectorised over robots. Heading is wrapped to (-pi, pi].

    >>> [round(float(a), 6) for a in unicycle_step(0.0, 0.0, 0.0, math.pi / 2, math.pi / 2, 1.0)]
    [1.0, 1.0, 1.570796]
    """
    if all(isinstance(a, (float, int)) for a in (x, y, theta, v, omega)):
        return _unicycle_step_scalar(x, y, theta, v, omega, dt_s)
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    th = np.asarray(theta, dtype=float)
    v = np.asarray(v, dtype=float)
    w = np.asarray(omega, dtype=float)
    dth = w * dt_s
    # sinc form keeps the straight-line limit exact: chord = v dt sinc(dth/2) at heading th + dth/2.
    chord = v * dt_s * np.sinc(dth / (2.0 * np.pi))
    mid = th + dth / 2.0
    nx = x + chord * np.cos(mid)
    ny = y + chord * np.sin(mid)
    nth = np.asarray(wrap_angle(th + dth), dtype=float)
    return nx, ny, nth


def _unicycle_step_scalar(
    x: float, y: float, theta: float, v: float, omega: float, dt_s: float
) -> tuple[float, float, float]:
    """`unicycle_step` for one robot, in plain floats (the robots' per-tick path)."""
    dth = omega * dt_s
    half = dth / 2.0
    chord = v * dt_s * (math.sin(half) / half if half != 0.0 else 1.0)
    mid = theta + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), wrap_angle(theta + dth)


def body_from_wheels(
    w_left: ArrayLike, w_right: ArrayLike, wheel_radius_m: float, half_axle_m: float
) -> tuple[NDArray[np.float64] | float, NDArray[np.float64] | float]:
    """Body twist (v [m/s], omega [rad/s]) from wheel angular speeds [rad/s] (eq. 6-7).

    The paper's eq. 6 lost the minus sign of omega; this is the correct differential drive.

    >>> body_from_wheels(10.0, 10.0, 0.05, 0.15)
    (0.5, 0.0)
    """
    wl = np.asarray(w_left, dtype=float)
    wr = np.asarray(w_right, dtype=float)
    v = wheel_radius_m * (wr + wl) / 2.0
    omega = wheel_radius_m * (wr - wl) / (2.0 * half_axle_m)
    if v.ndim == 0:
        return float(v), float(omega)
    return v, omega


def wheels_from_body(
    v: ArrayLike, omega: ArrayLike, wheel_radius_m: float, half_axle_m: float
) -> tuple[NDArray[np.float64] | float, NDArray[np.float64] | float]:
    """Wheel angular speeds (w_L, w_R) [rad/s] for a body twist: the inverse of eq. 6-7.

    >>> wheels_from_body(0.5, 0.0, 0.05, 0.15)
    (10.0, 10.0)
    """
    if isinstance(v, (float, int)) and isinstance(omega, (float, int)):
        return (
            float((v - omega * half_axle_m) / wheel_radius_m),
            float((v + omega * half_axle_m) / wheel_radius_m),
        )
    v = np.asarray(v, dtype=float)
    w = np.asarray(omega, dtype=float)
    w_right = (v + w * half_axle_m) / wheel_radius_m
    w_left = (v - w * half_axle_m) / wheel_radius_m
    if w_right.ndim == 0:
        return float(w_left), float(w_right)
    return w_left, w_right


def odometry_step(
    pose: Pose2D,
    ticks_left: int,
    ticks_right: int,
    wheel_radius_m: float,
    half_axle_m: float,
    encoder_lines: int,
) -> Pose2D:
    """Dead-reckoned pose after one step of encoder ticks (eq. 8-11, midpoint heading).

    >>> p = odometry_step(Pose2D(0, 0, 0), 1024, 1024, 0.05, 0.15, 1024)
    >>> round(p.x, 6), p.theta
    (0.314159, 0.0)
    """
    per_tick = TWO_PI * wheel_radius_m / encoder_lines
    ds_l = per_tick * ticks_left
    ds_r = per_tick * ticks_right
    ds = (ds_l + ds_r) / 2.0
    dth = (ds_r - ds_l) / (2.0 * half_axle_m)
    mid = pose.theta + dth / 2.0
    return Pose2D(
        pose.x + ds * math.cos(mid),
        pose.y + ds * math.sin(mid),
        float(wrap_angle(pose.theta + dth)),
    )


def wheel_travel_to_ticks(
    travel_rad: ArrayLike, remainder: ArrayLike, encoder_lines: int
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Integer encoder ticks for a wheel rotation [rad], carrying the fractional remainder.

    Returns (ticks, new remainder in ticks); nothing drifts but quantisation.

    >>> ticks, rem = wheel_travel_to_ticks(np.array([math.pi]), np.array([0.25]), 4)
    >>> ticks.tolist(), rem.round(6).tolist()
    ([2], [0.25])
    """
    exact = np.asarray(travel_rad, dtype=float) * encoder_lines / TWO_PI + np.asarray(
        remainder, dtype=float
    )
    ticks = np.floor(exact)
    return ticks.astype(np.int64), exact - ticks


def pairwise_distances(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Euclidean distances (n, m) [m] between point sets a (n, 2) and b (m, 2).

    numpy rather than scipy.spatial: importing scipy.spatial costs a robot process ~35 MB.

    >>> pairwise_distances([[0, 0]], [[3, 4], [0, 1]]).tolist()
    [[5.0, 1.0]]
    """
    a = np.asarray(a, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1, 2)
    return np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
