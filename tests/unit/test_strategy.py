"""Strategy rows of DESIGN.md §4 (eq. 31-33), slot assignment and mode hysteresis."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.formation import (
    SHAPES,
    formation_width,
    lateral_spread,
    library_shape,
    min_scale,
    threshold_ratio,
)
from swarm.perception import PassageReport
from swarm.strategy import (
    BLOCKED,
    HETEROGENEOUS,
    ISOMORPHIC,
    KEEP,
    SCATTER,
    WIDTH_TOL_M,
    Decision,
    _best_library_shape,
    assign_slots,
    decide_sigma,
    initial_mode,
    min_cost_assignment,
    slot_change_distance,
    step_mode,
    to_formation_frame,
)

D_R = 1.0  # d_r' = d_r + 2 l_s = 0.4 + 2 * 0.3 [m]
TRIANGLE = library_shape("triangle", 5, 1.3)  # paper §5.1
W_C = lateral_spread(TRIANGLE)  # 3.677 [m]
D_FMAX = W_C + D_R  # 4.677 [m]
S_MIN = 1 / 1.3
RHO_T = (S_MIN * W_C + D_R) / D_FMAX  # 0.8186


def report(
    d_max: float, *, waypoint=None, scattered: bool = False, blocked: bool = False
) -> PassageReport:
    wp = None if waypoint is None else np.asarray(waypoint, dtype=float)
    return PassageReport(d_max, wp, None, (), (), scattered, blocked)


def decide(d_max: float, **kw) -> Decision:
    return decide_sigma(TRIANGLE, "triangle", 1.3, report(d_max, **kw), D_R)


def test_paper_constants():
    assert lateral_spread(TRIANGLE) == pytest.approx(3.677, abs=1e-3)
    assert formation_width(TRIANGLE, D_R) == pytest.approx(4.677, abs=1e-3)
    assert min_scale(TRIANGLE, D_R) == pytest.approx(S_MIN)
    assert threshold_ratio(TRIANGLE, D_R) == pytest.approx(0.8186, abs=1e-4)


# Paper §5.1 zones. With our definitions (D_Fmax = W_c + d_r' = 4.677 m) zone B's D = 5.6 m
# gives rho = 1.197 >= 1, so the formation keeps; the paper reports sigma = 1 there because its
# formation width is larger (it measures the triangle differently). Our scenario therefore uses
# a narrower zone B (4.2 m) to exercise the isomorphic row.
@pytest.mark.parametrize(
    "d_max, rho, sigma, shape, scale",
    [
        (7.0, 1.497, KEEP, "triangle", 1.0),  # zone A
        (5.6, 1.197, KEEP, "triangle", 1.0),  # zone B as in the paper: keeps (see above)
        (4.2, 0.898, ISOMORPHIC, "triangle", (4.2 - 1.0) / 3.677),  # our narrower zone B
        (3.0, 0.641, HETEROGENEOUS, "column", 1.0),  # zone C
    ],
)
def test_paper_zones(d_max, rho, sigma, shape, scale):
    d = decide(d_max)
    assert d.rho == pytest.approx(rho, abs=1e-3)
    assert d.rho_t == pytest.approx(0.8186, abs=1e-4)
    assert (d.sigma, d.shape) == (sigma, shape)
    assert d.scale == pytest.approx(scale, abs=1e-3)
    assert formation_width(d.matrix, D_R) <= d_max + 1e-9


EPS = 1e-6


@pytest.mark.parametrize(
    "d_max, sigma, shape",
    [
        (math.inf, KEEP, "triangle"),
        (D_FMAX, KEEP, "triangle"),  # rho = 1
        (D_FMAX - EPS, ISOMORPHIC, "triangle"),
        (RHO_T * D_FMAX + EPS, ISOMORPHIC, "triangle"),  # rho just above rho_t
        (RHO_T * D_FMAX - EPS, HETEROGENEOUS, "column"),
        (D_R, HETEROGENEOUS, "column"),  # D_max = D_Fmin: a column still fits
        (D_R - EPS, BLOCKED, "triangle"),
        (0.0, BLOCKED, "triangle"),
    ],
)
def test_every_row_and_its_boundaries(d_max, sigma, shape):
    d = decide(d_max)
    assert (d.sigma, d.shape) == (sigma, shape)
    assert d.reason
    if sigma in (KEEP, BLOCKED):
        assert d.matrix == TRIANGLE and d.scale == 1.0
    if sigma == ISOMORPHIC:
        assert d.scale == pytest.approx((d_max - D_R) / W_C)
        assert d.scale >= S_MIN - 1e-6
        assert d.matrix.bearings == TRIANGLE.bearings
        assert formation_width(d.matrix, D_R) == pytest.approx(d_max)


def test_isomorphic_reason_names_the_numbers():
    assert decide(4.2).reason == "passage 4.20 m < formation 4.68 m: shrink to 0.87"


def test_scatter_is_checked_before_the_width_rows():
    d = decide(1.7, scattered=True, waypoint=(3.0, 0.0))
    assert d.sigma == SCATTER and d.matrix == TRIANGLE and d.waypoint == (3.0, 0.0)


def test_blocked_report_wins_over_everything():
    assert decide(0.5, blocked=True, scattered=True).sigma == BLOCKED
    assert decide(math.inf, blocked=True).sigma == BLOCKED
    assert "blocked" in decide(0.5, blocked=True).reason


def test_heterogeneous_picks_the_widest_fitting_shape_and_breaks_ties_by_travel():
    line = library_shape("line", 5, 1.3)  # W_c 5.2, D_Fmax 6.2, rho_t = 5/6.2
    d = decide_sigma(line, "line", 1.3, report(4.5), D_R)
    # line cannot shrink below 5.0 m; wedge and triangle both shrink to exactly 4.5 m
    assert d.sigma == HETEROGENEOUS
    assert formation_width(d.matrix, D_R) == pytest.approx(4.5)
    assert d.scale == pytest.approx(3.5 / W_C)
    travel = {
        s: slot_change_distance(
            line.slot_map(), assign_slots(line.slot_map(), library_shape(s, 5, 1.3 * d.scale), 1)
        )
        for s in ("wedge", "triangle")
    }
    assert d.shape == min(travel, key=travel.get)
    assert d.matrix.root == 1


def _eager_best_shape(nominal, spacing, d_max, positions):
    """The σ = 2 choice by its definition: every fitting shape assigned, the widest, ties
    (within WIDTH_TOL_M, in SHAPES order) to the least travel."""
    best = None
    for shape in SHAPES:
        m = library_shape(shape, nominal.nrids, spacing)
        w_c, s_lo = lateral_spread(m), min_scale(m, D_R)
        s = max(1.0, s_lo) if w_c <= WIDTH_TOL_M else min(max(1.0, s_lo), (d_max - D_R) / w_c)
        if s < s_lo - 1e-12 or s <= 0:
            continue
        fitted = assign_slots(positions, m.scaled(max(s, s_lo)), nominal.root)
        width, change = formation_width(fitted, D_R), slot_change_distance(positions, fitted)
        if (
            best is None
            or width > best[0] + WIDTH_TOL_M
            or (abs(width - best[0]) <= WIDTH_TOL_M and change < best[1])
        ):
            best = (width, change, fitted, shape, max(s, s_lo))
    return best[2], best[3], best[4], best[0]


@settings(max_examples=80, deadline=None)
@given(
    n=st.integers(2, 6),
    nominal=st.sampled_from(["column", "line", "wedge", "triangle"]),
    d_max=st.floats(1.0, 7.0),
    spacing=st.sampled_from([1.3, 1.0 + 1e-9, 2.0]),
    data=st.data(),
)
def test_the_sigma_2_shape_is_the_one_every_fitted_shape_would_give(
    n, nominal, d_max, spacing, data
):
    """Robots are assigned only to the shapes a comparison needs: the same matrix, shape,
    scale and width (a relabelled matrix's width is its geometry's) as fitting them all."""
    m = library_shape(nominal, n, spacing)
    pos = {k: (data.draw(coord), data.draw(coord)) for k in m.nrids}
    if data.draw(st.booleans()):  # robots standing in a shape: ties go its way by travel
        there = library_shape(data.draw(st.sampled_from(SHAPES)), n, data.draw(st.floats(0.7, 2)))
        pos = {k: tuple(there.slot(k) + 0.01 * np.array(xy)) for k, xy in pos.items()}
    got = _best_library_shape(m, spacing, d_max, D_R, pos)
    want = _eager_best_shape(m, spacing, d_max, pos)
    assert got[0] == want[0] and got[1:] == want[1:]
    assert got[3] == formation_width(got[0], D_R)


def test_heterogeneous_keeps_the_leader_and_uses_positions():
    # nRIDs 3..7, leader 3; robots in a column behind the leader
    tri = library_shape("triangle", [3, 4, 5, 6, 7], 1.3)
    pos = {3: (0, 0), 4: (-4.0, 0), 5: (-1.0, 0), 6: (-3.0, 0), 7: (-2.0, 0)}
    d = decide_sigma(tri, "triangle", 1.3, report(3.0), D_R, positions=pos)
    assert d.shape == "column" and d.matrix.root == 3
    order = [3]
    while len(order) < 5:  # walk the column from the leader
        order.append(next(k for k in d.matrix.nrids if d.matrix.leader_of(k) == order[-1]))
    assert order == [3, 5, 7, 6, 4]


# -- assign_slots ---------------------------------------------------------------------------


def brute_force_cost(positions, target, leader):
    others = [k for k in positions if k != leader]
    slots = [target.slot(j) - target.slot(target.root) for j in target.nrids if j != target.root]
    p0 = np.asarray(positions[leader], float)
    best = math.inf
    for perm in itertools.permutations(range(len(others))):
        cost = sum(
            float(np.sum((np.asarray(positions[others[i]], float) - p0 - slots[c]) ** 2))
            for i, c in enumerate(perm)
        )
        best = min(best, cost)
    return 0.0 if not others else best


def squared_cost(positions, matrix):
    p0 = np.asarray(positions[matrix.root], float)
    return sum(
        float(np.sum((np.asarray(positions[k], float) - p0 - matrix.slot(k)) ** 2))
        for k in matrix.nrids
    )


coord = st.floats(-10, 10, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 6),
    shape=st.sampled_from(["column", "line", "wedge", "triangle"]),
    data=st.data(),
)
def test_assign_slots_is_optimal_and_keeps_the_leader_on_the_root(n, shape, data):
    ids = data.draw(st.lists(st.integers(1, 50), min_size=n, max_size=n, unique=True))
    leader = data.draw(st.sampled_from(ids))
    positions = {k: (data.draw(coord), data.draw(coord)) for k in ids}
    target = library_shape(shape, n, 1.3)  # labelled 1..n, unlike the robots
    m = assign_slots(positions, target, leader)
    assert m.root == leader
    assert sorted(m.nrids) == sorted(ids)
    np.testing.assert_allclose(np.sort(m.slots(), axis=0), np.sort(target.slots(), axis=0))
    assert squared_cost(positions, m) == pytest.approx(
        brute_force_cost(positions, target, leader), rel=1e-9, abs=1e-9
    )


def test_assign_slots_rejects_bad_input():
    col = library_shape("column", 3, 1.0)
    with pytest.raises(ValueError, match="leader 9"):
        assign_slots({1: (0, 0), 2: (1, 0), 3: (2, 0)}, col, 9)
    with pytest.raises(ValueError, match="2 robots for a formation of 3"):
        assign_slots({1: (0, 0), 2: (1, 0)}, col, 1)


def test_to_formation_frame_rotates_into_the_heading():
    f = to_formation_frame({2: (1.0, 2.0)}, (1.0, 1.0), math.pi / 2)
    np.testing.assert_allclose(f[2], [1.0, 0.0], atol=1e-12)


# -- step_mode (hysteresis) -----------------------------------------------------------------

PATH = 0.0  # path along +x


def step(state, decision, leader, followers):
    return step_mode(
        state,
        decision,
        leader_xy=leader,
        path_dir_rad=PATH,
        follower_xy=followers,
        robot_width_m=D_R,
    )


def test_shrink_applies_at_once_and_restore_waits_for_the_last_follower():
    s = initial_mode(TRIANGLE, "triangle", 1.3, D_R)
    assert s.applied.sigma == KEEP and s.zone_end is None
    narrow = decide(4.2, waypoint=(10.0, 0.0))
    s = step(s, narrow, (8.0, 0.0), {2: (6.0, 1.0), 3: (6.0, -1.0)})
    assert s.applied.sigma == ISOMORPHIC and s.zone_end == (10.0, 0.0)  # immediately

    open_ = decide(math.inf)
    # leader past, followers still inside the zone: no restore
    s = step(s, open_, (13.0, 0.0), {2: (10.5, 1.0), 3: (9.0, -1.0)})
    assert s.applied.sigma == ISOMORPHIC
    # last follower past the zone end by only 0.99 m: still no restore
    s = step(s, open_, (14.0, 0.0), {2: (12.0, 1.0), 3: (10.99, -1.0)})
    assert s.applied.sigma == ISOMORPHIC
    # every follower past by >= d_r': restore
    s = step(s, open_, (15.0, 0.0), {2: (13.0, 1.0), 3: (11.0, -1.0)})
    assert s.applied.sigma == KEEP and s.applied.matrix == TRIANGLE and s.zone_end is None


def test_a_shrink_tighter_only_by_the_noise_keeps_its_geometry():
    """With a noisy lidar each tick's D_max is a new sample of a minimum: taken at once, the
    scale would ratchet down with every new low. Within noise_tol_m the geometry stays and
    the waypoint is this tick's; beyond it, the tighter shrink applies."""
    s = initial_mode(TRIANGLE, "triangle", 1.3, D_R)
    followers = {2: (6.0, 1.0), 3: (6.0, -1.0)}

    def shrink(d_max, wp_y=0.0):
        return step_mode(
            s,
            decide(d_max, waypoint=(10.0, wp_y)),
            leader_xy=(8.0, 0.0),
            path_dir_rad=PATH,
            follower_xy=followers,
            robot_width_m=D_R,
            noise_tol_m=0.06,
        )

    s = shrink(4.2)
    first = s.applied
    assert first.sigma == ISOMORPHIC
    s = shrink(4.16, wp_y=0.05)  # 4 cm tighter: noise
    assert (s.applied.matrix, s.applied.scale, s.applied.reason) == (
        first.matrix,
        first.scale,
        first.reason,
    )
    assert s.applied.waypoint == (10.0, 0.05) and s.applied.d_max == 4.16
    s = shrink(4.1)  # 10 cm tighter than the geometry held: a narrower passage
    assert s.applied.scale < first.scale


