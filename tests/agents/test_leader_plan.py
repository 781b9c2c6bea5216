"""The leader commands first and plans after (agents.brain: `act`, then `plan`)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from agents.brain import RobotBrain
from swarm.formation import library_shape
from swarm.kinematics import Pose2D
from swarm.messages import PoseMsg, SensorsMsg
from swarm.params import LidarSpec, Mission, RobotParams, RobotStart

LIDAR = LidarSpec(beams=360, range_m=8.0)
STARTS = {1: (0.0, 0.0), 2: (-1.3, 0.0)}


def _brain() -> RobotBrain:
    starts = tuple(RobotStart(n, x, y, 0.0) for n, (x, y) in STARTS.items())
    mission = Mission(
        "plan", "default", 0.1, RobotParams(lidar=LIDAR), library_shape("column", 2, 1.3),
        "column", 1.3, starts, (50.0, 0.0),
    )  # fmt: skip
    return RobotBrain(mission, 1, Pose2D(0.0, 0.0, 0.0))


def _tick(tick: int, ranges: np.ndarray) -> tuple[SensorsMsg, dict[int, PoseMsg]]:
    peer = PoseMsg(2, tick, 0.1 * tick, -1.3, 0.0, 0.0, 0.0, 0.0, "follower", 1, 1, 0.0)
    return SensorsMsg(1, tick, 0.1 * tick, 0, 0, ranges.astype(np.float32), 0, 0), {2: peer}


def test_first_tick_of_a_leadership_plans_before_commanding():
    brain = _brain()
    sensors, peers = _tick(1, np.full(360, 8.0))
    out = brain.act(sensors, peers, {1, 2})
    assert out.formation is not None and out.formation.leader == 1 and out.formation.epoch == 1
    assert any(kind == "leader" for kind, _ in out.events)
    assert brain.plan() == (None, [])  # nothing left to plan for this tick


def test_later_ticks_plan_after_the_command_and_steer_the_next_one():
    brain = _brain()
    brain.step(*_tick(1, np.full(360, 8.0)), {1, 2})
    # A wall across the way ahead appears: this tick's command still drives by the open-way
    # plan; the plan made after it sees the wall, and the next command obeys that plan.
    ang = LIDAR.angles()
    with np.errstate(divide="ignore"):
        wall = np.where(np.cos(ang) > 0.05, 2.0 / np.cos(ang), np.inf)
    ranges = np.minimum(wall, 8.0)
    out = brain.act(*_tick(2, ranges), {1, 2})
    assert out.formation is None
    assert out.wheels[0] > 0 and out.wheels[1] > 0  # driving on: the old plan
    formation, _ = brain.plan()
    assert formation is not None and formation.stopped and formation.sigma == -1  # blocked
    nxt = brain.act(*_tick(3, ranges), {1, 2})
    assert nxt.wheels == (0.0, 0.0)


def test_step_is_act_then_plan():
    a, b = _brain(), _brain()
    for tick in (1, 2, 3):
        sensors, peers = _tick(tick, np.full(360, 8.0))
        whole = a.step(sensors, peers, {1, 2})
        part = b.act(sensors, peers, {1, 2})
        formation, events = b.plan()
        assert whole.wheels == part.wheels
        assert whole.formation == (formation or part.formation)
        assert whole.events == part.events + tuple(events)


def test_who_hears_whose_pose():
    from swarm.messages import FormationMsg

    col = library_shape("column", 4, 1.3)
    starts = tuple(RobotStart(n, -1.3 * (n - 1), 0.0, 0.0) for n in (1, 2, 3, 4))
    mission = Mission(
        "heard", "default", 0.1, RobotParams(lidar=LIDAR), col, "column", 1.3, starts, (50.0, 0.0)
    )
    brains = {s.nrid: RobotBrain(mission, s.nrid, Pose2D(s.x, s.y, 0.0)) for s in starts}
    # before any formation state: the mission's formation, rooted at robot 1
    assert brains[1].heard_poses() is None  # the leader hears everybody
    assert brains[4].heard_poses() == {1, 2, 3}  # its chain to the root
    assert brains[2].heard_poses() == {1}
    brains[2].next_in_line = True
    assert brains[2].heard_poses() is None
    # in a triangle every follower tracks robot 1; the nominal column still counts
    tri = library_shape("triangle", 4, 1.3)
    f = FormationMsg(
        epoch=1, leader=1, sigma=2, rho=0.5, d_max=2.0, scale=1.0, matrix=tri, shape="triangle",
        nominal=col, nominal_shape="column", spacing=1.3, waypoint=None, goal=(50.0, 0.0),
        route=(), route_index=0, reason="test", t=0.0, stopped=False,
    )  # fmt: skip
    brains[3].offer_formation(f)
    assert brains[3].heard_poses() == {1, 2}


def _encoder_stream(steps: list[tuple[int, int]]) -> list[SensorsMsg]:
    """Sensors of consecutive ticks with these (left, right) ticks, and the running counts."""
    ranges = np.full(360, 8.0, dtype=np.float32)
    counts = np.cumsum(np.array(steps, dtype=np.int64), axis=0)
    return [
        SensorsMsg(1, k, 0.1 * k, left, right, ranges, int(c[0]), int(c[1]))
        for k, ((left, right), c) in enumerate(zip(steps, counts, strict=True), start=1)
    ]


def test_sensors_lost_on_the_way_still_count_in_the_odometry():
    """Sensors travel best-effort: a stalled link drops some. The next one's running counts
    carry the wheels' travel through the gap (found under the hostile flood: a follower lost
    nine messages and ended 0.32 m off its slot, believing itself there)."""
    turning = [(130 + k % 3, 120 - k % 2) for k in range(12)]
    sensors = _encoder_stream(turning)
    every, holed = _brain(), _brain()
    for s in sensors:
        every.advance(s)
    for s in sensors[:2] + sensors[11:]:  # nine lost
        holed.advance(s)
    gap = math.hypot(every.pose.x - holed.pose.x, every.pose.y - holed.pose.y)
    travel = math.hypot(every.pose.x, every.pose.y)
    assert travel > 0.4
    assert gap < 0.01 * travel  # one chord through the gap instead of nine steps' arcs
    assert abs(every.pose.theta - holed.pose.theta) < 1e-9  # the heading is exact
    blind = _brain()  # what the lost ones cost before: their ticks
    for s in sensors[:2] + sensors[11:]:
        blind.advance(replace(s, count_left=0, count_right=0))
    assert math.hypot(every.pose.x - blind.pose.x, every.pose.y - blind.pose.y) > 0.3


def test_running_counts_beyond_what_the_wheels_can_turn_are_not_believed():
    """A world resumed from a checkpoint older than the counts restarts them from zero."""
    sensors = _encoder_stream([(130, 130)] * 4)
    brain = _brain()
    brain.advance(sensors[0])
    brain.advance(replace(sensors[3], count_left=10**7, count_right=-(10**7)))
    one = _brain()
    one.advance(sensors[0])
    one.advance(sensors[1])  # the same ticks, counted as one step
    assert brain.pose == one.pose


def test_skipped_sensors_still_count_in_the_odometry():
    """A realtime robot acts on the newest sensors only; the steps of those it skipped must
    still move its dead reckoning (each message holds one step's encoder ticks)."""
    sensors = _encoder_stream([(130, 128), (131, 127), (130, 130)])
    every, newest = _brain(), _brain()
    for s in sensors:
        every.advance(s)
    for s in sensors[:-1]:
        newest.advance(s)
    newest.act(sensors[-1], {}, {1, 2})
    assert newest.pose == every.pose
    assert newest.pose.x > 0.1  # three steps of ~0.04 m, not one
    assert newest.t == sensors[-1].t
