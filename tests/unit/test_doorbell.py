"""`sim_world.world.Doorbell`: the world's main thread waits on it each tick for the last
command, rung by a Zenoh thread (here: plain threads)."""

from __future__ import annotations

import threading

import pytest

from sim_world.world import Doorbell

pytestmark = pytest.mark.timeout(30)


def test_a_ring_before_the_wait_is_not_lost() -> None:
    bell = Doorbell()
    bell.ring()
    assert bell.wait(0.0)


def test_rings_that_came_together_are_one_wake_up() -> None:
    bell = Doorbell()
    for _ in range(3):
        bell.ring()
    assert bell.wait(0.0)
    assert not bell.wait(0.0)


def test_without_a_ring_the_wait_times_out() -> None:
    assert not Doorbell().wait(0.0)
    assert not Doorbell().wait(-1.0)  # a deadline already past


def test_a_ring_from_another_thread_wakes_the_waiter() -> None:
    bell = Doorbell()
    woke: list[bool] = []
    waiter = threading.Thread(target=lambda: woke.append(bell.wait(20.0)))
    waiter.start()
    bell.ring()
    waiter.join(25.0)
    assert woke == [True]
