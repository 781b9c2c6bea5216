"""The world step's compiled parts give the numpy and GEOS code's doubles bit for bit: the
scene's signed distance (sim_world/_lidar_kernel.c) and the free step's move
(sim_world/_physics_kernel.c)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, box

import sim_world.lidar as lidar_mod
import sim_world.physics as physics_mod
from sim_world.lidar import LidarScene
from sim_world.physics import WorldSim
from swarm.kinematics import wheels_from_body
from swarm.params import LidarSpec, RobotParams
from tests.unit.test_lidar import circle, rect, wall

needs_scene_kernel = pytest.mark.skipif(
    lidar_mod._KERNEL is None, reason="sim_world._lidar_kernel not built (no C compiler)"
)
needs_step_kernel = pytest.mark.skipif(
    physics_mod._KERNEL is None, reason="sim_world._physics_kernel not built (no C compiler)"
)
PARAMS = RobotParams(lidar=LidarSpec(beams=72, range_m=8.0))


def _points_on_and_near(polygons, circles, rng: np.random.Generator) -> np.ndarray:
    """Vertices, points on edges and a hair off them, and points anywhere: the cases where
    the compiled sign must defer to GEOS, and the ones where it must not."""
    pts = [rng.uniform(-10.0, 10.0, size=(20, 2))]
    for poly in polygons:
        ring = np.asarray(poly.exterior.coords)
        t = rng.uniform(0.0, 1.0, size=(len(ring) - 1, 1))
        on_edge = ring[:-1] * (1.0 - t) + ring[1:] * t
        pts += [ring, on_edge, on_edge + rng.normal(0.0, 1e-10, on_edge.shape)]
        pts.append(on_edge + rng.normal(0.0, 1e-3, on_edge.shape))
    for cx, cy, r in circles:
        pts.append(np.array([[cx + r, cy], [cx, cy], [cx - r * (1 + 1e-12), cy]]))
    return np.vstack(pts)


@needs_scene_kernel
@settings(max_examples=150, deadline=None)
@given(
    rects=st.lists(rect, max_size=4),
    walls=st.lists(wall, max_size=3),
    circles=st.lists(circle, max_size=3),
    seed=st.integers(0, 2**32 - 1),
)
def test_the_signed_distance_is_geoss_bit_for_bit(rects, walls, circles, seed):
    """Overlapping obstacles (the union's boundary, not the polygons' edges), holes where
    they enclose one, discs, points on vertices and edges and 1e-10 m off them."""
    polygons = rects + walls
    pts = _points_on_and_near(polygons, circles, np.random.default_rng(seed))
    compiled = LidarScene(polygons, circles, compiled=True).signed_distance_m(pts)
    geos = LidarScene(polygons, circles, compiled=False).signed_distance_m(pts)
    assert compiled.tobytes() == geos.tobytes()  # -0.0 on a boundary included


@needs_scene_kernel
def test_the_compiled_sign_defers_to_geos_only_near_the_boundary():
    """A square with a hole and a disc: the sign is the kernel's own away from the boundary,
    GEOS's on it and a hair from it, and right in both."""
    ring = box(0, 0, 4, 4).difference(box(1, 1, 3, 3))
    scene = LidarScene([ring, box(5, 0, 6, 1)], [(8.0, 8.0, 1.0)], compiled=True)
    pts = np.array([[0.5, 2.0], [2.0, 2.0], [5.5, 0.5], [8.0, 8.0], [4.0, 2.0], [1.0, 2.0 + 1e-12]])
    out, unsure = np.empty(len(pts)), np.empty(len(pts), dtype=np.uint8)
    n = lidar_mod._KERNEL.signed_distance(
        out, unsure, pts, scene._boundary_segments, scene.circles, scene._sign_margin_m
    )
    assert unsure.tolist() == [0, 0, 0, 0, 1, 1] and n == 2
    d = scene.signed_distance_m(pts)
    np.testing.assert_allclose(d, [-0.5, 1.0, -0.5, -1.0, 0.0, 0.0], atol=1e-9)


@needs_scene_kernel
def test_the_signed_distance_kernel_rejects_buffers_of_the_wrong_size():
    scene = LidarScene([box(0, 0, 1, 1)], [], compiled=True)
    with pytest.raises(ValueError, match="unsure"):
        lidar_mod._KERNEL.signed_distance(
            np.empty(2), np.empty(1, np.uint8), np.zeros((2, 2)), scene._boundary_segments,
            scene.circles, 1e-9,
        )  # fmt: skip


def _world(poses, polygons, circles, compiled: bool) -> WorldSim:
    nrids = list(range(1, len(poses) + 1))
    return WorldSim(
        PARAMS, nrids, poses, polygons, circles, 0.1, np.random.default_rng(3), compiled=compiled
    )


ROOM = (
    [box(-4, -4, 4, 4).difference(box(-3.8, -3.8, 3.8, 3.8)), box(-1, -1, 1, 0.5)],
    [(2.0, 2.0, 0.5)],
    [[x, y] for x in (-3.0, -1.8, 1.8, 3.0) for y in (-3.0, -1.8, 1.5, 3.0)],
)
# no obstacle: every step the kernel declines is one in which bodies close in on one another
CROWD = ([], [], [[x, y] for x in (0.0, 0.5, 1.0, 1.5) for y in (0.0, 0.5, 1.0)])


