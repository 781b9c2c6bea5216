"""Passable width from synthetic lidar scans (eq. 25-33): scenes built from shapely geometry."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, box
from shapely.ops import unary_union

import swarm.perception as perception_mod
from swarm.formation import formation_width, library_shape
from swarm.kinematics import Pose2D, robot_to_world
from swarm.params import LidarSpec
from swarm.perception import (
    OPEN_SIDE,
    Cluster,
    cluster_hits,
    measure_passage,
    scan_points,
)

SPEC = LidarSpec(beams=360, range_m=8.0)
D_R = 1.0  # d_r' = 0.4 + 2 * 0.3 [m]
D_FMAX = formation_width(library_shape("triangle", 5, 1.3), D_R)  # 4.677 [m]
BEAM_RES_M = SPEC.range_m * 2 * math.pi / SPEC.beams  # [m] beam spacing at full range


def beam_gap_m(range_m: float) -> float:
    """Largest error [m] of a gap between two obstacle *ends* at range_m: one beam per end."""
    return 2 * range_m * 2 * math.pi / SPEC.beams


def cast(pose: Pose2D, obstacles, spec: LidarSpec = SPEC) -> np.ndarray:
    """Ranges [m] of every beam against shapely `obstacles` (range_m when nothing is hit)."""
    with np.errstate(divide="ignore", invalid="ignore"):  # GEOS's own arithmetic on slivers
        world = unary_union(obstacles)
    ang = spec.angles() + pose.theta
    ends = np.stack(
        [pose.x + spec.range_m * np.cos(ang), pose.y + spec.range_m * np.sin(ang)], axis=-1
    )
    rays = shapely.linestrings([[(pose.x, pose.y), (float(e[0]), float(e[1]))] for e in ends])
    hits = shapely.intersection(rays, world)
    with np.errstate(invalid="ignore"):  # a ray that hits nothing: NaN, replaced below
        r = shapely.distance(Point(pose.x, pose.y), hits)
    return np.where(shapely.is_empty(hits), spec.range_m, np.minimum(r, spec.range_m))


def in_frame(pose: Pose2D, geoms):
    """Geometries given in `pose`'s frame, placed in the world."""
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    return [shapely.affinity.affine_transform(g, [c, -s, s, c, pose.x, pose.y]) for g in geoms]


def measure(pose: Pose2D, obstacles, heading_rad: float | None = None, **kw):
    args = dict(
        heading_rad=pose.theta if heading_rad is None else heading_rad,
        look_ahead_m=6.0,
        robot_width_m=D_R,
        formation_width_m=D_FMAX,
    )
    args.update(kw)
    return measure_passage(pose, cast(pose, obstacles), SPEC, **args)


def corridor(width_m: float, length_m: float = 20.0):
    half = width_m / 2
    return [
        LineString([(-2, half), (length_m, half)]),
        LineString([(-2, -half), (length_m, -half)]),
    ]


# -- scan_points / cluster_hits ---------------------------------------------------------------


def test_scan_points_drops_beams_that_hit_nothing():
    spec = LidarSpec(beams=4, range_m=8.0)
    ranges = [8.0, np.nan, 2.0, 8.0 - 1e-9]
    pts, idx = scan_points(Pose2D(1.0, 1.0, math.pi / 2), ranges, spec)
    assert idx.tolist() == [2]
    np.testing.assert_allclose(pts, [[1.0, 3.0]], atol=1e-12)


def test_scan_points_rejects_wrong_beam_count():
    with pytest.raises(ValueError, match="expected 360 ranges"):
        scan_points(Pose2D(0, 0, 0), np.ones(10), SPEC)


def test_cluster_hits_splits_at_gap_and_merges_around_the_seam():
    pts = np.array([[0.0, -1.0], [0.0, -0.9], [5.0, 0.0], [5.0, 0.5], [0.0, -1.2]])
    idx = np.array([0, 1, 100, 101, 359])
    full = cluster_hits(pts, idx, 0.6, 360, full_circle=True)
    assert [len(c.points) for c in full] == [3, 2]
    np.testing.assert_allclose(full[0].points[0], [0.0, -1.2])  # beam 359 leads the merge
    assert full[0].extent_m == pytest.approx(0.3)
    np.testing.assert_allclose(full[1].centroid, [5.0, 0.25])
    fan = cluster_hits(pts, idx, 0.6, 360, full_circle=False)
    assert [len(c.points) for c in fan] == [2, 2, 1]
    assert cluster_hits(np.empty((0, 2)), np.empty(0, int), 0.6, 360, True) == []


