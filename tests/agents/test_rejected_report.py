"""A robot's rejected-message counters: published when they change, logged at exit.

The exit log line is the robot's own record (tests/integration/test_hostile.py reads it):
a "rejected" event on a flooded events key may be lost on its way to the world, so the line
is written even when the counters were published already and did not change since.
"""

from __future__ import annotations

import logging
import types

import pytest

from agents.robot import RobotProcess
from swarm.messages import EventMsg, decode
from swarm.transport import ZenohOptions

pytestmark = pytest.mark.timeout(30)


def _robot_and_events() -> tuple[RobotProcess, list[EventMsg], types.SimpleNamespace]:
    proc = RobotProcess(3, ZenohOptions())
    sent: list[EventMsg] = []
    pub = types.SimpleNamespace(put=lambda payload: sent.append(decode(EventMsg, payload)))
    return proc, sent, pub


def test_the_exit_log_has_the_counters_even_when_they_were_published_already(caplog):
    proc, sent, pub = _robot_and_events()
    proc.inbox.reject("pose_malformed", "garbage")
    proc._report_rejected(pub, 1.0)  # the periodic report
    assert [(e.kind, e.text) for e in sent] == [("rejected", '{"pose_malformed":1}')]
    with caplog.at_level(logging.WARNING, logger="swarm.robot"):
        proc._report_rejected(pub, 2.0, final=True)
    assert len(sent) == 1, "unchanged counters are not published again"
    assert 'robot 3 rejected messages: {"pose_malformed":1}' in caplog.text


def test_changed_counters_are_published_and_logged_at_exit(caplog):
    proc, sent, pub = _robot_and_events()
    proc.inbox.reject("pose_malformed", "garbage")
    proc._report_rejected(pub, 1.0)
    proc.inbox.reject("sensors_replay", "old tick")
    with caplog.at_level(logging.WARNING, logger="swarm.robot"):
        proc._report_rejected(pub, 2.0, final=True)
    assert sent[-1].text == '{"pose_malformed":1,"sensors_replay":1}' and len(sent) == 2
    assert 'rejected messages: {"pose_malformed":1,"sensors_replay":1}' in caplog.text


def test_a_robot_that_rejected_nothing_reports_nothing(caplog):
    proc, sent, pub = _robot_and_events()
    with caplog.at_level(logging.WARNING, logger="swarm.robot"):
        proc._report_rejected(pub, 2.0, final=True)
    assert sent == [] and "rejected messages" not in caplog.text
