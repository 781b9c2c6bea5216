"""A scan that decides nothing (swarm.perception: small hits at the lidar's fringe) keeps the
leader's mode, carries a reduced mode's zone on to those hits, and never holds a stop
(agents.brain.RobotBrain._plan_lead). The leader's scans are replaced here by crafted
reports, so the rule is tested apart from the geometry that produces them."""

from __future__ import annotations

import math

import numpy as np
import pytest

import agents.brain as brain_module
from agents.brain import RobotBrain
from swarm.formation import library_shape
from swarm.kinematics import Pose2D
from swarm.messages import PoseMsg, SensorsMsg
from swarm.params import LidarSpec, Mission, RobotParams, RobotStart
from swarm.perception import PassageReport
from swarm.strategy import BLOCKED, KEEP

pytestmark = pytest.mark.timeout(30)

TRIANGLE = library_shape("triangle", 3, 1.3)
STARTS = (
    RobotStart(1, 0.0, 0.0, 0.0),
    RobotStart(2, -1.0, 0.8, 0.0),
    RobotStart(3, -1.0, -0.8, 0.0),
)


def _report(d_max: float, waypoint=None, **kw) -> PassageReport:
    wp = None if waypoint is None else np.array(waypoint, dtype=float)
    base = dict(passage=None, passages=(), clusters=(), scattered=False, blocked=False)
    return PassageReport(d_max=d_max, waypoint=wp, **(base | kw))


NARROW = _report(2.6, (2.0, 0.0))  # 2 m ahead, narrower than the triangle (2.84 m)
OPEN = _report(math.inf)
FRINGE = _report(math.inf, undecided=True, far_end=np.array([7.5, 0.0]))
WALL = _report(0.0, blocked=True)


def _leader(monkeypatch, reports: list[PassageReport]) -> tuple[RobotBrain, list]:
    """Robot 1 leading robots 2 and 3 to (30, 0); its next scans are `reports`, in order."""
    mission = Mission(
        "undecided", "default", 0.1, RobotParams(lidar=LidarSpec(beams=360, range_m=8.0)),
        TRIANGLE, "triangle", 1.3, STARTS, (30.0, 0.0),
    )  # fmt: skip
    queue = list(reports)
    monkeypatch.setattr(brain_module, "measure_passage", lambda *a, **k: queue.pop(0))
    return RobotBrain(mission, 1, Pose2D(0.0, 0.0, 0.0)), queue


def _tick(brain: RobotBrain, tick: int, followers_x: float) -> None:
    peers = {
        n: PoseMsg(n, tick, 0.1 * tick, followers_x, y, 0.0, 0.0, 0.0, "follower", 1, 1, 0.0)
        for n, y in ((2, 0.8), (3, -0.8))
    }
    ranges = np.full(360, 8.0, dtype=np.float32)
    brain.step(
        SensorsMsg(1, tick, 0.1 * tick, 0, 0, ranges, 0, 0), peers, {1, 2, 3}, {2: 0.0, 3: 0.0}
    )


def test_a_reduced_mode_is_kept_and_its_zone_goes_on_to_the_fringe(monkeypatch):
    brain, _ = _leader(monkeypatch, [NARROW, NARROW, FRINGE, FRINGE])
    _tick(brain, 1, -1.0)
    _tick(brain, 2, -1.0)
    reduced = brain.mode.applied
    assert reduced.sigma != KEEP and brain.mode.zone_end == pytest.approx((2.0, 0.0))
    # Everyone is past the zone's old end: an open scan would restore the shape now.
    brain.pose = Pose2D(4.5, 0.0, 0.0)
    _tick(brain, 3, 4.0)
    _tick(brain, 4, 4.0)
    assert brain.mode.applied.sigma == reduced.sigma
    assert brain.mode.applied.scale == pytest.approx(reduced.scale)
    assert brain.mode.zone_end == pytest.approx((7.5, 0.0))


def test_without_the_fringe_the_same_followers_restore_the_shape(monkeypatch):
    """The premise of the test above."""
    brain, _ = _leader(monkeypatch, [NARROW, NARROW, OPEN, OPEN])
    _tick(brain, 1, -1.0)
    _tick(brain, 2, -1.0)
    assert brain.mode.applied.sigma != KEEP
    brain.pose = Pose2D(4.5, 0.0, 0.0)
    _tick(brain, 3, 4.0)
    _tick(brain, 4, 4.0)
    assert brain.mode.applied.sigma == KEEP


def test_a_stop_is_never_held_by_an_undecided_scan(monkeypatch):
    """Stopped, the leader would keep those hits at the fringe for good."""
    brain, _ = _leader(monkeypatch, [WALL, WALL, FRINGE])
    _tick(brain, 1, -1.0)
    _tick(brain, 2, -1.0)
    assert brain.mode.applied.sigma == BLOCKED
    _tick(brain, 3, -1.0)
    assert brain.mode.applied.sigma != BLOCKED