def test_cluster_is_immutable():
    c = Cluster.of([[0, 0], [1, 0]])
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.extent_m = 3.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        c.points[0, 0] = 9.0


# -- measure_passage ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "pose, turn",
    [(Pose2D(0.0, 0.0, 0.0), 0.0), (Pose2D(2.0, -3.0, 0.7), 0.0), (Pose2D(1.0, 1.0, -2.0), 0.9)],
)
def test_two_parallel_walls_give_their_spacing(pose, turn):
    # Corridor along the path direction pose.theta; the robot itself may look elsewhere (turn).
    path = pose.theta
    walls = in_frame(Pose2D(pose.x, pose.y, path), corridor(3.0))
    robot = Pose2D(pose.x, pose.y, path + turn)
    rep = measure(robot, walls, heading_rad=path)
    assert rep.d_max == pytest.approx(3.0, abs=BEAM_RES_M)
    assert not rep.blocked and not rep.scattered
    # waypoint on the centre line of the corridor, ahead of the robot
    c, s = math.cos(path), math.sin(path)
    dx, dy = rep.waypoint[0] - pose.x, rep.waypoint[1] - pose.y
    assert -s * dx + c * dy == pytest.approx(0.0, abs=0.05)
    assert 0.0 <= c * dx + s * dy < 6.0
    assert len(rep.clusters) == 2 and rep.passage is rep.passages[0]


@settings(max_examples=20, deadline=None)
@given(
    x=st.floats(-20, 20),
    y=st.floats(-20, 20),
    theta=st.floats(-math.pi, math.pi),
    width=st.floats(1.2, 4.5),
)
def test_corridor_width_is_invariant_to_placement(x, y, theta, width):
    pose = Pose2D(x, y, theta)
    rep = measure(pose, in_frame(pose, corridor(width)))
    assert rep.d_max == pytest.approx(width, abs=BEAM_RES_M)


def test_wide_corridor_is_bounded_by_its_walls_not_the_band():
    rep = measure(Pose2D(0, 0, 0), corridor(7.0))  # walls at |y| = 3.5 < band 4.677
    assert rep.d_max == pytest.approx(7.0, abs=BEAM_RES_M)


@pytest.mark.parametrize("value", [8.0, math.inf, math.nan])
def test_scan_with_no_hits_is_open(value):
    rep = measure_passage(
        Pose2D(0, 0, 0),
        np.full(SPEC.beams, value),
        SPEC,
        heading_rad=0.0,
        look_ahead_m=6.0,
        robot_width_m=D_R,
        formation_width_m=D_FMAX,
    )
    assert math.isinf(rep.d_max) and rep.waypoint is None and rep.passage is None
    assert rep.clusters == () and rep.passages == ()
    assert not rep.blocked and not rep.scattered and rep.open


def test_obstacles_on_one_side_leave_the_way_open():
    rep = measure(Pose2D(0, 0, 0), [LineString([(0, 1.5), (10, 1.5)]), Point(3, 2.5).buffer(0.3)])
    assert math.isinf(rep.d_max) and rep.waypoint is None and not rep.blocked
    assert len(rep.clusters) >= 1


def test_obstacles_behind_or_beyond_the_band_are_ignored():
    obstacles = [*corridor(3.0, length_m=-0.5), *corridor(12.0)]  # behind; |y| = 6 > band
    rep = measure(Pose2D(0, 0, 0), obstacles)
    assert math.isinf(rep.d_max) and rep.clusters == ()


def test_field_of_small_posts_is_scattered():
    posts = [Point(x, y).buffer(0.15) for x in (2.0, 4.0, 6.0) for y in (-3.0, -1.0, 1.0, 3.0)]
    rep = measure(Pose2D(0, 0, 0), posts, look_ahead_m=7.0)
    assert rep.scattered and not rep.blocked
    assert len(rep.clusters) >= 6
    assert all(c.extent_m <= 0.3 + 1e-9 <= D_R for c in rep.clusters)
    # the path crosses the gap between the posts at (x, +-1): 2 - 2 * 0.15 = 1.7 m
    assert 1.7 - 1e-6 <= rep.d_max <= 1.7 + beam_gap_m(6.0)
    assert abs(rep.waypoint[1]) < 0.1