WEST, NORTH, EAST = math.pi, math.pi / 2, 0.0


def test_restore_counts_the_way_the_zone_was_crossed_after_the_route_turns():
    """paper-fig16 after its narrow passage C: the column crosses C going west, the route
    turns north, then east. Followers that have left C westward are past it, although along
    the new heading (east) they lie behind its end."""
    s = initial_mode(TRIANGLE, "triangle", 1.3, D_R)
    lane = {2: (9.0, 18.0), 3: (10.0, 18.0)}
    s = step_mode(
        s,
        decide(3.0, waypoint=(3.0, 18.0)),
        leader_xy=(8.0, 18.0),
        path_dir_rad=WEST,
        follower_xy=lane,
        robot_width_m=D_R,
    )
    assert s.applied.sigma == HETEROGENEOUS and s.zone_end == (3.0, 18.0)
    assert s.zone_dir == WEST

    def after_the_turns(last_follower_xy):
        return step_mode(
            s,
            decide(math.inf),
            leader_xy=(0.5, 25.0),
            path_dir_rad=EAST,
            follower_xy={2: (-2.0, 23.0), 3: last_follower_xy},
            robot_width_m=D_R,
        )

    # still in the lane, 0.5 m beyond C's end: not past
    assert after_the_turns((2.5, 18.0)).applied.sigma == HETEROGENEOUS
    # out of C by more than d_r' westward, on the leg north: restored
    restored = after_the_turns((-2.0, 18.5))
    assert restored.applied.sigma == KEEP and restored.zone_end is None
    assert restored.zone_dir is None


