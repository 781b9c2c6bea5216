"""A robot back from a freeze does not take the lead from the robot that replaced it
(agents.resume). Found in CI: the frozen leader, thawed, obeyed its successor's state, then
saw that successor's token go as its own timed-out links were made again, and took the lead
back with a higher epoch. Found in CI again: a leader cut off from the LAN ran one late tick
alone, so it knew no peer when it came back, and the world's link came back before its
successor's; it obeyed that successor's state and took the lead from it with epoch 3."""

from __future__ import annotations

import numpy as np

from agents.brain import RobotBrain
from agents.resume import RESUME_GRACE_S, ResumeGrace
from swarm.formation import library_shape
from swarm.kinematics import Pose2D
from swarm.messages import FormationMsg, PoseMsg, SensorsMsg
from swarm.params import LidarSpec, Mission, RobotParams, RobotStart
from swarm.topology import rerooted

LIDAR = LidarSpec(beams=360, range_m=8.0)
COLUMN = library_shape("column", 3, 1.3)
STARTS = tuple(RobotStart(n, -1.3 * (n - 1), 0.0, 0.0) for n in (1, 2, 3))
FROZEN_AT, BACK_AT = 79, 133  # ticks: the world stepped on without robot 1 in between


def _mission() -> Mission:
    return Mission(
        "resume", "default", 0.1, RobotParams(lidar=LIDAR), COLUMN, "column", 1.3, STARTS,
        (50.0, 0.0),
    )  # fmt: skip


def _sensors(tick: int) -> SensorsMsg:
    return SensorsMsg(1, tick, 0.1 * tick, 0, 0, np.full(360, 8.0, dtype=np.float32), 0, 0)


def _pose(nrid: int, tick: int, role: str, epoch: int) -> PoseMsg:
    x = -1.3 * (nrid - 1)
    return PoseMsg(nrid, tick, 0.1 * tick, x, 0.0, 0.0, 0.0, 0.0, role, 1, epoch, 0.0)


def _successor_state(t: float) -> FormationMsg:
    """Robot 2's state after it took over from the frozen robot 1."""
    nominal = rerooted(COLUMN, {2, 3})
    return FormationMsg(
        epoch=2, leader=2, sigma=0, rho=1.0, d_max=8.0, scale=1.0, matrix=nominal,
        shape="column", nominal=nominal, nominal_shape="column", spacing=1.3, waypoint=None,
        goal=(50.0, 0.0), route=(), route_index=0, reason="take-over", t=t, stopped=False,
    )  # fmt: skip


def _frozen_leader(
    *, last_tick_alone: bool = False
) -> tuple[RobotBrain, ResumeGrace, dict[int, PoseMsg]]:
    """Robot 1 led up to its freeze, and has now heard (by query) robot 2's new state. With
    `last_tick_alone`, its last tick before the silence saw no peer's token (a late sensors
    message handled after its links had gone)."""
    brain, grace = RobotBrain(_mission(), 1, Pose2D(0.0, 0.0, 0.0)), ResumeGrace(1)
    everyone = {1, 2, 3}
    peers: dict[int, PoseMsg] = {}
    for tick in range(1, FROZEN_AT + 1):
        peers = {n: _pose(n, tick - 1, "follower", 1) for n in (2, 3)}
        alone = last_tick_alone and tick == FROZEN_AT
        tokens = {1} if alone else everyone
        alive, ages = grace.view(float(tick), tick, tokens, dict.fromkeys(peers, 0.0))
        brain.step(_sensors(tick), peers, alive, ages)
    assert brain.formation is not None and brain.formation.leader == 1
    assert brain.offer_formation(_successor_state(0.1 * BACK_AT))
    return brain, grace, peers


def test_a_thawed_leader_follows_its_successor_while_its_links_come_back():
    brain, grace, old_peers = _frozen_leader()
    now = float(FROZEN_AT) + 5.0  # [s] wall clock: five seconds away
    grace.begin(BACK_AT)
    grace.start(now)
    # Only our own token is up: the others' went with the links that timed out meanwhile.
    alive, ages = grace.view(now, BACK_AT, {1}, dict.fromkeys(old_peers, 5.0))
    assert alive == {1, 2, 3}
    out = brain.step(_sensors(BACK_AT), old_peers, alive, ages)
    assert out.pose.role == "follower" and out.pose.epoch == 2
    assert not any(kind == "leader" for kind, _ in out.events)
    assert out.formation is None  # publishes no state of its own


def test_without_the_grace_the_same_robot_takes_the_lead_back():
    """The premise of the test above: robot 1 alone in its own view leads, with epoch 3."""
    brain, _, old_peers = _frozen_leader()
    out = brain.step(_sensors(BACK_AT), old_peers, {1}, dict.fromkeys(old_peers, 5.0))
    assert out.pose.role == "leader" and out.formation is not None
    assert out.formation.epoch == 3


def test_a_pause_of_the_world_recalls_no_token():
    """The world waited (for another robot's lease): no tick was missed, so this robot was not
    away, and a token that went while it waited went for good. Its first tick cannot tell a
    pause from a message kept while it was frozen, so it waits one tick more."""
    grace = ResumeGrace(3)
    grace.view(0.0, 10, {1, 2, 3}, {1: 0.0, 2: 0.0})
    grace.begin(11)
    grace.start(1.2)
    assert grace.view(1.2, 11, {2, 3}, {1: 1.2, 2: 1.2})[0] == {1, 2, 3}
    alive, ages = grace.view(1.21, 12, {2, 3}, {1: 1.21, 2: 0.0})
    assert alive == {2, 3} and grace.recalled == frozenset()
    assert ages == {1: 0.0, 2: 0.0}  # old poses still count as heard in the grace


