"""The formation states a robot back from a silence is told by query pass its formation guard
(agents.robot): as heartbeats do, but for the leader's token, which may come back after the
world's link. Before, the answers went to the brain unchecked: any queryable could name a
leader, a goal or robots of its own to a thawed robot."""

from __future__ import annotations

import dataclasses

import pytest

from agents.robot import RobotProcess
from swarm.formation import library_shape
from swarm.guard import FormationGuard
from swarm.messages import FormationMsg, encode
from swarm.params import LidarSpec, Mission, RobotParams, RobotStart
from swarm.topology import rerooted
from swarm.transport import ZenohOptions

pytestmark = pytest.mark.timeout(30)

COLUMN = library_shape("column", 3, 1.3)
GOAL = (50.0, 0.0)


def _robot() -> RobotProcess:
    """Robot 1, back from a silence at t = 13.3 s: only its own token is up."""
    starts = tuple(RobotStart(n, -1.3 * (n - 1), 0.0, 0.0) for n in (1, 2, 3))
    mission = Mission(
        "answers", "default", 0.1, RobotParams(lidar=LidarSpec(beams=360, range_m=8.0)),
        COLUMN, "column", 1.3, starts, GOAL,
    )  # fmt: skip
    proc = RobotProcess(1, ZenohOptions())
    proc.formation_guard = FormationGuard(mission, 1)
    proc.inbox.alive = {1}
    proc.inbox.obeyed_epoch = 1
    proc.inbox.now_t = 13.3
    return proc


def _state(**change: object) -> FormationMsg:
    nominal = rerooted(COLUMN, {2, 3})
    state = FormationMsg(
        epoch=2, leader=2, sigma=0, rho=1.0, d_max=8.0, scale=1.0, matrix=nominal,
        shape="column", nominal=nominal, nominal_shape="column", spacing=1.3, waypoint=None,
        goal=GOAL, route=(), route_index=0, reason="take-over", t=13.2, stopped=False,
    )  # fmt: skip
    return dataclasses.replace(state, **change)


def test_an_answer_may_name_a_leader_whose_token_is_not_back():
    proc = _robot()
    proc._offer_formation_payload(encode(_state()), answer=True)
    assert [(f.leader, f.epoch) for f in proc.inbox.formations] == [(2, 2)]
    assert proc.inbox.counter.snapshot() == {}


def test_a_heartbeat_from_a_leader_without_a_token_is_rejected():
    proc = _robot()
    proc._offer_formation_payload(encode(_state()))
    assert proc.inbox.formations == []
    assert proc.inbox.counter.snapshot() == {"formation_leader_not_alive": 1}


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"goal": (0.0, 50.0)}, "formation_wrong_goal"),
        ({"leader": 7}, "formation_unknown_leader"),
        ({"matrix": rerooted(library_shape("column", [2, 3, 9], 1.3), {2, 3, 9})},
         "formation_foreign_nrid"),
        ({"epoch": 40}, "formation_epoch_jump"),
        ({"t": 60.0}, "formation_future"),
    ],
)  # fmt: skip
def test_an_answer_is_checked_for_all_but_the_token(change: dict, reason: str):
    proc = _robot()
    proc._offer_formation_payload(encode(_state(**change)), answer=True)
    assert proc.inbox.formations == []
    assert proc.inbox.counter.snapshot() == {reason: 1}


def test_our_own_state_held_for_us_is_no_rejection():
    """A queryable (the world's) answers with the state this robot led by before it went."""
    proc = _robot()
    proc._offer_formation_payload(encode(_state(leader=1, epoch=1)), answer=True)
    assert proc.inbox.formations == [] and proc.inbox.counter.snapshot() == {}


def test_a_heartbeat_after_the_answer_is_not_counted_as_a_replay():
    """The leader's own heartbeat, the same bytes as the world's copy, comes once its link is
    back: it is a copy of a state accepted already, not a replay."""
    proc = _robot()
    payload = encode(_state())
    proc._offer_formation_payload(payload, answer=True)
    proc.inbox.alive = {1, 2, 3}
    proc._offer_formation_payload(payload)
    assert len(proc.inbox.formations) == 1 and proc.inbox.counter.snapshot() == {}
