"""TickHandOff: a robot's tick runs on the thread that brought its sensors, one at a time."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from agents.robot import TickHandOff
from swarm.messages import SensorsMsg

pytestmark = pytest.mark.timeout(30)
WAIT_S = 10.0  # [s] bound on every wait for another thread


def _sensors(tick: int) -> SensorsMsg:
    return SensorsMsg(1, tick, 0.1 * tick, 0, 0, np.zeros(4, dtype=np.float32))


class _Recorder:
    def __init__(self) -> None:
        self.ticks: list[tuple[int, int]] = []  # (tick, thread ident)
        self.to_main: list[int] = []
        self.errors: list[BaseException] = []
        self.must_wait = False
        self.stopped = False
        self.inside = 0
        self.overlapped = False

    def tick(self, sensors: SensorsMsg) -> None:
        self.inside += 1
        self.overlapped |= self.inside > 1
        self.ticks.append((sensors.tick, threading.get_ident()))
        self.inside -= 1

    def hand_off(self, tick=None) -> TickHandOff:
        return TickHandOff(
            tick or self.tick,
            lambda: self.must_wait,
            lambda s: self.to_main.append(s.tick),
            self.errors.append,
            lambda: self.stopped,
        )


def test_sensors_offered_to_an_idle_hand_off_are_ticked_at_once_on_the_offering_thread() -> None:
    rec = _Recorder()
    rec.hand_off().offer(_sensors(1))
    assert rec.ticks == [(1, threading.get_ident())]


def test_sensors_that_come_during_a_tick_wait_and_only_the_newest_is_ticked_after_it() -> None:
    rec = _Recorder()
    in_tick, release = threading.Event(), threading.Event()

    def slow_tick(sensors: SensorsMsg) -> None:
        if sensors.tick == 1:
            in_tick.set()
            assert release.wait(WAIT_S)
        rec.tick(sensors)

    hand = rec.hand_off(slow_tick)
    worker = threading.Thread(target=hand.offer, args=(_sensors(1),))
    worker.start()
    assert in_tick.wait(WAIT_S)
    hand.offer(_sensors(2))  # returns at once: the tick under way takes them
    hand.offer(_sensors(3))
    assert rec.ticks == []
    release.set()
    worker.join(WAIT_S)
    assert not worker.is_alive()
    assert rec.ticks == [(1, worker.ident), (3, worker.ident)]


def test_sensors_that_must_wait_for_a_query_go_to_the_main_thread_unticked() -> None:
    rec = _Recorder()
    rec.must_wait = True
    rec.hand_off().offer(_sensors(5))
    assert rec.ticks == [] and rec.to_main == [5]


def test_a_failing_tick_is_handed_to_on_error_and_the_lock_is_free_again() -> None:
    rec = _Recorder()
    boom = RuntimeError("boom")

    def failing(sensors: SensorsMsg) -> None:
        if sensors.tick == 1:
            raise boom
        rec.tick(sensors)

    hand = rec.hand_off(failing)
    hand.offer(_sensors(1))
    assert rec.errors == [boom]
    assert not hand.lock.locked()
    hand.offer(_sensors(2))
    assert [t for t, _ in rec.ticks] == [2]


def test_nothing_is_ticked_once_stopped() -> None:
    rec = _Recorder()
    rec.stopped = True
    rec.hand_off().offer(_sensors(1))
    assert rec.ticks == []


def test_the_main_thread_takes_left_sensors_only_when_they_are_newer() -> None:
    rec = _Recorder()
    hand = rec.hand_off()
    with hand.lock:  # the main thread's tick: offers only leave their sensors
        hand.offer(_sensors(4))
        assert hand.take_newest(_sensors(3)).tick == 4
        hand.offer(_sensors(2))
        assert hand.take_newest(_sensors(3)).tick == 3
        hand.run_left()  # nothing left: both were taken
    assert rec.ticks == []


def test_sensors_left_while_the_main_thread_holds_the_lock_are_ticked_by_its_pump() -> None:
    rec = _Recorder()
    hand = rec.hand_off()
    with hand.lock:
        hand.offer(_sensors(7))
    assert rec.ticks == []
    hand.pump()
    assert [t for t, _ in rec.ticks] == [7]


def test_offers_from_two_threads_never_overlap_and_nothing_is_left_behind() -> None:
    rec = _Recorder()
    hand = rec.hand_off()
    start = threading.Barrier(2)

    def offer_many(first: int) -> None:
        start.wait(WAIT_S)
        for k in range(first, first + 2000):
            hand.offer(_sensors(k))

    threads = [threading.Thread(target=offer_many, args=(k,)) for k in (1, 10_001)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(WAIT_S)
    assert not any(th.is_alive() for th in threads)
    assert not rec.overlapped
    assert rec.ticks  # some of them ran, on the two offering threads only
    assert {ident for _, ident in rec.ticks} <= {th.ident for th in threads}
    assert hand.take_newest(_sensors(0)).tick == 0  # none left waiting for a tick