@needs_step_kernel
@pytest.mark.parametrize("scene", [ROOM, CROWD], ids=["room", "crowd"])
@pytest.mark.parametrize("seed", [1, 2])
def test_a_swarm_steps_the_same_with_and_without_the_kernel(scene, seed):
    """A crowded room, and a crowd in the open, driven at random: free steps (the kernel's
    move) and steps in which bodies reach walls or one another (declined: numpy's search),
    every pose, scan, encoder count, remainder and contact episode the same double or
    integer."""
    rng = np.random.default_rng(seed)
    polygons, circles, xy = scene
    xy = np.array(xy, dtype=float)
    poses = np.column_stack([xy, rng.uniform(-math.pi, math.pi, len(xy))])
    sims = [_world(poses, polygons, circles, compiled) for compiled in (True, False)]
    free = []
    real_free_move = sims[0]._free_move
    sims[0]._free_move = lambda c0: free.append(ticks := real_free_move(c0)) or ticks
    for k in range(200):
        if k % 10 == 0:
            v, om = rng.uniform(-0.3, 0.6, len(xy)), rng.uniform(-1.5, 1.5, len(xy))
            w = np.column_stack(wheels_from_body(v, om, PARAMS.wheel_radius_m, PARAMS.half_axle_m))
            w[rng.uniform(size=len(xy)) < 0.2] = 0.0  # some stand still
            for sim in sims:
                sim.set_all_wheels(w)
        if k == 100:
            for sim in sims:
                sim.mark_dead(3)
        results = [sim.step() for sim in sims]
        a, b = sims
        assert a.poses.tobytes() == b.poses.tobytes()
        assert a.remainder.tobytes() == b.remainder.tobytes()
        np.testing.assert_array_equal(results[0].encoder_ticks, results[1].encoder_ticks)
        assert results[0].scans.tobytes() == results[1].scans.tobytes()
        assert results[0].new_collisions == results[1].new_collisions
    assert a.metrics == b.metrics and sum(a.collisions.values()) > 0
    n_free = sum(t is not None for t in free)
    assert 0 < n_free < len(free)  # both the kernel's move and numpy's search were taken


@needs_step_kernel
def test_the_kernel_declines_a_step_that_may_reach_something():
    """Near a wall (clearance within the arc) or closing on a body within 2 r, the move is
    numpy's search; standing still, or driving clear, it is the kernel's."""
    r = PARAMS.body_radius_m
    w_ahead = wheels_from_body(0.5, 0.0, PARAMS.wheel_radius_m, PARAMS.half_axle_m)
    near_wall = _world(np.array([[1.0 - r - 0.02, 0.0, 0.0]]), [box(1, -1, 2, 1)], [], True)
    near_wall.set_wheels(1, *w_ahead)
    assert near_wall._free_move(near_wall._clearance_now()) is None
    near_wall.set_wheels(1, 0.0, 0.0)
    assert near_wall._free_move(near_wall._clearance_now()) is not None
    pair = _world(np.array([[0.0, 0.0, 0.0], [2 * r + 0.03, 0.0, math.pi]]), [], [], True)
    pair.set_wheels(1, *w_ahead)
    before = pair.poses.copy()
    assert pair._free_move(pair._clearance_now()) is None
    np.testing.assert_array_equal(pair.poses, before)  # declined: nothing changed
    apart = _world(np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]), [], [], True)
    apart.set_wheels(1, *w_ahead)
    ticks = apart._free_move(apart._clearance_now())
    assert ticks is not None and (ticks[0] > 0).all() and (ticks[1] == 0).all()
    assert apart.poses[0, 0] == pytest.approx(0.05, abs=1e-12)


@needs_step_kernel
def test_the_step_kernel_rejects_buffers_of_the_wrong_size():
    z = np.zeros
    with pytest.raises(ValueError, match="c0"):
        physics_mod._KERNEL.free_move(
            z((2, 3)), z((2, 2)), z(2, bool), z(1), z((2, 2)), z((2, 3)), z((2, 2), np.int64),
            z((2, 2)), z((2, 2)), 0.05, 0.15, 0.1, 0.2, 1000.0,
        )  # fmt: skip


def test_asking_for_the_step_kernel_where_it_is_not_built_is_an_error(monkeypatch):
    monkeypatch.setattr(physics_mod, "_KERNEL", None)
    with pytest.raises(ValueError, match="not built"):
        WorldSim(PARAMS, [1], [[0.0, 0.0, 0.0]], [], [], 0.1, np.random.default_rng(0), True)
    assert not WorldSim(PARAMS, [1], [[0, 0, 0]], [], [], 0.1, np.random.default_rng(0)).compiled


def test_a_scene_with_only_discs_or_nothing_has_no_boundary_segments():
    assert LidarScene([], [(0.0, 0.0, 1.0)])._boundary_segments.shape == (0, 4)
    d = LidarScene([], []).signed_distance_m([[0.0, 0.0]])
    assert d.tolist() == [math.inf]
    holed = LidarScene([Point(0, 0).buffer(2.0).difference(Point(0, 0).buffer(1.0))], [])
    assert shapely.get_num_geometries(holed._boundary) == 2  # outer ring and the hole's
