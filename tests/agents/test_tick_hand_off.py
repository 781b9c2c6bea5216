"""TickHandOff: a robot's tick runs on the thread that brought its sensors, one at a time, on
every sensors message left meanwhile."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from agents.robot import TickHandOff
from swarm.messages import SensorsMsg

pytestmark = pytest.mark.timeout(30)
WAIT_S = 10.0  # [s] bound on every wait for another thread


def _sensors(tick: int) -> SensorsMsg:
    return SensorsMsg(1, tick, 0.1 * tick, 0, 0, np.zeros(4, dtype=np.float32), 0, 0)


class _Recorder:
    def __init__(self) -> None:
        self.ticks: list[tuple[int, int]] = []  # (tick, thread ident)
        self.to_main: list[int] = []
        self.errors: list[BaseException] = []
        self.must_wait = False
        self.stopped = False
        self.inside = 0
        self.overlapped = False
        self.batches: list[list[int]] = []  # the ticks of each call, oldest first
        self.full: list[int] = []

    def tick(self, batch: list[SensorsMsg]) -> None:
        self.inside += 1
        self.overlapped |= self.inside > 1
        self.batches.append([s.tick for s in batch])
        self.ticks.append((batch[-1].tick, threading.get_ident()))
        self.inside -= 1

    def hand_off(self, tick=None, capacity: int = 64) -> TickHandOff:
        return TickHandOff(
            tick or self.tick,
            lambda: self.must_wait,
            lambda s: self.to_main.append(s.tick),
            self.errors.append,
            lambda: self.stopped,
            capacity,
            lambda: self.full.append(1),
        )


def test_sensors_offered_to_an_idle_hand_off_are_ticked_at_once_on_the_offering_thread() -> None:
    rec = _Recorder()
    rec.hand_off().offer(_sensors(1))
    assert rec.ticks == [(1, threading.get_ident())]


def test_sensors_that_come_during_a_tick_wait_and_the_next_tick_gets_all_of_them() -> None:
    rec = _Recorder()
    in_tick, release = threading.Event(), threading.Event()

    def slow_tick(batch: list[SensorsMsg]) -> None:
        if batch[-1].tick == 1:
            in_tick.set()
            assert release.wait(WAIT_S)
        rec.tick(batch)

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
    assert rec.ticks == [(1, worker.ident), (3, worker.ident)]  # it acts on the newest...
    assert rec.batches == [[1], [2, 3]]  # ...and has every step's sensors (their encoders)


def test_sensors_beyond_the_capacity_are_dropped_and_told() -> None:
    rec = _Recorder()
    hand = rec.hand_off(capacity=2)
    with hand.lock:  # a tick under way: offers are left
        for k in (1, 2, 3):
            hand.offer(_sensors(k))
        assert [s.tick for s in hand.take_left()] == [1, 2]
    assert rec.full == [1]


def test_sensors_that_must_wait_for_a_query_go_to_the_main_thread_unticked() -> None:
    rec = _Recorder()
    rec.must_wait = True
    rec.hand_off().offer(_sensors(5))
    assert rec.ticks == [] and rec.to_main == [5]


def test_a_failing_tick_is_handed_to_on_error_and_the_lock_is_free_again() -> None:
    rec = _Recorder()
    boom = RuntimeError("boom")

    def failing(batch: list[SensorsMsg]) -> None:
        if batch[-1].tick == 1:
            raise boom
        rec.tick(batch)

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


def test_the_main_thread_takes_every_sensors_left_oldest_first() -> None:
    rec = _Recorder()
    hand = rec.hand_off()
    with hand.lock:  # the main thread's tick: offers only leave their sensors
        hand.offer(_sensors(4))
        hand.offer(_sensors(5))
        assert [s.tick for s in hand.take_left()] == [4, 5]
        hand.run_left()  # nothing left: they were taken
    assert rec.ticks == [] and hand.take_left() == []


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
    hand = rec.hand_off(capacity=10_000)  # nothing dropped: every tick is counted below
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
    assert hand.take_left() == []  # none left waiting for a tick
    ticked = sorted(t for batch in rec.batches for t in batch)
    assert ticked == list(range(1, 2001)) + list(range(10_001, 12_001))  # each exactly once
