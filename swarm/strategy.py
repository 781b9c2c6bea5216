"""Formation strategy: rho, sigma and the mode hysteresis (paper eq. 31-33, §4.2; DESIGN.md §4).

`decide_sigma` is stateless: one passage report in, one `Decision` out, in this order:

1. blocked (σ = -1) if the report is blocked or D_max < D_Fmin = d_r';
2. scatter (σ = 3) if the report is scattered (before the width rows: small posts make gaps
   narrower than the formation although each robot passes them on its own);
3. keep (σ = 0) if the way is open or ρ = D_max / D_Fmax >= 1;
4. isomorphic (σ = 1) if ρ_t <= ρ < 1: every l_d scaled by s = (D_max - d_r') / W_c;
5. heterogeneous (σ = 2) otherwise: every shape of `SHAPES` for the same robots, each at the
   largest scale in [its own s_min, 1] whose width s W_c + d_r' fits D_max (when s_min > 1, the
   shape's only scale is s_min); among those that fit, the widest; ties (within 1e-9 m) go to
   the least total slot-change distance. `column` always fits. Slots are assigned with
   `assign_slots` (leader fixed on the root slot).

`step_mode` adds the hysteresis ("no flapping between modes"), see its docstring.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.formation import (
    SHAPES,
    FormationError,
    FormationMatrix,
    formation_width,
    lateral_spread,
    library_shape,
    min_scale,
    threshold_ratio,
)
from swarm.kinematics import pairwise_distances
from swarm.perception import PassageReport

KEEP, ISOMORPHIC, HETEROGENEOUS, SCATTER, BLOCKED = 0, 1, 2, 3, -1
SIGMA_NAMES: Mapping[int, str] = MappingProxyType(
    {
        KEEP: "keep",
        ISOMORPHIC: "isomorphic",
        HETEROGENEOUS: "heterogeneous",
        SCATTER: "scatter",
        BLOCKED: "blocked",
    }
)
WIDTH_TOL_M = 1e-9  # [m] widths closer than this are equal (ties, hysteresis)


@dataclass(frozen=True)
class Decision:
    """One strategy decision (eq. 31-33): σ, ρ, ρ_t, D_max and the formation to fly."""

    sigma: int
    rho: float  # D_max / D_Fmax of the nominal formation; inf when the way is open
    rho_t: float  # threshold ratio of the nominal formation
    d_max: float  # [m] bottleneck width; inf when open
    matrix: FormationMatrix
    scale: float  # scale of `matrix` relative to its shape at the nominal spacing
    shape: str | None  # library shape of `matrix`, None for an explicit matrix
    waypoint: tuple[float, float] | None  # [m] world, the bottleneck's midpoint
    reason: str  # one line, for humans


def to_formation_frame(
    world_xy: Mapping[int, ArrayLike], origin_xy: ArrayLike, heading_rad: float
) -> dict[int, NDArray[np.float64]]:
    """World positions (x, y) [m] expressed in the frame at `origin_xy` with x along heading_rad.

    >>> to_formation_frame({2: (0.0, 1.0)}, (0.0, 0.0), math.pi / 2)[2].round(9).tolist()
    [1.0, 0.0]
    """
    o = np.asarray(origin_xy, dtype=float)
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    rot = np.array([[c, s], [-s, c]])
    return {k: rot @ (np.asarray(v, dtype=float) - o) for k, v in world_xy.items()}


ENUMERATE_MAX = 7  # up to this many followers, assignments are enumerated (7! = 5040)


@functools.lru_cache(maxsize=ENUMERATE_MAX)
def _permutations(n: int) -> NDArray[np.int64]:
    return np.array(list(itertools.permutations(range(n))), dtype=np.int64).reshape(-1, n)


def min_cost_assignment(cost: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Rows and columns of a minimum-total-cost perfect assignment of a square cost matrix.

    Small teams (n <= ENUMERATE_MAX) enumerate every permutation: exact, and no scipy, whose
    optimize package costs a robot process ~45 MB of memory. Larger ones use scipy's
    linear_sum_assignment, imported only then.

    >>> [c.tolist() for c in min_cost_assignment([[4.0, 1.0], [2.0, 9.0]])]
    [[0, 1], [1, 0]]
    """
    c = np.asarray(cost, dtype=float)
    n = c.shape[0]
    if c.ndim != 2 or c.shape[1] != n:
        raise ValueError(f"min_cost_assignment: expected a square matrix, got shape {c.shape}")
    rows = np.arange(n)
    if n == 0:
        return rows, rows.copy()
    if n <= ENUMERATE_MAX:
        perms = _permutations(n)
        best = int(np.argmin(c[rows, perms].sum(axis=1)))
        return rows, perms[best].copy()
    from scipy.optimize import linear_sum_assignment

    r, cols = linear_sum_assignment(c)
    return np.asarray(r, dtype=np.int64), np.asarray(cols, dtype=np.int64)


