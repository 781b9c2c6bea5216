"""Lidar ray casting against exact references: shapely for polygons, the quadratic for discs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st
from shapely.affinity import rotate
from shapely.geometry import LineString, Point, Polygon, box

import sim_world.lidar as lidar_mod
from sim_world.lidar import LidarScene, robust_union
from swarm.params import LidarSpec

NO_BODIES = (np.zeros((0, 2)), 0.2)


def reference_ranges(
    polygons: list[Polygon],
    circles: list[tuple[float, float, float]],
    origin: tuple[float, float],
    heading: float,
    spec: LidarSpec,
) -> np.ndarray:
    """Exact first-hit distance per beam, computed beam by beam without the module's math."""
    ox, oy = origin
    out = np.full(spec.beams, spec.range_m)
    # From free space the first entry into any polygon is the first hit: the nearest boundary
    # point over the polygons one by one. (Their union's boundary is the same, but GEOS's
    # overlay raised a TopologyException on walls meeting at a subnormal coordinate.)
    boundaries = [poly.boundary for poly in polygons]
    for b, a in enumerate(spec.angles()):
        dx, dy = math.cos(heading + a), math.sin(heading + a)
        best = spec.range_m
        ray = LineString([(ox, oy), (ox + dx * spec.range_m, oy + dy * spec.range_m)])
        for edge in boundaries:
            hit = ray.intersection(edge)
            if not hit.is_empty:
                best = min(best, Point(ox, oy).distance(hit))
        for cx, cy, r in circles:
            # |o + t d - c|^2 = r^2  ->  t^2 + 2 t (d.(o-c)) + |o-c|^2 - r^2 = 0
            bq = dx * (ox - cx) + dy * (oy - cy)
            cq = (ox - cx) ** 2 + (oy - cy) ** 2 - r * r
            disc = bq * bq - cq
            if disc >= 0:
                roots = [t for t in (-bq - math.sqrt(disc), -bq + math.sqrt(disc)) if t >= 0]
                if roots:
                    best = min(best, min(roots))
        out[b] = best
    return out


def assert_matches_reference(got, polygons, circles, origin, heading, spec) -> None:
    """Within 1e-6 of the exact ranges; a beam that grazes a vertex or a tangent point within
    1e-9 rad may go either way, so it may match the reference of a beam turned by +-1e-9."""
    refs = [
        reference_ranges(polygons, circles, origin, heading + e, spec) for e in (0, 1e-9, -1e-9)
    ]
    err = np.min([np.abs(got - r) for r in refs], axis=0)
    assert err.max() <= 1e-6, (np.argmax(err), got[np.argmax(err)], refs[0][np.argmax(err)])
    assert (np.abs(got - refs[0]) <= 1e-6).mean() > 0.9  # grazing beams are rare


def cast_one(scene: LidarScene, origin, heading, spec, bodies=NO_BODIES, me=-1, rng=None):
    return scene.cast(
        np.array([origin], dtype=float),
        np.array([heading]),
        spec,
        bodies[0],
        bodies[1],
        np.array([me]),
        rng,
    )[0]


coord = st.floats(-8.0, 8.0, allow_nan=False)
size = st.floats(0.2, 4.0, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)
rect = st.builds(
    lambda cx, cy, lx, ly, a: rotate(box(cx - lx / 2, cy - ly / 2, cx + lx / 2, cy + ly / 2), a),
    coord,
    coord,
    size,
    size,
    angle,
)
wall = st.builds(
    lambda x0, y0, x1, y1, th: LineString([(x0, y0), (x1, y1)]).buffer(th / 2, cap_style="flat"),
    coord,
    coord,
    coord,
    coord,
    st.floats(0.05, 0.5),
).filter(lambda p: isinstance(p, Polygon) and not p.is_empty)
circle = st.tuples(coord, coord, st.floats(0.1, 2.0))


SUBNORMAL_WALLS = [
    LineString(ends).buffer(th / 2, cap_style="flat")
    for ends, th in (
        ([(0.0, 0.0), (0.0, -1.0)], 0.5),
        ([(0.0, 0.0), (1.0, 0.0)], 0.25),
        ([(0.0, 2.2250738585e-313), (0.0, -0.0625)], 0.5),
    )
]


