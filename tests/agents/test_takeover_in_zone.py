"""A robot that takes over inside a narrow zone keeps the reduced formation and knows which
way the zone is crossed (agents.brain.RobotBrain._inherited): the restore rule counts a robot
past the zone along the path or along the zone's direction (swarm.strategy.decide), so a
successor without it kept the reduced formation after a turn of the route until the robots
were past the zone end along the new heading too."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.brain import RobotBrain
from swarm.formation import library_shape
from swarm.kinematics import Pose2D
from swarm.messages import FormationMsg, PoseMsg, SensorsMsg
from swarm.params import LidarSpec, Mission, RobotParams, RobotStart
from swarm.strategy import ISOMORPHIC

pytestmark = pytest.mark.timeout(30)

TRIANGLE = library_shape("triangle", 3, 1.3)
ROUTE = ((20.0, 0.0), (20.0, 20.0))  # east through the zone, then north
GOAL = (0.0, 20.0)


def _mission() -> Mission:
    starts = tuple(RobotStart(n, 10.0 - 1.3 * (n - 1), 0.0, 0.0) for n in (1, 2, 3))
    return Mission(
        "takeover", "default", 0.1, RobotParams(lidar=LidarSpec(beams=360, range_m=8.0)),
        TRIANGLE, "triangle", 1.3, starts, GOAL, route=ROUTE,
    )  # fmt: skip


def _shrunk_state(route_index: int) -> FormationMsg:
    """Robot 1's state inside the zone: the triangle at 70 %, the passage ahead at (12, 0)."""
    small = library_shape("triangle", 3, 0.91)
    return FormationMsg(
        epoch=1, leader=1, sigma=ISOMORPHIC, rho=0.8, d_max=2.0, scale=0.7, matrix=small,
        shape="triangle", nominal=TRIANGLE, nominal_shape="triangle", spacing=1.3,
        waypoint=(12.0, 0.0), goal=GOAL, route=ROUTE, route_index=route_index,
        reason="narrow", t=4.0, stopped=False,
    )  # fmt: skip


def _sensors(tick: int) -> SensorsMsg:
    return SensorsMsg(2, tick, 0.1 * tick, 0, 0, np.full(360, 8.0, dtype=np.float32), 0, 0)


@pytest.mark.parametrize(("route_index", "target"), [(0, (20.0, 0.0)), (1, (20.0, 20.0))])
def test_a_successor_inside_a_zone_crosses_it_toward_the_route_target(
    route_index: int, target: tuple[float, float]
):
    here = Pose2D(8.7, 0.0, 0.0)
    brain = RobotBrain(_mission(), 2, here)
    assert brain.offer_formation(_shrunk_state(route_index))
    robot3 = PoseMsg(3, 40, 4.0, 7.4, 0.0, 0.0, 0.0, 0.0, "follower", 2, 1, 0.0)
    out = brain.step(_sensors(41), {3: robot3}, {2, 3}, {3: 0.0})  # robot 1 is gone
    assert out.pose.role == "leader" and out.formation is not None
    assert out.formation.epoch == 2 and out.formation.sigma == ISOMORPHIC  # still reduced
    mode = brain.mode
    assert mode is not None and mode.zone_end is not None
    assert mode.zone_dir == pytest.approx(math.atan2(target[1] - here.y, target[0] - here.x))