def assign_slots(
    positions: Mapping[int, ArrayLike], target: FormationMatrix, leader: int
) -> FormationMatrix:
    """`target` relabelled for the robots of `positions`: leader on the root, others by min travel.

    positions: current (x, y) [m] of every robot in the formation frame (x along the formation
    heading, y left; see `to_formation_frame`); any translation is removed by subtracting the
    leader's position, so world positions relative to the leader work once rotated. The robots
    (keys) may differ from target's labels but must be as many. The leader takes the root
    (slot 1); the other robots take the remaining slots with minimum total squared travel
    (`min_cost_assignment`).

    >>> col = library_shape("column", 3, 1.0)
    >>> assign_slots({5: (0, 0), 7: (-2.1, 0), 9: (-0.9, 0)}, col, leader=5).columns()
    [[5, 0, 0.0, 0.0], [9, 5, 1.0, 3.141592653589793], [7, 9, 1.0, 3.141592653589793]]
    """
    if leader not in positions:
        raise ValueError(f"assign_slots: leader {leader} has no position")
    if len(positions) != target.n:
        raise ValueError(
            f"assign_slots: {len(positions)} robots for a formation of {target.n} slots"
        )
    root = target.root
    mapping = {root: leader}
    others = [k for k in positions if k != leader]
    if others:
        p0 = np.asarray(positions[leader], dtype=float)
        rel = np.array([np.asarray(positions[k], dtype=float) - p0 for k in others])
        slot_ids = [j for j in target.nrids if j != root]
        slots = np.array([target.slot(j) - target.slot(root) for j in slot_ids])
        rows, cols = min_cost_assignment(pairwise_distances(rel, slots) ** 2)
        mapping.update({slot_ids[c]: others[r] for r, c in zip(rows, cols, strict=True)})
    return target.relabelled(mapping)


def slot_change_distance(positions: Mapping[int, ArrayLike], matrix: FormationMatrix) -> float:
    """Total distance [m] from each robot's position (formation frame) to its slot in `matrix`.

    The leader (matrix root) is the origin of both.
    """
    p0 = np.asarray(positions[matrix.root], dtype=float)
    s0 = matrix.slot(matrix.root)
    return float(
        sum(
            math.dist(np.asarray(positions[k], dtype=float) - p0, matrix.slot(k) - s0)
            for k in matrix.nrids
        )
    )


def _best_library_shape(
    nominal: FormationMatrix,
    spacing_m: float,
    d_max: float,
    robot_width_m: float,
    positions: Mapping[int, ArrayLike],
) -> tuple[FormationMatrix, str, float, float]:
    """(matrix, shape, scale, width) of the widest library shape that fits d_max (σ = 2).

    Among shapes within WIDTH_TOL_M of one another's width, the one whose slots the robots
    reach with the least travel. A shape's width does not depend on who takes which slot
    (relabelling keeps every slot where it is), so the robots are assigned (`assign_slots`)
    only to the shapes a travel comparison or the answer needs: the leader asks every tick
    of a σ = 2 zone, and most shapes differ in width."""
    shapes: list[tuple[float, FormationMatrix, str, float]] = []  # width, scaled, shape, s
    for shape in SHAPES:
        m = library_shape(shape, nominal.nrids, spacing_m)
        w_c = lateral_spread(m)
        s_lo = min_scale(m, robot_width_m)
        s_hi = max(1.0, s_lo)
        s = s_hi if w_c <= WIDTH_TOL_M else min(s_hi, (d_max - robot_width_m) / w_c)
        if s < s_lo - 1e-12 or s <= 0:
            continue
        s = max(s, s_lo)
        scaled = m.scaled(s)
        shapes.append((formation_width(scaled, robot_width_m), scaled, shape, s))
    if not shapes:  # column always fits when d_max >= d_r'
        raise FormationError(f"no library shape fits a passage of {d_max:.3f} m")
    fitted: dict[int, tuple[FormationMatrix, float]] = {}  # shape row -> (matrix, travel)

    def fit(i: int) -> tuple[FormationMatrix, float]:
        if i not in fitted:
            matrix = assign_slots(positions, shapes[i][1], nominal.root)
            fitted[i] = (matrix, slot_change_distance(positions, matrix))
        return fitted[i]

    best = 0
    for i in range(1, len(shapes)):
        width, top = shapes[i][0], shapes[best][0]
        if width > top + WIDTH_TOL_M or (
            abs(width - top) <= WIDTH_TOL_M and fit(i)[1] < fit(best)[1]
        ):
            best = i
    width, _, shape, s = shapes[best]
    return fit(best)[0], shape, s, width