def test_a_message_kept_while_frozen_then_the_world_moved_on_recalls_the_tokens():
    """Found with a stop and resume of a follower next in line: the world's sensors sent just
    before it stopped waiting for the frozen robot were in its socket when it thawed, so its
    first tick followed its last. The next one skipped 50 ticks: it had been away, and its
    links, timed out meanwhile, were being made again (tokens gone). It took the lead from
    the live leader with epoch 3 in 2 of 5 runs."""
    grace = ResumeGrace(3)
    grace.view(0.0, 700, {2, 3, 4}, {2: 0.0, 4: 0.0})
    grace.begin(701)
    grace.start(1.3, members=(2, 3, 4))
    assert grace.view(1.3, 701, {3}, {2: 1.3, 4: 1.3})[0] == {2, 3, 4}
    for k, dt in enumerate((0.01, 1.5, 3.0)):  # beyond the grace, the links still not back
        alive, ages = grace.view(1.3 + dt, 751 + k, {3}, {2: 1.3 + dt, 4: 1.3 + dt})
        assert alive == {2, 3, 4} and ages == {2: 0.0, 4: 0.0}


def _members(state: FormationMsg) -> tuple[int, ...]:
    return (state.leader, *state.matrix.nrids)


def test_the_state_in_force_names_the_peers_to_wait_for():
    """The CI case: nothing recalled from the last tick, robot 2's link late. The state robot
    2 published names it and robot 3: they count as up until their links are back."""
    brain, grace, old_peers = _frozen_leader(last_tick_alone=True)
    now = float(FROZEN_AT) + 5.0
    grace.begin(BACK_AT)
    assert grace.recalled == frozenset()
    grace.start(now, _members(_successor_state(0.1 * BACK_AT)))
    for k, dt in enumerate((0.0, 1.5, 3.0)):  # beyond the grace, the links still not back
        tick = BACK_AT + k
        alive, ages = grace.view(now + dt, tick, {1}, dict.fromkeys(old_peers, 5.0 + dt))
        assert alive == {1, 2, 3} and ages == {2: 0.0, 3: 0.0}
        out = brain.step(_sensors(tick), old_peers, alive, ages)
        assert out.pose.role == "follower" and out.pose.epoch == 2
        assert out.formation is None


def test_without_the_state_in_force_the_cut_off_leader_takes_the_lead_back():
    """The premise of the test above: recalling only the tokens of the last tick holds no one."""
    brain, grace, old_peers = _frozen_leader(last_tick_alone=True)
    now = float(FROZEN_AT) + 5.0
    grace.begin(BACK_AT)
    grace.start(now)
    alive, ages = grace.view(now, BACK_AT, {1}, dict.fromkeys(old_peers, 5.0))
    out = brain.step(_sensors(BACK_AT), old_peers, alive, ages)
    assert out.pose.role == "leader" and out.formation is not None
    assert out.formation.epoch == 3


def test_a_successor_lost_after_its_link_is_back_is_replaced():
    """The recall ends one grace after the peer's token is back: a loss after that counts."""
    brain, grace, old_peers = _frozen_leader(last_tick_alone=True)
    now = float(FROZEN_AT) + 5.0
    grace.begin(BACK_AT)
    grace.start(now, _members(_successor_state(0.1 * BACK_AT)))
    back = now + 0.5  # robot 2's and 3's tokens come back; robot 2's goes again at `gone`
    alive, _ = grace.view(back, BACK_AT, {1, 2, 3}, dict.fromkeys(old_peers, 5.5))
    assert alive == {1, 2, 3}
    gone = back + RESUME_GRACE_S + 0.1
    alive, ages = grace.view(gone, BACK_AT + 1, {1, 3}, {2: 5.5 + gone - back, 3: 0.01})
    assert alive == {1, 3} and grace.recalled == frozenset()
    out = brain.step(_sensors(BACK_AT + 1), old_peers, alive, ages)
    assert out.pose.role == "leader" and out.formation is not None
    assert out.formation.epoch == 3


def test_a_recalled_peer_counts_until_its_token_is_back_and_one_grace_more():
    grace = ResumeGrace(1, grace_s=1.0, mesh_s=5.0)
    grace.view(0.0, 10, {1, 2, 3}, {})
    grace.begin(50)
    assert grace.recalled == {2, 3}
    grace.start(5.0)
    assert grace.view(5.5, 50, {1}, {2: 5.5})[0] == {1, 2, 3}
    # Robot 3's token is back at 6.1: its pose counts as heard up to 7.1. Robot 2's is not.
    alive, ages = grace.view(6.1, 51, {1, 3}, {2: 6.1, 3: 0.01})
    assert alive == {1, 2, 3} and ages == {2: 0.0, 3: 0.0}
    alive, ages = grace.view(7.2, 52, {1, 3}, {2: 7.2, 3: 0.01})
    assert alive == {1, 2, 3} and ages == {2: 0.0, 3: 0.01}
    assert grace.recalled == {2}
    # The mesh had its time (5 s from the start): robot 2 is gone.
    alive, ages = grace.view(10.0, 53, {1, 3}, {2: 10.0, 3: 0.01})
    assert alive == {1, 3} and ages == {2: 10.0, 3: 0.01}
    assert grace.recalled == frozenset()
