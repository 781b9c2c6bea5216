"""Waiting on a world's run folder from a fault test: its checkpoint's tick, polled."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import pytest

from sim_world.world import ResumeError, read_checkpoint


def wait_for(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Until `predicate()` holds; the test fails after `timeout_s` naming `what`."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.05)  # polling a file the world writes


def checkpoint_tick(run: Path) -> int:
    """The tick of the run folder's newest whole checkpoint, -1 before the first."""
    try:
        return int(read_checkpoint(run)["sim"]["tick"])
    except (ResumeError, KeyError):
        return -1