def decide_sigma(
    nominal: FormationMatrix,
    nominal_shape: str | None,
    spacing_m: float,
    report: PassageReport,
    robot_width_m: float,
    positions: Mapping[int, ArrayLike] | None = None,
) -> Decision:
    """σ and the formation to fly for the passage ahead (eq. 31-33, DESIGN.md §4 table).

    positions: robots' current (x, y) in the formation frame (see `assign_slots`); default:
    every robot on its nominal slot. robot_width_m is d_r'.
    """
    w_c = lateral_spread(nominal)
    d_fmax = w_c + robot_width_m
    d = report.d_max
    rho = d / d_fmax
    rho_t = threshold_ratio(nominal, robot_width_m)
    wp = None if report.waypoint is None else (float(report.waypoint[0]), float(report.waypoint[1]))
    pos = nominal.slot_map() if positions is None else positions

    def out(sigma: int, matrix: FormationMatrix, scale: float, shape: str | None, why: str):
        return Decision(sigma, rho, rho_t, d, matrix, scale, shape, wp, why)

    if report.blocked or d < robot_width_m:
        return out(
            BLOCKED,
            nominal,
            1.0,
            nominal_shape,
            f"blocked: widest passage {d:.2f} m < robot width {robot_width_m:.2f} m",
        )
    if report.scattered:
        if report.far_end is not None:
            # The zone of a post field ends at its far side, not at the first gap.
            wp = (float(report.far_end[0]), float(report.far_end[1]))
        return out(
            SCATTER,
            nominal,
            1.0,
            nominal_shape,
            f"scattered obstacles, gaps < formation {d_fmax:.2f} m: keep shape, avoid locally",
        )
    if math.isinf(d):
        return out(KEEP, nominal, 1.0, nominal_shape, "way ahead open: keep")
    if rho >= 1.0:
        return out(
            KEEP,
            nominal,
            1.0,
            nominal_shape,
            f"passage {d:.2f} m >= formation {d_fmax:.2f} m: keep",
        )
    if rho >= rho_t and w_c > WIDTH_TOL_M:
        s = (d - robot_width_m) / w_c
        return out(
            ISOMORPHIC,
            nominal.scaled(s),
            s,
            nominal_shape,
            f"passage {d:.2f} m < formation {d_fmax:.2f} m: shrink to {s:.2f}",
        )
    matrix, shape, s, width = _best_library_shape(nominal, spacing_m, d, robot_width_m, pos)
    return out(
        HETEROGENEOUS,
        matrix,
        s,
        shape,
        f"passage {d:.2f} m < shrunk formation {rho_t * d_fmax:.2f} m: "
        f"{shape} at {s:.2f} ({width:.2f} m wide)",
    )


@dataclass(frozen=True)
class ModeState:
    """The decision in force and what the hysteresis remembers.

    applied: the decision the formation flies now (σ = -1 while blocked, with the geometry of
    `held`); held: the last non-blocked decision applied; zone_end: far end of the current
    narrow zone (world [m]), None in keep; zone_dir: the path direction [rad] when zone_end
    last moved, the way the formation crosses the zone (None: not known; a leader that took
    over inside a zone takes its own path direction then).
    """

    applied: Decision
    zone_end: tuple[float, float] | None
    held: Decision
    zone_dir: float | None = None


def initial_mode(
    nominal: FormationMatrix,
    nominal_shape: str | None,
    spacing_m: float,
    robot_width_m: float,
) -> ModeState:
    """Start in keep with the nominal formation (spacing_m is its library spacing)."""
    d = Decision(
        KEEP,
        math.inf,
        threshold_ratio(nominal, robot_width_m),
        math.inf,
        nominal,
        1.0,
        nominal_shape,
        None,
        f"initial formation{'' if nominal_shape is None else ' ' + nominal_shape}"
        f" (spacing {spacing_m:.2f} m)",
    )
    return ModeState(applied=d, zone_end=None, held=d)