def test_wall_ends_coming_into_range_are_no_post_field():
    """A corridor 3.6 m wide whose walls start 7.3 m ahead: only their ends are in range, each
    a few hits of under d_r' at the range's fringe, like two posts. Their size is not known:
    the scan decides nothing (the zone may go on to them), and d_r' closer they are walls."""
    walls = [box(7.2, 1.8, 20.0, 2.0), box(7.2, -2.0, 20.0, -1.8)]
    rep = measure(Pose2D(0, 0, 0), walls, look_ahead_m=8.0)
    assert len(rep.clusters) == 2
    assert all(c.extent_m <= D_R for c in rep.clusters)  # they look like posts
    assert not rep.scattered and rep.undecided and not rep.blocked
    assert rep.far_end is not None and rep.far_end[0] > 7.0
    closer = measure(Pose2D(1.5, 0, 0), walls, look_ahead_m=8.0)
    assert not closer.scattered and not closer.undecided
    assert closer.d_max == pytest.approx(3.6, abs=0.05)


def test_posts_coming_into_range_are_judged_once_closer():
    posts = [Point(7.6, y).buffer(0.15) for y in (-3.0, -1.0, 1.0, 3.0)]
    far = measure(Pose2D(0, 0, 0), posts, look_ahead_m=8.0)
    assert not far.scattered and far.undecided
    near = measure(Pose2D(1.2, 0, 0), posts, look_ahead_m=8.0)
    assert near.scattered and not near.undecided


def test_a_field_deeper_than_the_range_is_judged_on_its_near_posts():
    """Posts at the fringe are unknown, not a veto: the near ones make the field."""
    posts = [Point(x, y).buffer(0.15) for x in (2.0, 4.0, 6.0, 7.7) for y in (-3.0, -1.0, 1.0, 3.0)]
    rep = measure(Pose2D(0, 0, 0), posts, look_ahead_m=8.0)
    assert rep.scattered and not rep.undecided
    assert rep.far_end is not None and rep.far_end[0] < 7.0  # the field known so far


def test_a_wall_beside_fringe_hits_decides_the_scan():
    """A long wall near the path is large whatever lies at the fringe: no field to wait for."""
    rep = measure(
        Pose2D(0, 0, 0), [box(1.0, 1.2, 9.0, 1.4), Point(7.6, -0.6).buffer(0.15)], look_ahead_m=8.0
    )
    assert not rep.scattered and not rep.undecided


def test_few_wide_obstacles_are_not_scattered():
    rep = measure(Pose2D(0, 0, 0), [box(3, 0.8, 5, 3), box(3, -3, 5, -0.8)])
    assert not rep.scattered
    assert rep.d_max == pytest.approx(1.6, abs=0.02)


def test_followers_are_not_obstacles():
    followers = [Point(0.6, 1.0).buffer(0.2), Point(1.2, -1.1).buffer(0.2), Point(-1.3, 0)]
    seen = measure(Pose2D(0, 0, 0), followers)
    assert math.isfinite(seen.d_max)  # taken for a narrow gap when not told
    rep = measure(
        Pose2D(0, 0, 0),
        followers,
        ignore_xy=np.array([[0.6, 1.0], [1.2, -1.1], [-1.3, 0.0]]),
        ignore_radius_m=0.4,
    )
    assert math.isinf(rep.d_max) and rep.clusters == () and not rep.blocked


def test_ignore_keeps_real_obstacles():
    walls = corridor(3.0)
    rep = measure(
        Pose2D(0, 0, 0),
        [*walls, Point(1.0, 0.0).buffer(0.2)],
        ignore_xy=[[1.0, 0.0]],
        ignore_radius_m=0.4,
    )
    assert rep.d_max == pytest.approx(3.0, abs=BEAM_RES_M)


