"""WorldSim: exact integration, stop at contact, contact episodes, encoders, checkpoints."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import box

from sim_world.physics import WorldSim, pack_floats, unpack_floats
from swarm.kinematics import unicycle_step, wheels_from_body
from swarm.params import LidarSpec, RobotParams

PARAMS = RobotParams(lidar=LidarSpec(beams=72, range_m=8.0))
R_BODY = PARAMS.body_radius_m
DT = 0.1


def make_sim(poses, polygons=(), circles=(), seed=0, params=PARAMS) -> WorldSim:
    poses = np.asarray(poses, dtype=float)
    nrids = list(range(1, len(poses) + 1))
    return WorldSim(
        params, nrids, poses, list(polygons), list(circles), DT, np.random.default_rng(seed)
    )


def wheels(v: float, omega: float) -> tuple[float, float]:
    wl, wr = wheels_from_body(v, omega, PARAMS.wheel_radius_m, PARAMS.half_axle_m)
    return float(wl), float(wr)


def clearance(sim: WorldSim) -> np.ndarray:
    return sim.scene.signed_distance_m(sim.poses[:, :2]) - R_BODY


def test_free_drive_matches_the_exact_unicycle_arc():
    sim = make_sim([[0.0, 0.0, 0.3], [5.0, 5.0, -1.0]])
    sim.set_wheels(1, *wheels(0.5, 0.0))
    sim.set_wheels(2, *wheels(0.4, 0.7))
    x, y, th = np.array([0.0, 5.0]), np.array([0.0, 5.0]), np.array([0.3, -1.0])
    for _ in range(30):
        res = sim.step()
        x, y, th = unicycle_step(x, y, th, np.array([0.5, 0.4]), np.array([0.0, 0.7]), DT)
    np.testing.assert_allclose(sim.poses, np.column_stack([x, y, th]), atol=1e-12)
    assert res.tick == 30 and res.t == pytest.approx(3.0)
    assert sim.collisions == {"robot_obstacle": 0, "robot_robot": 0}


def test_wheel_commands_are_clamped_and_validated():
    sim = make_sim([[0.0, 0.0, 0.0]])
    sim.set_wheels(1, 1e3, -1e3)
    np.testing.assert_allclose(sim.wheel[0], [PARAMS.wheel_speed_max, -PARAMS.wheel_speed_max])
    with pytest.raises(ValueError, match="nRID 1"):
        sim.set_wheels(1, math.nan, 0.0)
    with pytest.raises(KeyError, match="nRID 9"):
        sim.set_wheels(9, 0.0, 0.0)
    with pytest.raises(ValueError, match="wheels"):
        sim.set_all_wheels(np.zeros((2, 2)))


def test_driving_into_a_wall_stops_at_contact_and_counts_episodes():
    wall = box(2.0, -5.0, 2.2, 5.0)
    sim = make_sim([[0.0, 0.0, 0.0]], polygons=[wall])
    sim.set_wheels(1, *wheels(0.7, 0.0))
    episodes = []
    for _ in range(60):  # reaches the wall after ~26 steps, then keeps pushing
        episodes += sim.step().new_collisions
        assert clearance(sim)[0] >= -1e-9
    assert sim.poses[0, 0] == pytest.approx(2.0 - R_BODY, abs=1e-9)
    assert episodes == [("robot_obstacle", 1, 0)]
    assert sim.collisions["robot_obstacle"] == 1
    # a push against the wall moves nothing and counts no wheel travel
    assert (sim.step().encoder_ticks == 0).all()

    sim.set_wheels(1, *wheels(-0.5, 0.0))  # back off
    for _ in range(5):
        assert sim.step().new_collisions == []
    sim.set_wheels(1, *wheels(0.7, 0.0))  # hit again: a second episode
    for _ in range(10):
        episodes += sim.step().new_collisions
        assert clearance(sim)[0] >= -1e-9
    assert episodes == [("robot_obstacle", 1, 0)] * 2
    assert sim.collisions["robot_obstacle"] == 2
    assert sim.metrics["min_clearance"] == pytest.approx(0.0, abs=1e-9)


@settings(max_examples=25, deadline=None)
@given(
    heading=st.floats(-1.2, 1.2),
    v=st.floats(0.1, 0.7),
    omega=st.floats(-1.0, 1.0),
)
def test_bodies_never_penetrate_obstacles(heading, v, omega):
    obstacles = [box(1.5, -3.0, 2.5, 3.0)]
    sim = make_sim([[0.0, 0.0, heading]], polygons=obstacles, circles=[(1.0, 1.2, 0.3)])
    sim.set_wheels(1, *wheels(v, omega))
    for _ in range(40):
        sim.step()
        assert clearance(sim)[0] >= -1e-6


def test_a_random_swarm_never_penetrates_anything():
    rng = np.random.default_rng(11)
    room = box(-6, -6, 6, 6).difference(box(-5.8, -5.8, 5.8, 5.8))
    polygons = [room, box(-1, -1, 1, 0.5), box(2, 2, 3, 4)]
    circles = [(-3.0, 3.0, 0.6), (3.0, -3.0, 0.4)]
    xy = np.array([[x, y] for x in (-4.5, -2.5, 2.5, 4.5) for y in (-4.5, -2.0, 1.5, 4.5)])
    poses = np.column_stack([xy, rng.uniform(-math.pi, math.pi, len(xy))])
    sim = make_sim(poses, polygons, circles)
    assert clearance(sim).min() > 0.1
    for k in range(150):
        if k % 15 == 0:
            v, om = rng.uniform(-0.3, 0.7, len(xy)), rng.uniform(-1, 1, len(xy))
            sim.set_all_wheels(np.column_stack(wheels_from_body(v, om, 0.05, 0.15)))
        sim.step()
        assert clearance(sim).min() >= -1e-6
    assert sim.metrics["min_clearance"] >= -1e-6
    assert sim.metrics["min_separation"] >= 2 * R_BODY - 1e-6
    assert sim.collisions["robot_obstacle"] > 0 and sim.collisions["robot_robot"] > 0


def test_head_on_robots_stop_at_contact_and_count_once():
    sim = make_sim([[0.0, 0.0, 0.0], [2.0, 0.0, math.pi]])
    sim.set_wheels(1, *wheels(0.5, 0.0))
    sim.set_wheels(2, *wheels(0.5, 0.0))
    events = []
    for _ in range(40):
        events += sim.step().new_collisions
        d = math.dist(sim.poses[0, :2], sim.poses[1, :2])
        assert d >= 2 * R_BODY - 1e-9
    assert d == pytest.approx(2 * R_BODY, abs=1e-9)
    assert sim.poses[0, 0] == pytest.approx(1.0 - R_BODY, abs=1e-9)  # both moved to contact
    assert events == [("robot_robot", 1, 2)]
    assert sim.collisions == {"robot_obstacle": 0, "robot_robot": 1}
    assert sim.metrics["min_separation"] == pytest.approx(2 * R_BODY, abs=1e-9)  # centres


def test_dead_robot_stays_a_body_that_blocks_and_is_seen():
    sim = make_sim([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    sim.mark_dead(2)
    sim.set_wheels(2, 10.0, 10.0)  # ignored: the dead do not move
    sim.set_wheels(1, *wheels(0.7, 0.0))
    beam_ahead = int(np.argmin(np.abs(PARAMS.lidar.angles())))
    first = sim.step()
    ahead = 3.0 - R_BODY - sim.poses[0, 0]
    assert first.scans[0, beam_ahead] == pytest.approx(ahead, abs=1e-9)
    for _ in range(60):
        sim.step()
    np.testing.assert_array_equal(sim.poses[1], [3.0, 0.0, 0.0])
    assert sim.poses[0, 0] == pytest.approx(3.0 - 2 * R_BODY, abs=1e-9)
    assert sim.collisions["robot_robot"] == 1
    assert not sim.alive[1]


def test_encoder_remainder_carries_so_only_quantisation_remains():
    z = PARAMS.encoder_lines
    rate_ticks = 0.3737  # ticks per step, not a whole number
    w = rate_ticks * 2 * math.pi / (z * DT)
    sim = make_sim([[0.0, 0.0, 0.0]])
    sim.set_wheels(1, w, -0.5 * w)  # a slow circle in open space
    total = np.zeros(2, dtype=np.int64)
    for _ in range(1000):
        step = sim.step()
        total += step.encoder_ticks[0]
        np.testing.assert_array_equal(step.encoder_counts[0], total)  # the running counts
    rotation = np.array([w, -0.5 * w]) * DT * 1000
    np.testing.assert_array_equal(total, np.floor(rotation * z / (2 * math.pi)))


@pytest.mark.parametrize("packed", [False, True])
def test_checkpoint_round_trip_gives_identical_steps(packed):
    """Plain lists and the world checkpoint's packed floats alike resume bit for bit."""
    params = RobotParams(lidar=LidarSpec(beams=90, range_m=6.0, noise_m=0.01))
    polygons, circles = [box(3, -1, 4, 1)], [(0.0, 3.0, 0.5)]
    sim = make_sim(
        [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [-1.0, 0.0, 3.0]], polygons, circles, 5, params
    )
    cmd = np.array([wheels(0.6, 0.1), wheels(0.3, -0.5), wheels(0.7, 0.0)])
    sim.set_all_wheels(cmd)
    for _ in range(20):
        sim.step()
    sim.mark_dead(3)
    text = json.dumps(sim.state_dict(packed=packed))  # plain JSON types
    assert isinstance(json.loads(text)["poses"], str if packed else list)
    twin = WorldSim.from_state_dict(json.loads(text), params, polygons, circles)
    for _ in range(30):
        a, b = sim.step(), twin.step()
        assert (a.tick, a.t, a.new_collisions) == (b.tick, b.t, b.new_collisions)
        np.testing.assert_array_equal(a.encoder_ticks, b.encoder_ticks)
        np.testing.assert_array_equal(a.encoder_counts, b.encoder_counts)
        np.testing.assert_array_equal(a.scans, b.scans)
    np.testing.assert_array_equal(sim.poses, twin.poses)
    assert sim.metrics == twin.metrics
    assert sim.collisions["robot_obstacle"] >= 1  # the run did reach the box


def test_checkpoint_schema_is_checked():
    state = make_sim([[0.0, 0.0, 0.0]]).state_dict()
    state["schema"] = 99
    with pytest.raises(ValueError, match="schema"):
        WorldSim.from_state_dict(state, PARAMS, [], [])


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.floats(allow_nan=False, allow_infinity=True) | st.sampled_from([-0.0, 5e-324]),
        max_size=40,
    )
)
def test_packed_floats_come_back_bit_for_bit(values):
    a = np.array(values, dtype=float)
    back = unpack_floats(pack_floats(a))
    assert back.tobytes() == a.tobytes() and back.flags.writeable
    np.testing.assert_array_equal(unpack_floats(a.tolist()), a)  # lists as they are
