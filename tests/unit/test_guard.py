"""The open-network checks of swarm.guard: each rule rejects what it names and nothing else."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sim_world.scenario import load_scenario
from swarm.formation import library_shape
from swarm.guard import (
    MAX_EPOCH_JUMP,
    MAX_TICK_JUMP,
    OWNER_SILENT_S,
    REASONS,
    SENSORS_RESYNC_S,
    FormationGuard,
    PoseGuard,
    RejectCounter,
    SensorsGuard,
)
from swarm.messages import FormationMsg, PoseMsg, SensorsMsg

MISSION = load_scenario("open-field").mission  # nRIDs 1..5, dt 0.1
DT = MISSION.dt_s
BEAMS = MISSION.robot.lidar.beams


def pose(nrid: int = 2, seq: int = 1, v: float = 0.3, omega: float = 0.0) -> PoseMsg:
    return PoseMsg(nrid, seq, seq * DT, 1.0, 2.0, 0.0, v, omega, "follower", 1, 1, 0.0)


def sensors(tick: int, nrid: int = 2, **kw) -> SensorsMsg:
    base = {
        "nrid": nrid,
        "tick": tick,
        "t": tick * DT,
        "ticks_left": 10,
        "ticks_right": 12,
        "ranges": np.full(BEAMS, 3.0, dtype=np.float32),
        "count_left": 10 * tick,
        "count_right": 12 * tick,
    }
    return SensorsMsg(**{**base, **kw})


def formation(epoch: int = 1, leader: int = 1, t: float = 1.0, **kw) -> FormationMsg:
    m = library_shape("triangle", list(MISSION.nrids), 1.3)
    base = FormationMsg(
        epoch=epoch, leader=leader, sigma=0, rho=math.inf, d_max=math.inf, scale=1.0, matrix=m,
        shape="triangle", nominal=m, nominal_shape="triangle", spacing=1.3, waypoint=None,
        goal=MISSION.goal, route=(), route_index=0, reason="", t=t, stopped=False,
    )  # fmt: skip
    return replace(base, **kw)


ALIVE = {1, 2, 3, 4, 5}


def check_f(g: FormationGuard, msg: FormationMsg, **kw):
    args = {"alive": ALIVE, "obeyed_epoch": 1, "peer_epoch": 1, "now_t": 1.0, **kw}
    return g.check(msg, **args)


# -- poses ---------------------------------------------------------------------------------------


def test_pose_from_its_first_source_in_order_is_accepted() -> None:
    g = PoseGuard(MISSION)
    assert [g.check(pose(seq=s), 2, "a", 0.01 * s) for s in (1, 2, 5)] == [None] * 3


def test_pose_from_a_second_publisher_is_rejected() -> None:
    g = PoseGuard(MISSION)
    assert g.check(pose(seq=1), 2, "a", 0.0) is None
    assert g.check(pose(seq=99), 2, "b", 0.1) == "pose_second_publisher"
    assert g.check(pose(seq=99), 2, None, 0.1) == "pose_second_publisher"  # anonymous too
    assert g.check(pose(seq=2), 2, "a", 0.2) is None  # the owner goes on


def test_pose_source_is_released_when_the_token_goes_or_the_owner_falls_silent() -> None:
    g = PoseGuard(MISSION)
    assert g.check(pose(seq=50), 2, "a", 0.0) is None
    g.forget(2)  # liveliness DELETE: the robot process is gone
    assert g.check(pose(seq=1), 2, "b", 0.1) is None  # a restarted robot: a new session
    assert g.check(pose(seq=2), 2, "a", 0.2) == "pose_second_publisher"
    assert g.check(pose(seq=3), 2, "a", 0.1 + OWNER_SILENT_S + 0.01) is None


def test_pose_replays_and_interleaved_streams_under_one_id_are_rejected() -> None:
    g = PoseGuard(MISSION)
    assert g.check(pose(seq=10), 2, None, 0.0) is None
    assert g.check(pose(seq=10), 2, None, 0.1) == "pose_replay"
    assert g.check(pose(seq=3), 2, None, 0.1) == "pose_replay"


def test_pose_on_the_wrong_key_or_for_a_stranger_or_absurd_is_rejected() -> None:
    g = PoseGuard(MISSION)
    assert g.check(pose(nrid=2), 3, "a", 0.0) == "pose_wrong_key"
    assert g.check(pose(nrid=2), None, "a", 0.0) == "pose_wrong_key"
    assert g.check(pose(nrid=7), 7, "a", 0.0) == "pose_unknown_nrid"
    assert g.check(pose(v=100.0), 2, "a", 0.0) == "pose_implausible"
    assert g.check(pose(omega=-1e3), 2, "a", 0.0) == "pose_implausible"
    assert g.owners == {}  # none of them claimed nRID 2


def test_a_robot_pins_its_own_nrid_to_itself() -> None:
    g = PoseGuard(MISSION)
    g.pin(3, "me", 0.0)
    assert g.check(pose(nrid=3, seq=1), 3, "rogue", 0.0) == "pose_second_publisher"
    assert g.check(pose(nrid=3, seq=1), 3, "me", 0.0) is None


# -- sensors ---------------------------------------------------------------------------------------


def test_sensors_in_order_are_accepted_and_replays_rejected() -> None:
    g = SensorsGuard(MISSION, 2)
    assert [g.check(sensors(k), 0.01 * k) for k in range(4)] == [None] * 4
    assert g.check(sensors(3), 0.05) == "sensors_replay"
    assert g.check(sensors(1), 0.05) == "sensors_replay"
    assert g.check(sensors(3 + MAX_TICK_JUMP), 0.06) is None  # realtime drops are fine


def test_sensors_for_another_robot_or_off_clock_or_implausible_are_rejected() -> None:
    g = SensorsGuard(MISSION, 2)
    assert g.check(sensors(1, nrid=3), 0.0) == "sensors_wrong_nrid"
    assert g.check(sensors(1, t=5.0), 0.0) == "sensors_bad_time"
    assert g.check(sensors(1, ticks_left=10**6), 0.0) == "sensors_implausible"
    assert g.check(sensors(1, ranges=np.ones(7, dtype=np.float32)), 0.0) == "sensors_implausible"
    far = np.full(BEAMS, 1e3, dtype=np.float32)
    assert g.check(sensors(1, ranges=far), 0.0) == "sensors_implausible"
    assert g.last_tick is None


def test_a_far_future_tick_cannot_capture_a_live_stream() -> None:
    g = SensorsGuard(MISSION, 2)
    assert g.check(sensors(0), 0.0) is None
    far = 10**9
    assert g.check(sensors(far), 0.01) == "sensors_tick_jump"
    assert g.check(sensors(far + 1), 0.02) == "sensors_tick_jump"  # continued, but not silent
    assert g.check(sensors(1), 0.03) is None  # the world's stream goes on


def test_a_first_message_far_ahead_is_not_taken_at_once() -> None:
    g = SensorsGuard(MISSION, 2)
    assert g.check(sensors(10**9), 0.0) == "sensors_tick_jump"  # before the world started
    assert g.check(sensors(0), 0.1) is None


def test_after_a_silence_a_continued_jump_is_a_resync() -> None:
    g = SensorsGuard(MISSION, 2)
    assert g.check(sensors(5), 0.0) is None
    wall = SENSORS_RESYNC_S + 3.0  # frozen (SIGSTOP) and resumed
    assert g.check(sensors(900), wall) == "sensors_tick_jump"
    assert g.check(sensors(901), wall + 0.01) is None
    assert g.last_tick == 901


def test_a_late_joiner_resyncs_on_the_second_message() -> None:
    g = SensorsGuard(MISSION, 2)
    assert g.check(sensors(600), 10.0) == "sensors_tick_jump"
    assert g.check(sensors(601), 10.1) is None


# -- formation states ---------------------------------------------------------------------------


def test_a_normal_formation_state_is_accepted() -> None:
    g = FormationGuard(MISSION, 3)
    assert check_f(g, formation(t=1.0)) is None
    assert check_f(g, formation(t=1.1)) is None
    assert check_f(g, formation(epoch=2, leader=2, t=1.2)) is None  # a takeover


def test_a_leader_without_liveliness_token_is_rejected() -> None:
    g = FormationGuard(MISSION, 3)
    assert check_f(g, formation(leader=2), alive={1, 3}) == "formation_leader_not_alive"
    assert check_f(g, formation(leader=9)) == "formation_leader_not_alive"
    assert check_f(g, formation(leader=9), alive={*ALIVE, 9}) == "formation_unknown_leader"


def test_foreign_robots_or_a_foreign_goal_are_rejected() -> None:
    g = FormationGuard(MISSION, 3)
    m = library_shape("triangle", [1, 2, 3, 99], 1.3)
    assert check_f(g, formation(matrix=m)) == "formation_foreign_nrid"
    assert check_f(g, formation(nominal=m)) == "formation_foreign_nrid"
    assert check_f(g, formation(goal=(0.0, 1.0))) == "formation_wrong_goal"


def test_a_state_naming_me_as_leader_is_not_mine() -> None:
    assert check_f(FormationGuard(MISSION, 1), formation(leader=1)) == "formation_claims_me"


def test_absurd_epoch_jumps_are_rejected() -> None:
    g = FormationGuard(MISSION, 3)
    top = 1 + MAX_EPOCH_JUMP
    assert check_f(g, formation(epoch=top + 1)) == "formation_epoch_jump"
    assert check_f(g, formation(epoch=2**62)) == "formation_epoch_jump"
    assert check_f(g, formation(epoch=top)) is None
    # a fresh robot (obeys nothing) takes the epoch its live peers report
    fresh = FormationGuard(MISSION, 3)
    assert check_f(fresh, formation(epoch=40), obeyed_epoch=0, peer_epoch=40) is None
    assert (
        check_f(fresh, formation(epoch=40 + top), obeyed_epoch=0, peer_epoch=40)
        == "formation_epoch_jump"
    )


def test_replayed_old_epochs_and_old_times_are_rejected() -> None:
    g = FormationGuard(MISSION, 3)
    assert check_f(g, formation(epoch=3, t=5.0), obeyed_epoch=3) is None
    assert check_f(g, formation(epoch=2, t=9.0), obeyed_epoch=3) == "formation_stale_epoch"
    assert check_f(g, formation(epoch=3, t=5.0), obeyed_epoch=3) == "formation_replay"
    assert check_f(g, formation(epoch=3, t=4.0), obeyed_epoch=3) == "formation_replay"
    assert check_f(g, formation(epoch=3, leader=2, t=4.0), obeyed_epoch=3) is None  # other leader


def test_a_state_from_the_future_is_rejected() -> None:
    g = FormationGuard(MISSION, 3)
    assert check_f(g, formation(t=1e4), now_t=10.0) == "formation_future"
    assert check_f(g, formation(t=1e4), now_t=None) == "formation_future"  # no clock yet: 0 s
    assert check_f(g, formation(t=3.0), now_t=None) is None


def test_the_guard_remembers_only_epochs_worth_comparing() -> None:
    g = FormationGuard(MISSION, 3)
    for e in range(1, 30):
        msg = formation(epoch=e, t=float(e))
        assert check_f(g, msg, obeyed_epoch=e - 1, peer_epoch=e, now_t=float(e)) is None
    assert len(g.last_t) <= 2


@pytest.mark.parametrize("reason", REASONS)
def test_every_reason_is_a_short_identifier(reason: str) -> None:
    assert reason.isidentifier() and reason.islower()


def test_the_counter_counts_per_reason_and_says_when_it_changed() -> None:
    c = RejectCounter()
    assert (c.add("pose_replay"), c.add("pose_replay"), c.add("sensors_replay")) == (1, 2, 1)
    assert c.changed
    assert c.snapshot() == {"pose_replay": 2, "sensors_replay": 1}
    assert not c.changed