def test_walls_whose_exact_union_fails_still_make_a_scene():
    """GEOS's overlay raises on these valid walls; the scene snaps them to 1 nm instead."""
    with pytest.raises(shapely.errors.GEOSException):
        shapely.union_all(SUBNORMAL_WALLS)
    scene = LidarScene(SUBNORMAL_WALLS, [])
    assert scene.inside([[0.0, -0.5], [0.9, 0.0]]).all()
    assert not scene.inside([[0.0, 0.5]]).any()
    union = robust_union(SUBNORMAL_WALLS)
    assert union.area == pytest.approx(0.5 + 0.25 - 0.25 * 0.125, abs=1e-6)  # one overlap


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(
    rects=st.lists(rect, max_size=4),
    walls=st.lists(wall, max_size=3),
    circles=st.lists(circle, max_size=3),
    origin=st.tuples(coord, coord),
    heading=angle,
    range_m=st.floats(1.0, 12.0),
)
@example(  # found by hypothesis: walls meeting at a subnormal y broke GEOS's union
    rects=[],
    walls=SUBNORMAL_WALLS,
    circles=[],
    origin=(0.0, 0.5),
    heading=-math.pi / 2,
    range_m=1.0,
)
def test_ranges_match_exact_geometry_on_random_scenes(
    rects, walls, circles, origin, heading, range_m
):
    polygons = rects + walls
    scene = LidarScene(polygons, circles, cell_m=1.5)
    assume(scene.signed_distance_m([origin])[0] > 1e-3)  # origin in free space
    spec = LidarSpec(beams=90, range_m=range_m)
    got = cast_one(scene, origin, heading, spec)
    assert_matches_reference(got, polygons, circles, origin, heading, spec)


@settings(max_examples=150, deadline=None)
@given(
    rects=st.lists(rect, min_size=1, max_size=4),
    origin=st.tuples(coord, coord),
    heading=angle,
    fov=st.floats(0.1, 6.0),
)
def test_partial_fan_matches_exact_geometry(rects, origin, heading, fov):
    scene = LidarScene(rects, [])
    assume(scene.signed_distance_m([origin])[0] > 1e-3)
    spec = LidarSpec(beams=31, range_m=10.0, fov_rad=fov)
    got = cast_one(scene, origin, heading, spec)
    assert_matches_reference(got, rects, [], origin, heading, spec)


def test_circle_is_exact_not_polygonised():
    scene = LidarScene([], [(5.0, 0.0, 1.0)])
    spec = LidarSpec(beams=720, range_m=10.0)
    got = cast_one(scene, (0.0, 0.0), 0.0, spec)
    a = spec.angles()
    centre_beam = int(np.argmin(np.abs(a)))
    assert got[centre_beam] == pytest.approx(4.0, abs=1e-12)
    # every beam within the tangent half-angle hits at the exact chord distance
    half = math.asin(1.0 / 5.0)
    inside = np.abs(a) < half - 1e-9
    expect = 5.0 * np.cos(a[inside]) - np.sqrt(1.0 - (5.0 * np.sin(a[inside])) ** 2)
    np.testing.assert_allclose(got[inside], expect, atol=1e-12)
    assert (got[np.abs(a) > half + 1e-9] == 10.0).all()


def test_no_hit_reads_exactly_range():
    scene = LidarScene([box(100, 100, 101, 101)], [(-50.0, 0.0, 1.0)])
    spec = LidarSpec(beams=64, range_m=8.0)
    got = cast_one(scene, (0.0, 0.0), 0.3, spec)
    assert (got == 8.0).all()


def test_empty_scene_and_far_away_caster_read_range():
    spec = LidarSpec(beams=16, range_m=5.0)
    assert (cast_one(LidarScene([], []), (0, 0), 0.0, spec) == 5.0).all()
    scene = LidarScene([box(0, 0, 1, 1)], [(3.0, 3.0, 0.5)], cell_m=0.5)
    assert (cast_one(scene, (1000.0, -1000.0), 0.0, spec) == 5.0).all()


def test_other_robots_are_seen_and_self_is_not():
    scene = LidarScene([], [])
    spec = LidarSpec(beams=4, range_m=8.0)  # beams at -pi, -pi/2, 0, pi/2
    bodies = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, -2.0]])
    ranges = scene.cast(
        bodies, np.zeros(3), spec, bodies, np.array([0.2, 0.2, 0.3]), np.arange(3), None
    )
    # robot 0 sees robot 1 ahead (beam 2) and robot 2 to its right (beam 1), never itself
    np.testing.assert_allclose(ranges[0], [8.0, 1.7, 2.8, 8.0], atol=1e-12)
    # robot 1 sees robot 0 behind it (beam 0)
    assert ranges[1][0] == pytest.approx(2.8, abs=1e-12)
    # without self-exclusion a caster reads its own body's surface
    own = scene.cast(bodies[:1], np.zeros(1), spec, bodies[:1], 0.2, np.array([-1]), None)
    np.testing.assert_allclose(own[0], 0.2, atol=1e-12)


