"""A robot's stop signal ends its main loop; a stop that hangs dumps every thread's stack."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
WAIT_S = 20.0  # bound on every wait below; none is a sleep

# The child installs the handlers, stops itself with SIGTERM, then either exits (a clean stop)
# or blocks on stdin (a stop that hangs) until the test closes it.
CHILD = """
import os, signal, sys, threading
from agents.robot import install_stop_handlers
stop = threading.Event()
install_stop_handlers(stop.set, trace_after_s=0.2)
os.kill(os.getpid(), signal.SIGTERM)
assert stop.wait(10), "SIGTERM did not set the stop event"
print("stop set", flush=True)
if sys.argv[1] == "hang":
    sys.stdin.read()
"""


def _start(mode: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, mode],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.timeout(60)
def test_a_clean_stop_prints_no_stacks() -> None:
    proc = _start("exit")
    try:
        out, err = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert out == "stop set\n"
    assert "most recent call first" not in err


@pytest.mark.timeout(60)
def test_a_stop_that_hangs_says_where() -> None:
    proc = _start("hang")
    dumped = threading.Event()
    err_lines: list[str] = []

    def read_stderr() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            err_lines.append(line)
            if "<string>" in line:  # the main thread's frame in the child's script
                dumped.set()

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline() == "stop set\n"
        assert dumped.wait(WAIT_S), "".join(err_lines)
        proc.stdin.close()  # the hang ends
        assert proc.wait(timeout=WAIT_S) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(timeout=WAIT_S)
    text = "".join(err_lines)
    assert text.startswith("Timeout (0:00:00.2"), text  # faulthandler's own header
    assert "most recent call first" in text


# The shape of the CPython 3.11 bug: a signal lands during SimpleQueue.get(timeout) and its
# handler returns after the get's deadline; the get then waited for the next put forever.
WAKE_CHILD = """
import queue, signal, sys, time
from agents.robot import RobotProcess
from swarm.transport import ZenohOptions
proc = RobotProcess(1, ZenohOptions())
def handler(*_):
    t = time.monotonic()
    while time.monotonic() - t < 0.1:  # past the get's 50 ms deadline
        pass
    if sys.argv[1] == "request_stop":
        proc.request_stop()
    else:
        proc.stop.set()
signal.signal(signal.SIGALRM, handler)
signal.setitimer(signal.ITIMER_REAL, 0.01)
try:
    got = proc.inbox.sensors.get(timeout=0.05)
except queue.Empty:
    got = "empty"
print(f"woken: {got} {proc.stop.is_set()}", flush=True)
"""


@pytest.mark.timeout(60)
@pytest.mark.parametrize("how", ["request_stop", "stop_event_only"])
def test_request_stop_wakes_a_sensors_wait_that_a_signal_interrupted(how: str) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", WAKE_CHILD, how],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        out, err = proc.communicate(timeout=5.0)  # a hang, not a slow machine, exceeds it
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    if how == "request_stop":
        assert out == "woken: None True\n", err
    elif sys.version_info < (3, 13):  # the bug this works around: the get never returns
        assert proc.returncode == -9 and out == "", (out, err)
    else:  # SimpleQueue rewritten in 3.13: the get times out as it should
        assert out == "woken: empty True\n", err