def test_the_zone_direction_is_where_the_leader_went_when_the_end_last_moved():
    s = initial_mode(TRIANGLE, "triangle", 1.3, D_R)
    s = step_mode(
        s,
        decide(4.2, waypoint=(17.0, 13.0)),
        leader_xy=(17.0, 9.0),
        path_dir_rad=NORTH,
        follower_xy={2: (17.0, 7.0)},
        robot_width_m=D_R,
    )
    assert s.zone_end == (17.0, 13.0) and s.zone_dir == NORTH
    # a reduced passage seen after a turn west extends the zone, and with it its direction
    s = step_mode(
        s,
        decide(1.7, scattered=True, waypoint=(12.0, 18.0)),
        leader_xy=(16.0, 18.0),
        path_dir_rad=WEST,
        follower_xy={2: (17.0, 15.0)},
        robot_width_m=D_R,
    )
    assert s.applied.sigma == ISOMORPHIC and s.zone_end == (12.0, 18.0) and s.zone_dir == WEST
    # an open way ahead leaves the end, and its direction, where they were
    s = step_mode(
        s,
        decide(math.inf),
        leader_xy=(13.0, 18.0),
        path_dir_rad=WEST,
        follower_xy={2: (15.0, 18.0)},
        robot_width_m=D_R,
    )
    assert s.zone_end == (12.0, 18.0) and s.zone_dir == WEST


