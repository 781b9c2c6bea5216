"""Local obstacle avoidance from the robot's own lidar (the layer that carries σ = 3).

A small dynamic window: if the commanded twist keeps the body clear over a short horizon it is
used unchanged; otherwise candidate twists are rolled out along exact arcs (eq. 2) and the one
that ends nearest the goal point while staying clear wins. Pure numpy, no I/O.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarm.kinematics import Twist

try:  # the clearance compiled (agents/_avoidance_kernel.c), when the install could build it
    from agents import _avoidance_kernel as _KERNEL  # noqa: N812 (a module held as a constant)
except ImportError:  # no C compiler at install time: numpy, the same doubles
    _KERNEL = None

_V_FRACTIONS = np.array([1.0, 0.75, 0.5, 0.25, 0.0])
ESCAPE_RATE = 0.5  # fraction of w_max for a committed turn in place out of a wedge
HARD_MARGIN_M = 0.05  # [m] never plan closer than this to an obstacle's surface
SQUEEZE_SLACK_M = 0.03  # [m] how much closer a squeezed robot may get to slide out
ACCEPT_MARGIN_M = 0.1  # [m] spare clearance for the command to pass unchanged
STALL_PRICE_M = 0.5  # [m] what standing still costs, in metres of progress, far from the goal


@dataclass(frozen=True)
class AvoidanceParams:
    body_radius_m: float  # d_r / 2
    margin_m: float  # clearance kept beyond the body [m]
    v_max: float  # [m/s]
    w_max: float  # [rad/s]
    horizon_s: float = 1.5
    steps: int = 8
    omega_samples: int = 15


def reach_m(p: AvoidanceParams) -> float:
    """[m] how far from the robot an obstacle can matter to `avoid`: the farthest the body
    gets within the horizon, plus the clearance it keeps."""
    return p.v_max * p.horizon_s + p.body_radius_m + p.margin_m


@functools.lru_cache(maxsize=16)
def _rollout_times(horizon_s: float, steps: int) -> NDArray[np.float64]:
    t = np.linspace(horizon_s / steps, horizon_s, steps)[None, :]
    t.flags.writeable = False
    return t


def arc_rollout(v: NDArray, w: NDArray, horizon_s: float, steps: int) -> NDArray[np.float64]:
    """Robot-frame positions (K, steps, 2) of twists (v, w) held for horizon_s (exact arcs)."""
    t = _rollout_times(float(horizon_s), int(steps))
    v = v[:, None]
    w = w[:, None]
    th = w * t
    small = np.abs(w) < 1e-9
    safe_w = np.where(small, 1.0, w)
    out = np.empty((v.shape[0], t.shape[1], 2))
    out[..., 0] = np.where(small, v * t, v * np.sin(th) / safe_w)
    out[..., 1] = np.where(small, 0.0, v * (1.0 - np.cos(th)) / safe_w)
    return out


@functools.lru_cache(maxsize=16)
def _window_terms(
    w_max: float, omega_samples: int, horizon_s: float, steps: int
) -> tuple[NDArray[np.float64], ...]:
    """What `avoid`'s candidate arcs share whatever the command: the yaw rates (every v
    fraction's row of them), the times, and the rates' sines and cosines over them."""
    ws = np.tile(np.linspace(-w_max, w_max, omega_samples), len(_V_FRACTIONS))
    t = _rollout_times(horizon_s, steps)
    w = ws[:, None]
    th = w * t
    small = np.abs(w) < 1e-9
    terms = (ws, t, small, np.sin(th), 1.0 - np.cos(th), np.where(small, 1.0, w))
    for a in terms:
        a.flags.writeable = False
    return terms


def window_rollout(
    v_top: float, p: AvoidanceParams
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """`avoid`'s candidate twists (vs, ws) for a top speed `v_top` and their `arc_rollout`
    paths, bit for bit, from the sines and cosines computed once per `AvoidanceParams`."""
    ws, t, small, sin_th, one_minus_cos, safe_w = _window_terms(
        float(p.w_max), int(p.omega_samples), float(p.horizon_s), int(p.steps)
    )
    vs = np.repeat(_V_FRACTIONS * v_top, p.omega_samples)
    v = vs[:, None]
    out = np.empty((len(vs), t.shape[1], 2))
    out[..., 0] = np.where(small, v * t, v * sin_th / safe_w)
    out[..., 1] = np.where(small, 0.0, v * one_minus_cos / safe_w)
    return vs, ws, out


def _one_arc(v: float, w: float, horizon_s: float, steps: int) -> NDArray[np.float64]:
    """`arc_rollout` of the single twist (v, w), (1, steps, 2), with fewer array operations:
    the per-tick path checks the command itself first."""
    t = _rollout_times(float(horizon_s), int(steps))[0]
    out = np.empty((1, t.shape[0], 2))
    if abs(w) < 1e-9:
        out[0, :, 0] = v * t
        out[0, :, 1] = 0.0
    else:
        th = w * t
        out[0, :, 0] = v * np.sin(th) / w
        out[0, :, 1] = v * (1.0 - np.cos(th)) / w
    return out


def clearance_along(paths: NDArray, points: NDArray, compiled: bool = True) -> NDArray[np.float64]:
    """Smallest distance from each rolled-out path (K, T, 2) to any obstacle point (P, 2).

    In C (agents/_avoidance_kernel.c) where the install built it and `compiled`, else numpy:
    the same doubles, from dx² + dy² of the differences either way."""
    k = paths.shape[0]
    if len(points) == 0:
        return np.full(k, np.inf)
    if compiled and _KERNEL is not None:
        out = np.empty(k)
        q = np.ascontiguousarray(paths, dtype=float)
        p = np.ascontiguousarray(points, dtype=float)
        _KERNEL.clearance_along(out, q, p, k, q.shape[1])
        return out
    q = paths.reshape(-1, 2)
    dx = q[:, 0, None] - points[None, :, 0]
    dy = q[:, 1, None] - points[None, :, 1]
    dx *= dx
    dy *= dy
    dx += dy
    return np.sqrt(dx.reshape(k, -1).min(axis=1))


def command_clearance(
    ranges: NDArray,
    units: NDArray[np.float64],
    bound: float,
    cmd: Twist,
    p: AvoidanceParams,
    compiled: bool = True,
) -> float:
    """[m] Clearance of the command's own arc from the scan's hits: those nearer than `bound`
    as points (range * beam unit vector, `units` (beams, 2)) within `reach_m` of the robot,
    as `avoid` takes them; inf if there are none.

    In C (agents/_avoidance_kernel.c) where built and `compiled`, else numpy: the same
    doubles. A follower's command keeps clear on most ticks, and this is then all `avoid`
    would have done, in one call instead of some twenty numpy calls (see `RobotBrain._safe`).
    """
    reach = reach_m(p)
    if compiled and _KERNEL is not None:
        r = np.ascontiguousarray(ranges)
        if r.dtype not in (np.float32, np.float64):
            r = r.astype(float)
        u = np.ascontiguousarray(units, dtype=float)
        times = _rollout_times(float(p.horizon_s), int(p.steps))
        v, w = float(cmd.v), float(cmd.omega)
        return _KERNEL.command_clearance(r, r.itemsize, u, bound, reach * reach, v, w, times)
    nominal = _one_arc(float(cmd.v), float(cmd.omega), p.horizon_s, p.steps)
    r = np.asarray(ranges, dtype=float)
    hit = r < bound
    pts = r[hit, None] * units[hit]
    sq = np.einsum("pi,pi->p", pts, pts)
    pts = pts[sq < reach * reach]
    return float(clearance_along(nominal, pts, compiled=False)[0])


def keeps_clear(clearance_m: float, p: AvoidanceParams) -> bool:
    """Whether a command whose arc has `clearance_m` passes `avoid` unchanged."""
    return clearance_m >= p.body_radius_m + p.margin_m + ACCEPT_MARGIN_M


def avoid(
    cmd: Twist,
    goal_robot: NDArray[np.float64] | None,
    obstacles_robot: NDArray[np.float64],
    p: AvoidanceParams,
    escape_sign: float = 0.0,
    nominal_clearance_m: float | None = None,
) -> tuple[Twist, bool]:
    """Safe twist near `cmd`; returns (twist, whether avoidance changed it).

    nominal_clearance_m: the clearance of `cmd`'s own arc from these same points, when the
    caller measured it already (`command_clearance`, the same doubles); None: measured here.

    escape_sign: the direction (+1 CCW, -1 CW) of the turn in place this robot started when
    it last found itself wedged; 0 if none. A wedged robot keeps turning that way until a
    forward arc is clear: choosing afresh each tick can flip between two directions forever.

    goal_robot: where the robot wants to be, in its own frame (None: keep cmd's direction).
    obstacles_robot: obstacle points (P, 2) in the robot frame (lidar hits, neighbours).
    """
    need = p.body_radius_m + p.margin_m
    reach = reach_m(p)
    pts = np.asarray(obstacles_robot, dtype=float).reshape(-1, 2)
    sq = np.einsum("pi,pi->p", pts, pts)
    near = sq < reach * reach
    pts, sq = pts[near], sq[near]
    if len(pts) == 0:
        return cmd, False
    if nominal_clearance_m is None:
        nominal = _one_arc(float(cmd.v), float(cmd.omega), p.horizon_s, p.steps)
        nominal_clearance_m = float(clearance_along(nominal, pts)[0])
    # The command is taken as it is only with some room to spare: a command that grazes the
    # limit would flip-flop with the detour chosen next tick (a livelock beside a neighbour).
    if keeps_clear(nominal_clearance_m, p):
        return cmd, False
    now_clear = float(np.sqrt(sq.min()))
    vs, ws, paths = window_rollout(max(cmd.v, 0.3 * p.v_max), p)
    clear = clearance_along(paths, pts)
    # Already closer than `need` (squeezed): accept a candidate that gets at most a little
    # closer (sliding along the obstacle), never below a hard floor beside the body.
    floor = p.body_radius_m + HARD_MARGIN_M
    keep = max(floor, min(need, now_clear) - SQUEEZE_SLACK_M)
    feasible = clear >= keep
    if goal_robot is None:
        direction = np.array([math.cos(cmd.omega * p.horizon_s / 2), math.sin(0.0)])
        goal_robot = direction * max(cmd.v, 0.1) * p.horizon_s
    if not feasible.any():
        # Nothing keeps clear: turn in place, as a wedged robot does (below). Every turn in
        # place has the clearance of where the robot stands, so none is "most open": taking
        # the first of them turned every such robot clockwise, against its committed escape,
        # and a robot facing a wall swung back and forth for a minute (big robots, a
        # corridor's exit).
        return Twist(0.0, _wedged_turn(goal_robot, pts, keep, p, escape_sign)), True
    end = paths[:, -1, :]
    dist = np.hypot(end[:, 0] - goal_robot[0], end[:, 1] - goal_robot[1])
    # Progress to the goal, a small preference for twists close to the command, and a price on
    # standing still while far from the goal: without it a robot whose straight way is blocked
    # would rather wait than go around (a local minimum of the distance alone).
    far = min(1.0, float(np.hypot(goal_robot[0], goal_robot[1])))
    cost = (
        dist
        + 0.05 * np.abs(ws - cmd.omega)
        + 0.1 * np.abs(vs - cmd.v)
        + STALL_PRICE_M * far * (1.0 - vs / p.v_max)
    )
    cost = np.where(feasible, cost, np.inf)
    k = int(np.argmin(cost))
    if vs[k] == 0.0 and far > 0.3:
        # Wedged (no forward arc is clear; it cannot reverse): turn in place toward the clear
        # direction nearest the goal, so that next tick a forward arc opens up.
        return Twist(0.0, _wedged_turn(goal_robot, pts, keep, p, escape_sign)), True
    return Twist(float(vs[k]), float(ws[k])), True


def _wedged_turn(
    goal_robot: NDArray, pts: NDArray, keep: float, p: AvoidanceParams, escape_sign: float
) -> float:
    """Yaw rate [rad/s] of a robot that can only turn in place: the escape it committed to,
    else toward the direction nearest the goal that keeps `keep` [m] clear (a squeezed
    robot's own bound: with the unsqueezed one no direction is clear beside a wall)."""
    if escape_sign:
        return math.copysign(ESCAPE_RATE * p.w_max, escape_sign)
    return _escape_turn(goal_robot, pts, keep, p)


def _escape_turn(goal_robot: NDArray, pts: NDArray, need: float, p: AvoidanceParams) -> float:
    """Yaw rate [rad/s] toward the clear straight-line direction nearest the goal's bearing."""
    bearings = np.linspace(-math.pi, math.pi, 72, endpoint=False)
    length = max(need * 2.0, 0.6)
    ends = np.stack([np.cos(bearings), np.sin(bearings)], axis=-1)
    paths = ends[:, None, :] * np.linspace(0.2, length, 5)[None, :, None]
    clear = clearance_along(paths, pts) >= need
    goal_bearing = math.atan2(goal_robot[1], goal_robot[0])
    if not clear.any():
        return p.w_max
    diff = np.abs((bearings - goal_bearing + math.pi) % (2 * math.pi) - math.pi)
    best = bearings[np.argmin(np.where(clear, diff, np.inf))]
    return float(np.clip(2.0 * best, -p.w_max, p.w_max)) or p.w_max
