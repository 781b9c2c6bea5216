"""The launcher executes a scenario's faults when the world's time reaches them
(launcher.up.FaultSchedule), on real processes and a real zenoh session."""

from __future__ import annotations

import queue
import signal
import sys
import time

import pytest

from launcher.procs import end_process, spawn
from launcher.up import FaultSchedule
from sim_world.scenario import Fault
from swarm.keys import Keys
from swarm.messages import EventMsg, decode
from swarm.transport import free_tcp_port, local_options, open_session

KEYS = Keys("faults")
IDLE = [sys.executable, "-c", "import sys; sys.stdin = open(0); import time; time.sleep(120)"]


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_each_fault_fires_once_when_its_time_is_reached() -> None:
    port = free_tcp_port()
    robots = {1: spawn(IDLE, None), 2: spawn(IDLE, None)}
    restarted: list[int] = []
    events: queue.Queue[EventMsg] = queue.Queue()
    try:
        with (
            open_session(local_options(port, listen=True)) as listener,
            open_session(local_options(port, listen=False)) as launcher,
        ):
            listener.declare_subscriber(
                KEYS.events, lambda s: events.put(decode(EventMsg, s.payload.to_bytes()))
            )
            pub = launcher.declare_publisher(KEYS.events)
            deadline = time.monotonic() + 10
            while not pub.matching_status.matching:  # discovery is asynchronous
                assert time.monotonic() < deadline, "the events subscriber never matched"
                time.sleep(0.005)  # polling period of a condition with a deadline
            faults = [Fault(31.0, 2, "restart"), Fault(30.0, 1, "kill")]
            schedule = FaultSchedule(faults, robots, restarted.append, pub)
            schedule.due(29.9)
            assert robots[1].poll() is None and not restarted
            schedule.due(30.05)
            assert robots[1].wait(10) == -signal.SIGKILL
            assert not restarted
            schedule.due(30.1)  # nothing new is due: nothing happens twice
            schedule.due(31.2)
            assert restarted == [2]
            assert schedule.pending == []
            got = [events.get(timeout=10) for _ in range(2)]
        assert [(e.t, e.kind, e.text) for e in got] == [
            (30.05, "fault", "kill robot 1"),
            (31.2, "fault", "restart robot 2"),
        ]
        assert events.empty()
    finally:
        for p in robots.values():
            end_process(p)