def test_no_flapping_in_a_jittery_corridor():
    s = initial_mode(TRIANGLE, "triangle", 1.3, D_R)
    followers = {2: (0.0, 1.0), 3: (0.0, -1.0)}
    seen = []
    for k, d in enumerate([3.0, 4.2, 7.0, 3.0, 4.2, math.inf]):
        s = step(s, decide(d, waypoint=(5.0 + k, 0.0)), (4.0 + k, 0.0), followers)
        seen.append(s.applied.sigma)
    assert seen == [HETEROGENEOUS] * 6
    assert s.zone_end == (9.0, 0.0)  # farthest narrow waypoint seen


def test_tighter_reduction_applies_at_once():
    s = initial_mode(TRIANGLE, "triangle", 1.3, D_R)
    s = step(s, decide(4.2, waypoint=(5.0, 0.0)), (3.0, 0.0), {2: (1.0, 0.0)})
    s = step(s, decide(3.0, waypoint=(7.0, 0.0)), (4.0, 0.0), {2: (2.0, 0.0)})
    assert s.applied.sigma == HETEROGENEOUS and s.zone_end == (7.0, 0.0)
    # a looser but still reduced passage ahead extends the narrow zone: the column stays
    s = step(s, decide(4.2, waypoint=(12.0, 0.0)), (11.0, 0.0), {2: (8.0, 0.0)})
    assert s.applied.sigma == HETEROGENEOUS and s.zone_end == (12.0, 0.0)
    s = step(s, decide(math.inf), (15.0, 0.0), {2: (13.0, 0.0)})
    assert s.applied.sigma == KEEP


