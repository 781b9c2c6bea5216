"""The shipped scenarios have the geometry they claim, measured with shapely.

Widths are free widths across the route: a long line perpendicular to the route through a route
point, minus the obstacles; the free piece that contains the route point. Zones are classified
with the paper triangle's numbers from swarm.formation (DESIGN.md §4).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from shapely.geometry import LineString, Point
from shapely.geometry.base import BaseGeometry

from sim_world.scenario import Scenario, load_scenario
from swarm.formation import formation_width, library_shape, threshold_ratio

TRIANGLE = library_shape("triangle", 5, 1.3)
D_R_PRIME = 1.0  # d_r 0.4 + 2 l_s 0.3
D_FMAX = formation_width(TRIANGLE, D_R_PRIME)  # 4.677 m
RHO_T = threshold_ratio(TRIANGLE, D_R_PRIME)  # 0.8186
HALF_LINE = 30.0  # [m] half length of the measuring line
NAMES = [
    "corridor",
    "dead-end",
    "formation-init",
    "narrow",
    "open-field",
    "paper-fig16",
    "scattered",
]


def free_width(union: BaseGeometry, p: tuple[float, float], heading: np.ndarray) -> float:
    """Free width [m] across `heading` through `p` (2 * HALF_LINE when nothing is hit)."""
    n = np.array([-heading[1], heading[0]]) / np.hypot(*heading)
    c = np.asarray(p, float)
    line = LineString([c - HALF_LINE * n, c + HALF_LINE * n])
    free = line.difference(union)
    for piece in getattr(free, "geoms", [free]):
        if piece.distance(Point(p)) < 1e-9:
            return piece.length
    return 0.0


def classify(width: float) -> str:
    """The strategy the width alone calls for (σ 0 / 1 / 2, or blocked)."""
    rho = width / D_FMAX
    if rho >= 1:
        return "keep"
    if rho >= RHO_T:
        return "shrink"
    return "column" if width >= D_R_PRIME else "blocked"


def path_of(s: Scenario) -> list[tuple[float, float]]:
    lead = s.mission.starts[0]
    return [(lead.x, lead.y), *s.mission.waypoints()]


def samples(s: Scenario, step: float = 0.25) -> list[tuple[float, tuple[float, float], np.ndarray]]:
    """(distance along the path, point, heading) every `step` metres."""
    out = []
    travelled = 0.0
    pts = path_of(s)
    for a, b in itertools.pairwise(pts):
        a_, b_ = np.asarray(a), np.asarray(b)
        seg = float(np.hypot(*(b_ - a_)))
        if seg == 0:
            continue
        h = (b_ - a_) / seg
        for t in np.arange(0.0, seg, step):
            out.append((travelled + t, tuple(a_ + t * h), h))
        travelled += seg
    return out


def runs(s: Scenario, until: float = math.inf) -> list[tuple[str, float, float]]:
    """Runs of equal classification along the path: (class, start, end) [m]."""
    out: list[tuple[str, float, float]] = []
    union = s.obstacle_union()
    for d, p, h in samples(s):
        if d > until:
            break
        k = classify(free_width(union, p, h))
        if out and out[-1][0] == k:
            out[-1] = (k, out[-1][1], d)
        else:
            out.append((k, d, d))
    return out


def test_paper_triangle_numbers() -> None:
    assert abs(D_FMAX - 4.677) < 1e-3
    assert abs(RHO_T - 0.8186) < 1e-4
    assert abs(RHO_T * D_FMAX - 3.828) < 1e-3


@pytest.mark.parametrize("name", NAMES)
def test_starts_are_clear_and_in_formation(name: str) -> None:
    s = load_scenario(name)
    union = s.obstacle_union()
    for r in s.mission.starts:
        assert union.is_empty or union.distance(Point(r.x, r.y)) >= s.mission.robot.body_radius_m
    if name == "formation-init":
        return
    lead = s.mission.starts[0]
    c, si = math.cos(lead.theta), math.sin(lead.theta)
    for r in s.mission.starts[1:]:
        sx, sy = s.mission.formation.slot(r.nrid)
        assert r.theta == lead.theta
        assert math.hypot(lead.x + c * sx - si * sy - r.x, lead.y + si * sx + c * sy - r.y) < 0.01


@pytest.mark.parametrize("name", [n for n in NAMES if n != "dead-end"])
def test_route_keeps_half_a_theoretical_width_from_obstacles(name: str) -> None:
    s = load_scenario(name)
    route, union = LineString(path_of(s)), s.obstacle_union()
    assert not route.intersects(union)
    assert union.is_empty or route.distance(union) >= D_R_PRIME / 2


# -- paper-fig16 -------------------------------------------------------------------------------

# zone: (centre waypoint, documented free width [m], expected strategy)
PAPER_ZONES = {
    "A": ((8.5, 0.0), 7.0, "keep"),
    "B": ((17.0, 9.5), 4.2, "shrink"),
    "C": ((7.0, 18.0), 3.0, "column"),
    "D": ((8.0, 25.0), 7.0, "keep"),
}
PAPER_E_CENTRE = (19.2, 25.0)


def _heading_into(s: Scenario, waypoint: tuple[float, float]) -> np.ndarray:
    pts = path_of(s)
    i = pts.index(waypoint)
    return np.asarray(pts[i]) - np.asarray(pts[i - 1])


def test_paper_zones_have_their_documented_widths_and_strategies() -> None:
    s = load_scenario("paper-fig16")
    union = s.obstacle_union()
    got = {}
    for zone, (centre, width, _) in PAPER_ZONES.items():
        assert centre in s.mission.route
        h = _heading_into(s, centre)
        h = h / np.hypot(*h)
        # constant over +-3 m around the centre: the whole formation fits inside the zone
        for t in (-3.0, -1.5, 0.0, 1.5, 3.0):
            p = tuple(np.asarray(centre) + t * h)
            assert free_width(union, p, h) == pytest.approx(width, abs=1e-6), (zone, t)
        got[zone] = classify(width)
    assert got == {z: v[2] for z, v in PAPER_ZONES.items()}
    assert [got[z] for z in "ABCD"] == ["keep", "shrink", "column", "keep"]


def test_paper_connecting_stretches_do_not_change_the_strategy() -> None:
    s = load_scenario("paper-fig16")
    e_start = next(d for d, p, _ in samples(s) if p == PAPER_E_CENTRE) - 2.5
    found = runs(s, until=e_start)
    assert [k for k, _, _ in found] == ["keep", "shrink", "keep", "column", "keep"]
    _, shrink, open_bc, column, open_after = found
    assert shrink[2] - shrink[1] >= 6.5  # zone B, about 7 m
    assert column[2] - column[1] >= 7.5  # zone C, about 8 m: the 5.2 m column fits
    assert open_bc[2] - open_bc[1] >= 5.0  # room to act between B and C
    assert open_after[2] - open_after[1] >= 5.0


def test_paper_route_length_and_ends() -> None:
    s = load_scenario("paper-fig16")
    assert path_of(s)[0] == (0.0, 0.0) and s.mission.goal == (25.0, 25.0)
    assert 60.0 <= LineString(path_of(s)).length <= 100.0
    lead = s.mission.starts[0]
    first = s.mission.route[0]
    assert lead.theta == pytest.approx(math.atan2(first[1] - lead.y, first[0] - lead.x))


def _check_post_field(posts: list[tuple[float, float, float]]) -> None:
    assert len(posts) >= 6
    for i, (x, y, r) in enumerate(posts):
        assert 2 * r <= D_R_PRIME  # each post no wider than a robot's theoretical width
        gaps = [
            math.hypot(x - x2, y - y2) - r - r2 for j, (x2, y2, r2) in enumerate(posts) if j != i
        ]
        nearest = min(gaps)
        assert 1.6 <= nearest < D_FMAX  # one robot passes, the formation does not
        assert 1.0 <= nearest <= 4.68


def test_paper_zone_e_is_a_field_of_small_posts() -> None:
    s = load_scenario("paper-fig16")
    posts = [c for c in s.circles if 16.0 <= c[0] <= 22.0]
    assert posts == list(s.circles)
    _check_post_field(posts)
    h = _heading_into(s, PAPER_E_CENTRE)
    w = free_width(s.obstacle_union(), PAPER_E_CENTRE, h)
    assert D_R_PRIME <= w < D_FMAX
    # the field is wider than the formation: it cannot go around it within D_Fmax
    ys = [c[1] for c in posts]
    assert max(ys) - min(ys) >= 2 * D_FMAX


def test_paper_goal_slots_are_clear_of_the_posts() -> None:
    s = load_scenario("paper-fig16")
    gx, gy = s.mission.goal
    union = s.obstacle_union()
    for nrid in s.mission.nrids:
        sx, sy = s.mission.formation.slot(nrid)  # heading east at the goal
        assert union.distance(Point(gx + sx, gy + sy)) >= D_R_PRIME


# -- the other scenarios -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "centre", "width", "strategy"),
    [
        ("corridor", (11.0, 0.0), 4.2, "shrink"),
        ("narrow", (11.0, 0.0), 2.6, "column"),
        ("dead-end", (9.0, 0.0), 6.0, "keep"),
    ],
)
def test_passage_width_and_strategy(
    name: str, centre: tuple[float, float], width: float, strategy: str
) -> None:
    s = load_scenario(name)
    union = s.obstacle_union()
    h = np.array([1.0, 0.0])
    for dx in (-4.0, 0.0, 4.0):  # along the ~10 m passage
        p = (centre[0] + dx, centre[1])
        assert free_width(union, p, h) == pytest.approx(width, abs=1e-6)
    assert classify(width) == strategy


@pytest.mark.parametrize(
    ("name", "expected", "length"),
    [("corridor", "shrink", 10.0), ("narrow", "column", 10.0)],
)
def test_passage_has_open_space_before_and_after(name: str, expected: str, length: float) -> None:
    found = runs(load_scenario(name))
    assert [k for k, _, _ in found] == ["keep", expected, "keep"]
    before, zone, after = found
    assert zone[2] - zone[1] == pytest.approx(length, abs=0.3)
    assert before[2] - before[1] >= 5.0 and after[2] - after[1] >= 5.0


def test_scattered_is_a_field_of_small_posts_across_the_route() -> None:
    s = load_scenario("scattered")
    assert s.polygons == ()
    _check_post_field(list(s.circles))
    union = s.obstacle_union()
    for x in (9.0, 11.0, 13.0):  # each row
        w = free_width(union, (x, 0.0), np.array([1.0, 0.0]))
        assert D_R_PRIME <= w < D_FMAX
    ys = [c[1] for c in s.circles]
    assert max(ys) - min(ys) >= 2 * D_FMAX
    assert min(c[0] for c in s.circles) - s.mission.starts[0].x >= 8.0
    assert s.mission.goal[0] - max(c[0] for c in s.circles) >= 6.0


def test_dead_end_has_no_passable_gap() -> None:
    s = load_scenario("dead-end")
    union = s.obstacle_union()
    route = LineString(path_of(s))
    assert route.buffer(D_R_PRIME / 2).intersects(union)  # the straight way is too narrow
    back = free_width(union, (14.0, 0.0), np.array([1.0, 0.0]))
    assert back == pytest.approx(0.6, abs=1e-6)
    assert classify(back) == "blocked"
    # across the U's back and along its sides, no opening passes a robot of width d_r'
    for a, b in [
        ((14.0, -3.0), (14.0, 3.0)),
        ((4.0, 3.1), (14.0, 3.1)),
        ((4.0, -3.1), (14.0, -3.1)),
    ]:
        free = LineString([a, b]).difference(union)
        assert all(piece.length < D_R_PRIME for piece in getattr(free, "geoms", [free]))
    assert union.distance(Point(*s.mission.goal)) > 1.0


def test_open_field_obstacles_are_far_from_the_route() -> None:
    s = load_scenario("open-field")
    route = LineString(path_of(s))
    assert route.length == pytest.approx(20.0)
    assert route.distance(s.obstacle_union()) >= D_FMAX + 2.0
    assert [k for k, _, _ in runs(s)] == ["keep"]


def test_formation_init_has_an_open_way_to_a_goal_15_m_away() -> None:
    s = load_scenario("formation-init")
    assert s.polygons == () and s.circles == ()
    assert math.hypot(*s.mission.goal) == pytest.approx(15.0)  # from the area's centre (0, 0)
