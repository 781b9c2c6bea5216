"""Two openings beside an obstacle dead ahead (a detour, swarm.perception step 7): the leader
keeps the one it took while that one is in sight and makes the same decision as the widest
(agents.brain.RobotBrain._hold_opening). Its scans are replaced by crafted reports, so the
rule is tested apart from the geometry that produces them."""

from __future__ import annotations

import numpy as np
import pytest

import agents.brain as brain_module
from agents.brain import RobotBrain
from swarm.formation import formation_width, library_shape, threshold_ratio
from swarm.kinematics import Pose2D
from swarm.messages import PoseMsg, SensorsMsg
from swarm.params import LidarSpec, Mission, RobotParams, RobotStart
from swarm.perception import Passage, PassageReport

pytestmark = pytest.mark.timeout(30)

LIDAR = LidarSpec(beams=360, range_m=8.0)
PARAMS = RobotParams(lidar=LIDAR)
D_R = PARAMS.theoretical_width_m
TRIANGLE = library_shape("triangle", 3, 1.3)
STARTS = (
    RobotStart(1, 0.0, 0.0, 0.0),
    RobotStart(2, -1.0, 0.8, 0.0),
    RobotStart(3, -1.0, -0.8, 0.0),
)
LEFT, RIGHT = (4.0, 2.0), (4.0, -2.0)  # the openings' waypoints, ~4.5 m away
SHRINK_HIGH = formation_width(TRIANGLE, D_R)  # D_Fmax, ~2.84 m: the triangle as it is
SHRINK_LOW = threshold_ratio(TRIANGLE, D_R) * SHRINK_HIGH  # ~2.41 m


def _opening(width: float, at: tuple[float, float]) -> Passage:
    x, y = at
    a, b = np.array([x, y - width / 2]), np.array([x, y + width / 2])
    return Passage(width, a, b, np.array(at), (0, 1))


def _scan(left: float | None, right: float | None, *, detour: bool = True) -> PassageReport:
    """A block dead ahead with an opening of width `left` and one of `right` beside it (None:
    that one is out of this scan)."""
    openings = tuple(_opening(w, at) for w, at in ((right, RIGHT), (left, LEFT)) if w is not None)
    best = max(openings, key=lambda p: p.width_m)
    return PassageReport(
        d_max=best.width_m, waypoint=best.waypoint, passage=best, passages=openings,
        clusters=(), scattered=False, blocked=False, detour=detour,
    )  # fmt: skip


def _fly(monkeypatch, scans: list[PassageReport]) -> list[tuple[float, float] | None]:
    """Robot 1 leading 2 and 3 toward (30, 0) on `scans`; the waypoint it publishes each tick."""
    mission = Mission(
        "openings", "default", 0.1, PARAMS, TRIANGLE, "triangle", 1.3, STARTS, (30.0, 0.0)
    )
    queue = list(scans)
    monkeypatch.setattr(brain_module, "measure_passage", lambda *a, **k: queue.pop(0))
    brain = RobotBrain(mission, 1, Pose2D(0.0, 0.0, 0.0))
    ranges = np.full(360, 8.0, dtype=np.float32)
    waypoints = []
    for tick in range(1, len(scans) + 1):
        peers = {
            n: PoseMsg(n, tick, 0.1 * tick, -1.0, y, 0.0, 0.0, 0.0, "follower", 1, 1, 0.0)
            for n, y in ((2, 0.8), (3, -0.8))
        }
        sensors = SensorsMsg(1, tick, 0.1 * tick, 0, 0, ranges, 0, 0)
        brain.step(sensors, peers, {1, 2, 3}, {2: 0.0, 3: 0.0})
        brain.pose = Pose2D(0.0, 0.0, 0.0)  # the scans are crafted from here
        wp = brain.formation.waypoint
        waypoints.append(None if wp is None else (round(wp[0], 3), round(wp[1], 3)))
    return waypoints


def test_an_opening_as_wide_as_resolved_does_not_take_the_formation_over(monkeypatch):
    w = 2.6  # inside the shrink band (2.41-2.84 m): the triangle shrinks through either
    scans = [_scan(w + 0.02, w), _scan(w, w + 0.02), _scan(w - 0.01, w + 0.03)]
    assert _fly(monkeypatch, scans) == [LEFT, LEFT, LEFT]


def test_a_clearly_wider_opening_making_the_same_decision_does_not_take_over(monkeypatch):
    """Both let the shrunk triangle through: a swap would turn the formation for nothing."""
    w = 2.8
    assert w - 0.35 > SHRINK_LOW and w + 0.03 < SHRINK_HIGH  # all in the shrink band
    scans = [_scan(w + 0.02, w), _scan(w - 0.35, w), _scan(w - 0.2, w + 0.03)]
    assert _fly(monkeypatch, scans) == [LEFT, LEFT, LEFT]


def test_an_opening_out_of_sight_is_let_go_and_the_other_one_held(monkeypatch):
    """Seen past a corner, the held one drops out of a scan: the other one is taken, and then
    kept when the first comes back wider (they took turns before, for a minute). Both make
    a column, whose decision the widths do not change."""
    w = 1.6
    assert w > D_R and w + 0.4 < SHRINK_LOW  # all too narrow for the shrunk triangle
    scans = [_scan(w + 0.3, w), _scan(None, w), _scan(w + 0.3, w), _scan(w + 0.4, w)]
    assert _fly(monkeypatch, scans) == [LEFT, RIGHT, RIGHT, RIGHT]


def test_the_held_opening_is_let_go_when_it_would_change_the_decision(monkeypatch):
    """Just below the shrink band the held one would make a column, just above it the other
    one lets the shrunk triangle through: the wider one is taken, however little wider."""
    below, above = SHRINK_LOW - 0.04, SHRINK_LOW + 0.04
    scans = [_scan(above, below), _scan(below, above)]
    assert _fly(monkeypatch, scans) == [LEFT, RIGHT]


def test_a_gap_the_path_crosses_is_never_held(monkeypatch):
    """Not a detour: the path goes through the bottleneck, whichever is narrowest."""
    w = 2.6
    scans = [_scan(w + 0.02, w, detour=False), _scan(w, w + 0.02, detour=False)]
    assert _fly(monkeypatch, scans) == [LEFT, RIGHT]