def test_robot_inside_an_arena_polygon_with_a_hole_sees_its_walls():
    arena = box(-5, -5, 5, 5).difference(box(-4, -4, 4, 4))  # room walls, 1 m thick
    scene = LidarScene([arena], [])
    spec = LidarSpec(beams=4, range_m=10.0)
    np.testing.assert_allclose(cast_one(scene, (1.0, 0.0), 0.0, spec), [5, 4, 3, 4], atol=1e-12)


def test_noise_has_the_specified_std_on_hits_only():
    scene = LidarScene([box(-3, -3, 3, 3).difference(box(-2, -2, 2, 2))], [])
    spec = LidarSpec(beams=360, range_m=2.5, noise_m=0.02)
    clean = cast_one(scene, (0.0, 0.0), 0.0, spec)
    hit = clean < 2.5
    assert hit.any() and (~hit).any()  # corners are beyond range
    rng = np.random.default_rng(42)
    draws = np.stack([cast_one(scene, (0.0, 0.0), 0.0, spec, rng=rng) for _ in range(40)])
    err = draws[:, hit] - clean[hit]
    assert abs(err.std() - 0.02) < 0.002
    assert abs(err.mean()) < 0.002
    assert (draws[:, ~hit] == 2.5).all()
    assert (draws >= 0).all() and (draws <= 2.5).all()
    # the same seed gives the same scan
    again = cast_one(scene, (0.0, 0.0), 0.0, spec, rng=np.random.default_rng(42))
    np.testing.assert_array_equal(again, draws[0])


def test_many_casters_match_one_by_one_and_chunking_changes_nothing(monkeypatch):
    rng = np.random.default_rng(3)
    polys = [rotate(box(x, y, x + 1.5, y + 0.7), a) for x, y, a in rng.uniform(-9, 9, (12, 3))]
    circles = [tuple(c) for c in np.column_stack([rng.uniform(-9, 9, (6, 2)), np.full(6, 0.4)])]
    scene = LidarScene(polys, circles, cell_m=1.0)
    origins = rng.uniform(-10, 10, (40, 2))
    origins = origins[scene.signed_distance_m(origins) > 0.3]
    headings = rng.uniform(-math.pi, math.pi, len(origins))
    spec = LidarSpec(beams=180, range_m=6.0)
    me = np.arange(len(origins))
    together = scene.cast(origins, headings, spec, origins, 0.2, me, None)
    numpy_scene = LidarScene(polys, circles, cell_m=1.0, compiled=False)
    monkeypatch.setattr(lidar_mod, "_TRIPLES_PER_CHUNK", 997)  # the numpy narrow phase's
    chunked = numpy_scene.cast(origins, headings, spec, origins, 0.2, me, None)
    np.testing.assert_array_equal(together, chunked)
    for i in range(0, len(origins), 7):
        bodies = (np.delete(origins, i, axis=0), 0.2)
        alone = cast_one(scene, origins[i], headings[i], spec, bodies=bodies)
        np.testing.assert_allclose(together[i], alone, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(
    rects=st.lists(rect, min_size=1, max_size=4),
    walls=st.lists(wall, max_size=3),
    origins=st.lists(st.tuples(coord, coord), min_size=1, max_size=6),
    flags=st.lists(st.booleans(), min_size=6, max_size=6),
)
@example(  # found by hypothesis: the last origin is 3e-22 m outside a wall's end, hinted inside
    rects=[box(-0.5, 0.5, 0.5, 1.5)],
    walls=[
        LineString([(0.0, 0.0), (1.0, 0.0)]).buffer(0.25, cap_style="flat"),
        LineString([(0.0, 0.0), (1.0, 0.0)]).buffer(0.25, cap_style="flat"),
        LineString([(0.0, 0.0), (1.0, 1.0)]).buffer(0.25, cap_style="flat"),
    ],
    origins=[(0.0, 0.0), (0.0, 0.0), (-2.9108832638690684e-22, 0.0)],
    flags=[False, False, True, False, False, False],
)
def test_a_superset_of_the_origins_inside_changes_no_range(rects, walls, origins, flags):
    """`maybe_inside` only saves work: any superset of the truly inside origins (WorldSim
    passes its clearance test) gives the ranges `cast` finds by itself."""
    scene = LidarScene(rects + walls, [], cell_m=1.5)
    o = np.array(origins, dtype=float)
    h = np.linspace(-3.0, 3.0, len(o))
    spec = LidarSpec(beams=72, range_m=8.0)
    me = np.full(len(o), -1)
    truth = scene.inside(o)
    hint = truth | np.array(flags[: len(o)])
    plain = scene.cast(o, h, spec, np.empty((0, 2)), 0.2, me, None)
    hinted = scene.cast(o, h, spec, np.empty((0, 2)), 0.2, me, None, maybe_inside=hint)
    np.testing.assert_array_equal(plain, hinted)


def test_bad_geometry_is_rejected_with_the_field_named():
    with pytest.raises(ValueError, match=r"circles\[1\]"):
        LidarScene([], [(0, 0, 1), (0, 0, -1)])
    with pytest.raises(ValueError, match=r"polygons\[0\]"):
        LidarScene([Point(0, 0)], [])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="cell_m"):
        LidarScene([], [], cell_m=0.0)


