"""The world puts its clock and its truth only where a subscriber matches them (real Zenoh).

`sim_world.world._Publishers` keeps, by a matching listener of each publisher, whether anyone
subscribes, instead of building, encoding and dropping two messages a tick nobody hears; a
subscriber declared mid-run must be counted (and get the messages) from then on, one that goes
must stop being counted, and one there before the publishers is counted at once.
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable

import numpy as np
import pytest

from sim_world.world import _Publishers
from swarm.keys import Keys
from swarm.messages import ClockMsg, TruthMsg, decode
from swarm.transport import direct, free_tcp_port, local_options, open_session

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

KEYS = Keys("publishers-test")
WAIT_S = 10.0  # [s] what must happen happens well within this


def _until(condition: Callable[[], bool]) -> bool:
    """Whether `condition` held within WAIT_S (polled: Zenoh announces no matching change to
    a caller that did not ask for a listener)."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.01)  # poll period, not synchronisation
    return condition()


def _truth(tick: int) -> TruthMsg:
    return TruthMsg(tick, 0.1 * tick, (1, 2), np.zeros((2, 3)), (True, True), 0, 0)


def test_clock_and_truth_are_observed_only_while_someone_subscribes() -> None:
    port = free_tcp_port()
    with (
        open_session(local_options(port, listen=True)) as world,
        open_session(local_options(port, listen=False)) as watcher,
    ):
        pubs = _Publishers(world, KEYS, (1, 2))
        assert not pubs.clock_observed() and not pubs.truth_observed()
        clocks: queue.Queue = queue.Queue()
        truths: queue.Queue = queue.Queue()
        clock_sub = watcher.declare_subscriber(
            KEYS.clock, direct(lambda s: clocks.put(decode(ClockMsg, s.payload.to_bytes())))
        )
        assert _until(pubs.clock_observed)
        assert not pubs.truth_observed()  # a subscriber of one is no observer of the other
        pubs.clock(ClockMsg(7, 0.7, 0.1, "lockstep"))
        assert clocks.get(timeout=WAIT_S).tick == 7
        truth_sub = watcher.declare_subscriber(
            KEYS.truth, direct(lambda s: truths.put(decode(TruthMsg, s.payload.to_bytes())))
        )
        assert _until(pubs.truth_observed)
        assert pubs.truth_matched()
        pubs.truth(_truth(8))
        assert truths.get(timeout=WAIT_S).tick == 8
        later = _Publishers(world, KEYS, (1, 2))  # declared with both subscribers there
        assert later.clock_observed() and later.truth_observed()
        clock_sub.undeclare()
        truth_sub.undeclare()
        assert _until(lambda: not pubs.clock_observed() and not pubs.truth_observed())
        assert not pubs.truth_matched()