def test_obstacle_dead_ahead_detours_through_the_wider_gap():
    # corridor 6 m wide, a box across y in [-1.0, 0.3] at x in [4, 5]: gaps 2.7 m (left), 2.0 m
    scene = [*corridor(6.0), box(4.0, -1.0, 5.0, 0.3)]
    rep = measure(Pose2D(0, 0, 0), scene)
    assert not rep.blocked
    assert rep.d_max == pytest.approx(2.7, abs=0.05)
    assert rep.waypoint[1] == pytest.approx((0.3 + 3.0) / 2, abs=0.1)  # off-centre, left
    widths = sorted(p.width_m for p in rep.passages)
    assert widths == pytest.approx([2.0, 2.7], abs=0.05)


def test_lone_obstacle_dead_ahead_detours_beside_it():
    rep = measure(Pose2D(0, 0, 0), [box(4.0, -1.0, 5.0, 0.3)])
    assert not rep.blocked and math.isfinite(rep.d_max)
    assert rep.passage.clusters[1] == OPEN_SIDE
    assert rep.d_max == pytest.approx(D_FMAX - 0.3, abs=0.05)  # to the band edge, a lower bound
    assert rep.waypoint[1] > 0.3 + D_R / 2


def test_a_face_seen_end_on_is_no_passage():
    """Beside a block, its face runs nearly along the beams: half a milliradian of heading
    error in the odometry puts a hit on it a beam's breadth off the others, and the face
    breaks into clusters. The gap between them lies along the line of sight and is no
    passage (the leader of a 3 m block on the way to the goal used to steer into one, onto
    the face, and stop blocked). The way on is the opening below the block."""
    block = box(10.5, -1.5, 13.5, 1.5)
    true = Pose2D(6.5575, -1.5779, -0.42078)  # where the world cast the scan from
    believed = Pose2D(6.5575, -1.5778, -0.42031)  # the leader's odometry
    ranges = cast(true, [block])
    rep = measure_passage(believed, ranges, SPEC, heading_rad=0.0902, look_ahead_m=8.0,
                          robot_width_m=D_R, formation_width_m=D_FMAX)  # fmt: skip
    assert len(rep.clusters) == 2  # the face did break
    assert not rep.blocked
    for p in rep.passages:
        assert block.distance(Point(*p.waypoint)) > D_R / 2, p
    assert rep.waypoint[1] < -1.5 - D_R / 2


def test_a_body_just_ahead_of_a_corridor_leaves_the_room_beside_it():
    """A dead robot 0.5 m ahead, a corridor's entrance 6 m behind it at nearly the same
    bearings: the gaps from the body to the walls run along the line of sight (out of sight),
    and the open room beside the body is the way (nine robots, the leader killed in the
    approach: its successor used to stop blocked behind the body)."""
    body = Point(3.77, 0.0).buffer(0.2)
    walls = [LineString([(10.0, 3.0), (20.0, 3.0)]), LineString([(10.0, -3.0), (20.0, -3.0)])]
    rep = measure(Pose2D(3.24, 0.01, -0.18), [body, *walls], heading_rad=0.0,
                  formation_width_m=7.79, look_ahead_m=8.0)  # fmt: skip
    assert not rep.blocked and rep.d_max >= D_R
    assert rep.passage.clusters[1] == OPEN_SIDE
    assert abs(rep.waypoint[1]) > 0.2 + D_R / 2  # beside the body, not through it


def test_dead_end_is_blocked():
    u_turn = [*corridor(3.0, length_m=5.0), LineString([(5.0, -1.5), (5.0, 1.5)])]
    rep = measure(Pose2D(0, 0, 0), u_turn)
    assert rep.blocked and rep.waypoint is None and rep.d_max < D_R


def test_wall_with_a_gap_narrower_than_a_robot_is_blocked():
    wall = [LineString([(4.0, -10.0), (4.0, -0.3)]), LineString([(4.0, 0.3), (4.0, 10.0)])]
    rep = measure(Pose2D(0, 0, 0), wall)
    assert rep.blocked and rep.d_max < D_R and not rep.scattered


