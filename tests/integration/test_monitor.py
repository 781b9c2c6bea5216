"""`swarm monitor --once` against a running mission: every robot listed, a killed one marked.

The world and the robots are started here with the flags `swarm up` uses, the world in
realtime so that the mission outlasts the test; one robot is SIGKILLed by the PID we hold.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm.transport import free_tcp_port, local_robot_args

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
EVENT_TIMEOUT_S = 30.0  # [s] wall clock for the monitor to show what we wait for
MONITOR_TIMEOUT_S = 20.0  # [s] wall clock for one `swarm monitor --once`
NRIDS = (1, 2, 3, 4, 5)  # open-field
KILLED = 3


def swarm(*args: str) -> list[str]:
    return [sys.executable, "-m", "launcher.cli", *args]


def start(cmd: list[str], log: Path) -> subprocess.Popen:
    with log.open("wb") as out:
        return subprocess.Popen(
            cmd, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )


def end(proc: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL, the process group of a child we started (by its PID)."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def states(output: str) -> dict[int, str]:
    """nRID -> state column of the monitor's robot table."""
    out = {}
    for line in output.splitlines():
        cells = [c.strip() for c in line.split("│")]
        cells = [c for c in cells if c]
        if len(cells) >= 2 and cells[0].isdigit():
            out[int(cells[0])] = cells[-1]
    return out


def monitor_until(endpoint: str, want, what: str) -> str:
    """Run `swarm monitor --once` until `want(states, output)` holds; returns that output."""
    deadline = time.monotonic() + EVENT_TIMEOUT_S
    last = ""
    while time.monotonic() < deadline:
        proc = subprocess.run(
            swarm(
                "monitor", "--once", "--connect", endpoint, "--listen", "tcp/127.0.0.1:0",
                "--no-multicast", "--swarm-id", "default",
            ),
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=MONITOR_TIMEOUT_S,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        last = proc.stdout
        if want(states(last), last):
            return last
    raise AssertionError(f"the monitor never showed {what}; last output:\n{last}")


def test_monitor_lists_every_robot_and_marks_a_killed_one(tmp_path: Path) -> None:
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    common = ["--swarm-id", "default", "--no-multicast", "--lease-ms", "1000"]
    procs: dict[str, subprocess.Popen] = {}
    try:
        procs["world"] = start(
            swarm(
                "world", "--scenario", "open-field", "--out", str(tmp_path), "--listen", endpoint,
                "--realtime", "--no-record", *common,
            ),
            tmp_path / "world.log",
        )  # fmt: skip
        for n in NRIDS:
            procs[f"robot{n}"] = start(
                swarm("robot", "--nrid", str(n), *local_robot_args(port), *common),
                tmp_path / f"robot{n}.log",
            )
        monitor_until(
            endpoint,
            lambda s, out: all(s.get(n) == "ok" for n in NRIDS) and "formation: leader 1" in out,
            "every robot ok and the formation led by robot 1",
        )

        robot = procs[f"robot{KILLED}"]
        os.killpg(robot.pid, signal.SIGKILL)
        robot.wait(timeout=10)
        out = monitor_until(
            endpoint,
            lambda s, _out: (
                s.get(KILLED) == "lost" and all(s.get(n) == "ok" for n in NRIDS if n != KILLED)
            ),
            f"robot {KILLED} lost and the others ok",
        )
        assert set(states(out)) == set(NRIDS)
    finally:
        for proc in procs.values():
            end(proc)
