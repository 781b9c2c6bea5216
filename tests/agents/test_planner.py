"""The leader's after-command work runs on a thread of its own at the lowest priority."""

from __future__ import annotations

import os
import sys
import threading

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