def test_wall_with_an_off_path_gap_detours_through_it():
    wall = [LineString([(4.0, -10.0), (4.0, 1.0)]), LineString([(4.0, 2.5), (4.0, 10.0)])]
    rep = measure(Pose2D(0, 0, 0), wall)
    assert not rep.blocked
    assert 1.5 - 1e-6 <= rep.d_max <= 1.5 + beam_gap_m(4.8)
    np.testing.assert_allclose(rep.waypoint, [4.0, 1.75], atol=0.1)


def test_passage_points_are_in_the_world_frame():
    pose = Pose2D(10.0, 5.0, math.pi / 2)
    walls = in_frame(pose, corridor(3.0))
    rep = measure(pose, walls)
    a, b = rep.passage.a, rep.passage.b
    assert math.dist(a, b) == pytest.approx(rep.d_max)
    np.testing.assert_allclose((a + b) / 2, rep.waypoint)
    assert sorted([a[0], b[0]]) == pytest.approx([8.5, 11.5], abs=1e-6)
    assert robot_to_world(pose, [0.0, 0.0]).tolist() == [10.0, 5.0]


# -- LidarSpec.nearest_beam: arithmetic, checked against the argmin over every beam -------------
@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from([(360, 2 * math.pi), (7, 2 * math.pi), (180, math.pi), (90, 4.0), (2, 0.5)]),
    st.floats(-10, 10, allow_nan=False),
)
def test_nearest_beam_matches_the_brute_force_argmin(beams_fov, bearing):
    spec = LidarSpec(beams=beams_fov[0], fov_rad=beams_fov[1])
    diff = np.abs((spec.angles() - bearing + math.pi) % (2 * math.pi) - math.pi)
    k, off = spec.nearest_beam(bearing)
    assert off == pytest.approx(float(diff.min()), abs=1e-9)
    assert diff[k] == pytest.approx(float(diff.min()), abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=2, max_size=120))
def test_cluster_extent_is_the_largest_pairwise_distance(points):
    p = np.array(points)
    brute = max(math.dist(a, b) for a in p for b in p)
    assert Cluster.of(p).extent_m == pytest.approx(brute, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=1, max_size=120),
    st.sampled_from(["extent", "ends", "random"]),
    st.floats(0.0, 15.0),
    st.booleans(),
)
def test_extent_at_most_answers_as_the_extent_does(points, at, limit, part_only):
    """The shortcut over the first and last points never changes the answer: limits at the
    extent itself, at the ends' distance (where the shortcut starts) and anywhere."""
    p = np.array(points, dtype=float)
    whole = None
    if part_only and len(p) > 1:  # the window's part of a larger obstacle
        whole, p = p, p[: len(p) // 2]
    cluster = Cluster(p, p.mean(axis=0), whole)
    pts = p if whole is None else whole
    extent = perception_mod._extent(pts)
    chosen = {"extent": extent, "ends": math.dist(pts[0], pts[-1]), "random": limit}[at]
    for lim in (chosen, np.nextafter(chosen, -1.0), np.nextafter(chosen, 20.0)):
        fresh = Cluster(p, p.mean(axis=0), whole)  # extent_m is cached: one per question
        assert fresh.extent_at_most(float(lim)) is (extent <= float(lim))
    assert cluster.extent_at_most(extent) and cluster.extent_m == extent


@pytest.mark.skipif(perception_mod._KERNEL is None, reason="swarm._perception_kernel not built")
@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=0, max_size=120),
    st.integers(0, 3),
)
def test_the_compiled_extent_is_numpys_bit_for_bit(points, repeats):
    """All pairs below EXTENT_DIRECT_MAX points, the hull's above; repeated and collinear
    points (a hull that is a line or a point) included."""
    p = np.array(points, dtype=float).reshape(-1, 2)
    p = np.vstack([p] + [p[:1]] * min(repeats, len(p)))
    line = np.column_stack([np.linspace(0, 1, 60), np.linspace(0, 2, 60)])
    for q in (p, line, np.zeros((60, 2))):
        compiled = perception_mod._extent(q, compiled=True)
        assert compiled.hex() == perception_mod._extent(q, compiled=False).hex()


