"""Paper §3.2.2: a follower that cannot see its leader tracks a visible robot up its chain."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.brain import RobotBrain
from swarm.formation import library_shape
from swarm.kinematics import Pose2D
from swarm.messages import PoseMsg, SensorsMsg
from swarm.params import LidarSpec, Mission, RobotParams, RobotStart

LIDAR = LidarSpec(beams=360, range_m=8.0)
# Robot 3 follows 2, which follows 1 (a column). 2 is straight ahead of 3; 1 is ahead-left.
POSES = {1: (-1.3, 1.3), 2: (-1.3, 0.0), 3: (-2.6, 0.0)}


def _mission(sensing_range_m: float | None, poses: dict) -> Mission:
    starts = tuple(RobotStart(n, x, y, 0.0) for n, (x, y) in poses.items())
    return Mission(
        "sight", "default", 0.1, RobotParams(lidar=LIDAR, sensing_range_m=sensing_range_m),
        library_shape("column", 3, 1.3), "column", 1.3, starts, (50.0, 0.0),
    )  # fmt: skip


def _tracked(
    ranges: np.ndarray, sensing_range_m: float | None = None, poses: dict = POSES
) -> tuple[int, float]:
    brain = RobotBrain(_mission(sensing_range_m, poses), 3, Pose2D(*poses[3], 0.0))
    peers = {
        n: PoseMsg(n, 5, 0.1, x, y, 0.0, 0.0, 0.0, "leader" if n == 1 else "follower",
                   0 if n == 1 else n - 1, 1, 0.0)
        for n, (x, y) in poses.items() if n != 3
    }  # fmt: skip
    out = brain.step(SensorsMsg(3, 1, 0.1, 0, 0, ranges.astype(np.float32), 0, 0), peers, {1, 2, 3})
    return out.pose.leader, brain.error


def _beam(bearing: float) -> int:
    return int(np.argmin(np.abs(LIDAR.angles() - bearing)))


def test_follower_tracks_its_designated_leader_when_it_sees_it():
    ranges = np.full(360, 8.0)
    ranges[_beam(0.0)] = 1.3 - 0.2  # robot 2's body, where it should be
    assert _tracked(ranges)[0] == 2


def test_hidden_leader_is_replaced_by_a_visible_one_up_the_chain():
    ranges = np.full(360, 8.0)
    ranges[_beam(0.0)] = 0.5  # something between robot 3 and robot 2
    leader, error = _tracked(ranges)
    assert leader == 1
    # The offset comes from the slots: robot 3's slot is 2.6 m straight behind robot 1, so the
    # target is (-3.9, 1.3) and robot 3 at (-2.6, 0) is that far from it.
    assert error == pytest.approx(math.hypot(1.3, 1.3), abs=1e-6)


def test_leader_out_of_sensing_range_is_replaced_by_one_in_range():
    far = {1: (-1.3, 1.3), 2: (2.0, 0.0), 3: (-2.6, 0.0)}  # 2 is 4.6 m away, 1 is 1.84 m
    ranges = np.full(360, 8.0)
    assert _tracked(ranges, sensing_range_m=3.0, poses=far)[0] == 1
    assert _tracked(ranges, sensing_range_m=5.0, poses=far)[0] == 2  # both in range
    assert _tracked(ranges, sensing_range_m=1.0, poses=far)[0] == 2  # none: keep designated