def test_signed_distance_is_negative_inside():
    scene = LidarScene([box(0, 0, 2, 2)], [(5.0, 0.0, 1.0)])
    d = scene.signed_distance_m([[1.0, 1.0], [3.0, 1.0], [5.0, 0.0], [7.0, 0.0]])
    np.testing.assert_allclose(d, [-1.0, 1.0, -1.0, 1.0], atol=1e-12)


# -- the compiled narrow phase (sim_world/_lidar_kernel.c) ---------------------------------------

needs_kernel = pytest.mark.skipif(
    lidar_mod._KERNEL is None, reason="sim_world._lidar_kernel not built (no C compiler)"
)


@needs_kernel
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(
    rects=st.lists(rect, max_size=4),
    walls=st.lists(wall, max_size=3),
    circles=st.lists(circle, max_size=3),
    origins=st.lists(st.tuples(coord, coord), min_size=1, max_size=5),
    headings=st.lists(angle, min_size=5, max_size=5),
    beams=st.integers(1, 400),
    fov=st.sampled_from([2 * math.pi, math.radians(270), math.radians(90), 0.01]),
    range_m=st.floats(0.5, 12.0),
    radius=st.floats(0.05, 1.0),
    noise=st.sampled_from([0.0, 0.02]),
    cell_m=st.floats(0.5, 3.0),
)
def test_the_kernel_gives_the_numpy_ranges_bit_for_bit(
    rects, walls, circles, origins, headings, beams, fov, range_m, radius, noise, cell_m
):
    """Every range the same double as the numpy narrow phase's, origins inside obstacles, other
    robots' bodies, partial fans, one beam and the noise included. Not for a lidar on an
    obstacle's very surface, where the two culls' last-bit differences may let a beam pointing
    away read 0 in one of them (sim_world/_lidar_kernel.c)."""
    polygons = rects + walls
    spec = LidarSpec(beams=beams, range_m=range_m, fov_rad=fov, noise_m=noise)
    o = np.array(origins, dtype=float)
    bodies = [(x, y, radius) for x, y in origins]
    for x, y in o:  # off every surface, obstacles' and the other robots' bodies'
        assume(abs(LidarScene(polygons, circles).signed_distance_m([(x, y)])[0]) > 1e-6)
        assume(all(abs(math.dist((x, y), b[:2]) - radius) > 1e-6 for b in bodies))
    h = np.array(headings[: len(o)])
    me = np.arange(len(o))
    got = {}
    for compiled in (False, True):
        scene = LidarScene(polygons, circles, cell_m=cell_m, compiled=compiled)
        got[compiled] = scene.cast(o, h, spec, o, radius, me, np.random.default_rng(5))
    np.testing.assert_array_equal(got[True], got[False])


@needs_kernel
def test_the_kernel_rejects_buffers_of_the_wrong_size():
    """A size mismatch is a ValueError naming the argument, never a read past an array."""
    scene = LidarScene([box(0, 0, 1, 1)], [(3.0, 0.0, 0.5)])
    grid = scene._grids_for(8.0)[0]
    out = np.full(2 * 10, 8.0)
    args = [out, np.zeros(4), np.zeros(2), np.ones(2), np.zeros(2), np.ones(10), np.zeros(10)]
    args += [np.zeros(1, dtype=bool), scene.segments, grid.table, scene.circles]
    args += [scene._grids_for(8.0)[1].table, np.zeros((0, 2)), np.zeros(0), np.zeros(2, np.int64)]
    with pytest.raises(ValueError, match="inside"):
        lidar_mod._KERNEL.cast(
            *args, 2, 10, 8.0, 0.0, 0.6, 1e-12, 2, 2.0, 0.0, 0.0, 1, 1, 1, 0.0, 0.0, 1, 1, 1
        )


def test_asking_for_the_kernel_where_it_is_not_built_is_an_error(monkeypatch):
    monkeypatch.setattr(lidar_mod, "_KERNEL", None)
    with pytest.raises(ValueError, match="not built"):
        LidarScene([], [], compiled=True)
    assert not LidarScene([], []).compiled