def test_a_block_dead_ahead_is_a_detour_and_a_corridor_is_not():
    """step 7: beside a block the widest candidate is taken (a detour, which the leader may
    hold); a corridor's walls give a gap the path crosses, which it must take."""
    block = measure(Pose2D(0, 0, 0), [box(4.0, -1.0, 5.0, 1.0)])
    assert block.detour and not block.blocked and block.passage is not None
    assert block.passage in block.passages
    assert not measure(Pose2D(0, 0, 0), corridor(3.0)).detour
    assert not measure(Pose2D(0, 0, 0), []).detour  # open


def test_a_way_seen_only_end_on_decides_nothing_instead_of_blocking():
    """A block near on the left hides the gap between it and the wall ahead: that gap runs
    along the line of sight, so no beam looks into it, and there is no other way. It may be
    the way through (1.5 m wide): the scan decides nothing, and the leader goes on until it
    sees it. It used to be "blocked", a stop for good: a leader taking over among polygons
    was held there for 25 s, beyond the world's 5 s that end the run (docs/decisions.md)."""
    ahead = box(4.5, -5.0, 6.0, 2.5)
    rep = measure(Pose2D(0, 0, 0), [box(1.5, 0.6, 3.0, 3.0), ahead])
    assert rep.passages == () and len(rep.clusters) == 2  # the gap is out of sight
    assert not rep.blocked and rep.undecided
    assert rep.waypoint is None and rep.far_end is None
    # The near block reaching to within a robot's width of the wall: one obstacle, no way.
    rep = measure(Pose2D(0, 0, 0), [box(1.5, 0.6, 4.0, 3.0), ahead])
    assert rep.blocked and not rep.undecided


# -- the compiled front (swarm/_perception_kernel.c) -------------------------------------------


def _canonical(x):
    """A report as nested tuples, floats by their bits and arrays by their bytes."""
    if dataclasses.is_dataclass(x):
        return (type(x).__name__, *(_canonical(getattr(x, f.name)) for f in dataclasses.fields(x)))
    if isinstance(x, np.ndarray):
        return (x.shape, str(x.dtype), x.tobytes())
    if isinstance(x, (tuple, list)):
        return tuple(_canonical(v) for v in x)
    return float(x).hex() if isinstance(x, float) else x


@pytest.mark.skipif(perception_mod._KERNEL is None, reason="swarm._perception_kernel not built")
@settings(max_examples=150, deadline=None)
@given(
    pose=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-math.pi, math.pi)),
    heading=st.floats(-math.pi, math.pi),
    boxes=st.lists(
        st.tuples(st.floats(-7, 7), st.floats(-7, 7), st.floats(0.05, 3), st.floats(0.05, 3)),
        max_size=8,
    ),
    others=st.lists(st.tuples(st.floats(-6, 6), st.floats(-6, 6)), max_size=4),
    ignore_radius=st.sampled_from([0.0, 0.4, 1.5]),
    beams_fov=st.sampled_from([(360, 2 * math.pi), (90, 2 * math.pi), (181, math.pi)]),
    noise=st.lists(st.sampled_from([0.0, math.inf, -1.0, math.nan]), min_size=3, max_size=3),
)
def test_the_compiled_front_gives_the_same_report_bit_for_bit(
    pose, heading, boxes, others, ignore_radius, beams_fov, noise
):
    """Hits, robots set aside, the window, cluster breaks and the seam: every field of the
    report, each cluster's extent included, the same with either front; beams reading inf,
    NaN or a negative range (hit nothing) too."""
    spec = LidarSpec(beams=beams_fov[0], range_m=8.0, fov_rad=beams_fov[1])
    p = Pose2D(*pose)
    obstacles = [box(x, y, x + w, y + h) for x, y, w, h in boxes]
    ranges = cast(p, obstacles, spec) if obstacles else np.full(spec.beams, spec.range_m)
    ranges[: len(noise)] = noise
    kw = dict(
        heading_rad=heading,
        look_ahead_m=6.0,
        robot_width_m=D_R,
        formation_width_m=D_FMAX,
        ignore_xy=others or None,
        ignore_radius_m=ignore_radius,
    )
    reports = [measure_passage(p, ranges, spec, **kw, compiled=c) for c in (False, True)]
    assert _canonical(reports[0]) == _canonical(reports[1])
    extents = [[float(c.extent_m).hex() for c in r.clusters] for r in reports]
    assert extents[0] == extents[1]
