"""The leader's after-command work runs on a thread of its own at the lowest priority."""

from __future__ import annotations

import os
import sys
import threading
import time

import pytest

from agents.robot import Planner


def test_work_runs_off_the_calling_thread_and_wait_sees_its_effects() -> None:
    planner = Planner("planner-test")
    seen: dict[str, int] = {}

    def work() -> None:
        seen["tid"] = threading.get_native_id()
        if sys.platform.startswith("linux"):
            seen["nice"] = os.getpriority(os.PRIO_PROCESS, seen["tid"])

    try:
        for _ in range(3):  # the same thread, tick after tick
            seen.clear()
            planner.submit(work)
            planner.wait()
            assert seen["tid"] != threading.get_native_id()
            if sys.platform.startswith("linux"):
                assert seen["nice"] == 19
    finally:
        planner.close()
    # the calling thread's own priority is untouched
    if sys.platform.startswith("linux"):
        assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == 0


def test_an_error_in_the_work_reaches_the_waiting_thread_once() -> None:
    planner = Planner("planner-test")

    def fails() -> None:
        raise ValueError("bad plan")

    try:
        planner.submit(fails)
        with pytest.raises(ValueError, match="bad plan"):
            planner.wait()
        planner.wait()  # handed over once: the next wait is clean
        ran = threading.Event()
        planner.submit(ran.set)
        planner.wait()
        assert ran.is_set()
    finally:
        planner.close()


def test_close_ends_the_thread() -> None:
    planner = Planner("planner-test-close")
    planner.submit(lambda: None)
    planner.close()
    assert not any(t.name.startswith("planner-test-close") for t in threading.enumerate())
    Planner("never-started").close()  # nothing submitted: nothing to join


def _can_raise_priority() -> bool:
    """Whether this process may lower a thread's nice value (root or CAP_SYS_NICE)."""
    if not sys.platform.startswith("linux"):
        return False
    tid = threading.get_native_id()
    try:
        os.setpriority(os.PRIO_PROCESS, tid, 1)
        os.setpriority(os.PRIO_PROCESS, tid, 0)
    except OSError:
        return False
    return True


@pytest.mark.skipif(not _can_raise_priority(), reason="raising a priority needs root here")
def test_a_plan_the_tick_waits_for_runs_at_normal_priority_until_the_next() -> None:
    """wait(needed=True) on unfinished work raises it to nice 0; the next submit runs at 19."""
    planner = Planner("planner-test-raise")
    release = threading.Event()
    seen: list[int] = []

    def blocked_plan() -> None:
        release.wait(timeout=10)
        seen.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))

    def next_plan() -> None:
        seen.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))

    try:
        planner.submit(blocked_plan)
        waiter = threading.Thread(target=planner.wait, kwargs={"needed": True})
        waiter.start()
        # the waiter raises the planner's priority before it blocks; release the plan then
        tid = planner._tid[0]
        deadline = time.monotonic() + 10.0
        while os.getpriority(os.PRIO_PROCESS, tid) != 0 and time.monotonic() < deadline:
            time.sleep(0.005)  # polling the nice value another thread sets
        release.set()
        waiter.join(timeout=10)
        planner.submit(next_plan)
        planner.wait()  # not needed: no raise
    finally:
        release.set()
        planner.close()
    assert seen == [0, 19]


def test_a_robot_process_hands_the_gil_over_within_half_a_millisecond(monkeypatch) -> None:
    """`swarm robot` lowers the GIL's switch interval before anything starts: the planner
    thread holds the GIL for whole plans, and the next tick's sensors callback waited up to
    CPython's default 5 ms for it (docs/decisions.md)."""
    import agents.robot as robot

    seen: dict[str, float] = {}

    class Stub:
        def __init__(self, *args: object) -> None:
            seen["interval"] = sys.getswitchinterval()

        def request_stop(self) -> None:
            pass

        def run(self) -> int:
            return 0

    before = sys.getswitchinterval()
    monkeypatch.setattr(robot, "RobotProcess", Stub)
    monkeypatch.setattr(robot, "install_stop_handlers", lambda stop: None)
    try:
        assert robot.run_robot(1, None) == 0  # type: ignore[arg-type]
    finally:
        sys.setswitchinterval(before)
    assert seen["interval"] == pytest.approx(robot.GIL_SWITCH_S)
    assert robot.GIL_SWITCH_S < 0.005 / 4