def _tightness(d: Decision, robot_width_m: float) -> tuple[float, int]:
    """Sort key, smaller = more restrictive: formation width, then scatter before keep."""
    return formation_width(d.matrix, robot_width_m), 0 if d.sigma == SCATTER else 1


def step_mode(
    state: ModeState,
    decision: Decision,
    *,
    leader_xy: ArrayLike,
    path_dir_rad: float,
    follower_xy: Mapping[int, ArrayLike],
    robot_width_m: float,
    noise_tol_m: float = 0.0,
) -> ModeState:
    """Apply `decision` with hysteresis (DESIGN.md §4: restore only past the narrow zone).

    Rule, comparing `decision` with the last non-blocked decision applied (`held`) by formation
    width (then scatter tighter than keep at equal width):

    - blocked: applied at once, keeping the held geometry (the formation stops as it is);
    - as tight or tighter: applied at once; the same σ and shape tighter by less than
      `noise_tol_m` keeps the held geometry (its matrix, scale and reason);
    - looser (a wider formation, or scatter -> keep): applied only when every follower (and
      the leader) has passed the zone end by at least robot_width_m, along path_dir or along
      the zone's own direction (`ModeState.zone_dir`); until then the held decision stays (and
      leaves a blocked state, so a stopped formation moves on).
    The zone end is the farthest (along path_dir) waypoint of the non-keep decisions seen since
    the reduction (the leader's position for one without a waypoint); it is cleared on keep.
    Followers are thus past the zone only once the leader has stopped seeing narrow passages.
    Both directions count because the route may turn after the zone: a robot that left it
    through its far end, then turned twice with the route, can lie behind the end along the
    new heading (paper-fig16 after C: west, north, then east); along the zone's direction it
    is past. And a zone whose end was last moved before a turn is left along the new heading.
    """
    u = np.array([math.cos(path_dir_rad), math.sin(path_dir_rad)])
    lead = np.asarray(leader_xy, dtype=float)

    def extended(
        end: tuple[float, float] | None, here: tuple[float, float]
    ) -> tuple[tuple[float, float], float | None]:
        """(zone end, zone direction) once `here` is seen: the farther of the two along u."""
        if end is None or float(np.dot(np.subtract(here, end), u)) > 0:
            return here, path_dir_rad
        return end, state.zone_dir

    held = state.held
    here = decision.waypoint if decision.waypoint is not None else (float(lead[0]), float(lead[1]))
    if decision.sigma == BLOCKED:
        applied = replace(decision, matrix=held.matrix, scale=held.scale, shape=held.shape)
        zone, zone_dir = extended(state.zone_end, here)
        return ModeState(applied, zone, held, zone_dir)
    new_key, held_key = _tightness(decision, robot_width_m), _tightness(held, robot_width_m)
    tighter_or_equal = new_key[0] < held_key[0] - WIDTH_TOL_M or (
        abs(new_key[0] - held_key[0]) <= WIDTH_TOL_M and new_key[1] <= held_key[1]
    )
    if tighter_or_equal:
        if decision.sigma == KEEP:
            return ModeState(decision, None, decision)
        same = (decision.sigma, decision.shape) == (held.sigma, held.shape)
        if same and noise_tol_m > 0.0 and new_key[0] > held_key[0] - noise_tol_m:
            # The same formation, tighter only by the lidar's noise: D_max is a minimum over
            # noisy hits, and taking each tick's at once would ratchet the scale down with
            # every new low (a 2.6 m corridor: 25 shrinks in 30 s with 0.02 m noise). The
            # geometry stays; the passage's waypoint and ratio are this tick's.
            decision = replace(decision, matrix=held.matrix, scale=held.scale, reason=held.reason)
        zone, zone_dir = extended(state.zone_end, here)
        return ModeState(decision, zone, decision, zone_dir)
    if state.zone_end is not None:
        # A reduced decision seen while waiting still belongs to the narrow zone: extend it.
        zone, zone_dir = (
            (state.zone_end, state.zone_dir)
            if decision.sigma == KEEP
            else extended(state.zone_end, here)
        )
        end = np.asarray(zone, dtype=float)
        ways = [u]
        if zone_dir is not None:
            ways.append(np.array([math.cos(zone_dir), math.sin(zone_dir)]))
        robots = [lead, *(np.asarray(p, dtype=float) for p in follower_xy.values())]
        if any(max(float(np.dot(p - end, w)) for w in ways) < robot_width_m for p in robots):
            return ModeState(held, zone, held, zone_dir)
    if decision.sigma == KEEP:
        return ModeState(decision, None, decision)
    return ModeState(decision, here, decision, path_dir_rad)
