"""The leader's first scan, before any teammate's pose is heard (agents.brain._plan_lead):
teammates it has not heard yet are taken at their mission start, so robots abreast of it are
not a field of posts. The scan is a real lidar cast of the teammates' bodies."""

from __future__ import annotations

import numpy as np
import pytest

from agents.brain import RobotBrain
from sim_world.lidar import LidarScene
from swarm.formation import formation_width, library_shape
from swarm.kinematics import Pose2D
from swarm.messages import PoseMsg, SensorsMsg
from swarm.params import LidarSpec, Mission, RobotParams, RobotStart
from swarm.perception import measure_passage
from swarm.strategy import KEEP, SCATTER

pytestmark = pytest.mark.timeout(30)

PARAMS = RobotParams(lidar=LidarSpec(beams=360, range_m=8.0))
# four abreast, the leader second from the right: teammates left and right of it
STARTS = (
    RobotStart(1, 0.0, 0.0, 0.0),
    RobotStart(2, 0.0, 1.4, 0.0),
    RobotStart(3, 0.0, -1.4, 0.0),
    RobotStart(4, 0.0, 2.8, 0.0),
)


def _mission() -> Mission:
    line = library_shape("line", 4, 1.4)
    return Mission("abreast", "default", 0.1, PARAMS, line, "line", 1.4, STARTS, (30.0, 0.0))


def _leader_scan() -> np.ndarray:
    """What the leader's lidar reads at the start: nothing but its teammates' bodies."""
    bodies = np.array([[s.x, s.y] for s in STARTS])
    return LidarScene([], []).cast(
        [[0.0, 0.0]], [0.0], PARAMS.lidar, bodies, PARAMS.body_radius_m, [0], None
    )[0]


def test_premise_teammates_abreast_read_as_posts_when_not_ignored():
    ranges = _leader_scan()
    assert (ranges < PARAMS.lidar.range_m).sum() > 10  # the teammates are in sight
    d_r = PARAMS.theoretical_width_m
    report = measure_passage(
        Pose2D(0.0, 0.0, 0.0),
        ranges,
        PARAMS.lidar,
        heading_rad=0.0,
        look_ahead_m=PARAMS.lidar.range_m,
        robot_width_m=d_r,
        formation_width_m=formation_width(_mission().formation, d_r),
    )
    assert report.scattered


def test_first_plan_ignores_teammates_not_heard_yet():
    brain = RobotBrain(_mission(), 1, Pose2D(0.0, 0.0, 0.0))
    sensors = SensorsMsg(1, 1, 0.1, 0, 0, _leader_scan().astype(np.float32), 0, 0)
    out = brain.act(sensors, {}, {1, 2, 3, 4})  # tokens up, no pose heard yet
    assert out.formation is not None and out.formation.leader == 1
    assert out.formation.sigma == KEEP != SCATTER, out.formation.reason


def test_a_heard_teammate_is_ignored_where_it_is_not_where_it_started():
    """The start stands in only until a pose is heard: robots 2 and 3, heard 3 m ahead, are
    ignored there, and posts standing where they started are seen (a field: sigma 3)."""
    brain = RobotBrain(_mission(), 1, Pose2D(0.0, 0.0, 0.0))
    posts = [(0.0, 1.4, 0.15), (0.0, -1.4, 0.15)]
    bodies = np.array([[0.0, 0.0], [3.0, 1.4], [3.0, -1.4], [0.0, 2.8]])
    ranges = LidarScene([], posts).cast(
        [[0.0, 0.0]], [0.0], PARAMS.lidar, bodies, PARAMS.body_radius_m, [0], None
    )[0]
    heard = {
        n: PoseMsg(n, 1, 0.1, 3.0, y, 0.0, 0.0, 0.0, "follower", 1, 1, 0.0)
        for n, y in ((2, 1.4), (3, -1.4))
    }
    sensors = SensorsMsg(1, 1, 0.1, 0, 0, ranges.astype(np.float32), 0, 0)
    out = brain.act(sensors, heard, {1, 2, 3, 4})
    assert out.formation is not None and out.formation.sigma == SCATTER, out.formation.reason