def test_scatter_to_keep_follows_the_restore_rule():
    s = initial_mode(TRIANGLE, "triangle", 1.3, D_R)
    s = step(s, decide(1.7, scattered=True, waypoint=(6.0, 0.0)), (4.0, 0.0), {2: (2.0, 0.0)})
    assert s.applied.sigma == SCATTER
    s = step(s, decide(math.inf), (8.0, 0.0), {2: (6.5, 0.0)})
    assert s.applied.sigma == SCATTER
    s = step(s, decide(math.inf), (9.0, 0.0), {2: (7.0, 0.0)})
    assert s.applied.sigma == KEEP


def test_blocked_applies_at_once_and_keeps_the_held_geometry():
    s = initial_mode(TRIANGLE, "triangle", 1.3, D_R)
    s = step(s, decide(3.0, waypoint=(5.0, 0.0)), (3.0, 0.0), {2: (1.0, 0.0)})
    column = s.applied.matrix
    s = step(s, decide(0.5, blocked=True), (4.0, 0.0), {2: (2.0, 0.0)})
    assert s.applied.sigma == BLOCKED and s.applied.matrix == column
    # the way clears but the follower is still in the zone: resume in the held column
    s = step(s, decide(math.inf), (4.0, 0.0), {2: (2.0, 0.0)})
    assert s.applied.sigma == HETEROGENEOUS and s.applied.matrix == column


def test_decision_is_immutable():
    with pytest.raises(dataclasses.FrozenInstanceError):
        decide(7.0).sigma = 1  # type: ignore[misc]


# -- min_cost_assignment: enumeration for small teams, scipy beyond ---------------------------
@settings(max_examples=150, deadline=None)
@given(
    st.integers(1, 10).flatmap(
        lambda n: st.lists(
            st.lists(st.floats(0, 100, allow_nan=False), min_size=n, max_size=n),
            min_size=n,
            max_size=n,
        )
    )
)
def test_min_cost_assignment_is_optimal_and_a_permutation(rows):
    from scipy.optimize import linear_sum_assignment

    cost = np.array(rows)
    r, c = min_cost_assignment(cost)
    assert sorted(c.tolist()) == list(range(len(cost)))
    ref_r, ref_c = linear_sum_assignment(cost)
    assert cost[r, c].sum() == pytest.approx(cost[ref_r, ref_c].sum(), abs=1e-9)


def test_min_cost_assignment_rejects_a_non_square_matrix():
    with pytest.raises(ValueError, match="square"):
        min_cost_assignment(np.zeros((2, 3)))
