"""Helpers for tests that run real missions: real processes over real Zenoh sessions."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class UpResult:
    returncode: int
    report: dict
    out: Path
    stdout: str

    def sigmas(self) -> list[int]:
        """σ of each mode change, consecutive repeats collapsed."""
        seq: list[int] = []
        for m in self.report["modes"]:
            if not seq or seq[-1] != m["sigma"]:
                seq.append(m["sigma"])
        return seq

    def events(self) -> list[dict]:
        path = self.out / "events.jsonl"
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _kill_children(out: Path) -> None:
    """End whatever a failed launcher started, by the PIDs it recorded (never by name).

    Only called while those children may still run (the launcher was killed or hung), so the
    process groups are still theirs."""
    pids = out / "pids.json"
    if not pids.exists():
        return
    for name, pid in json.loads(pids.read_text()).items():
        if name == "launcher":
            continue
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(pid, signal.SIGKILL)


def run_up(out: Path, *args: str, timeout_s: float = 240.0, quiet: bool = True) -> UpResult:
    """Run `swarm up ... --out OUT [--quiet]` to its end; clean up on any failure."""
    cmd = [sys.executable, "-m", "launcher.cli", "up", "--out", str(out), *args]
    if quiet:
        cmd.append("--quiet")
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        stdout, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            stdout, _ = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            stdout, _ = proc.communicate()
        _kill_children(out)
        pytest.fail(f"swarm up did not finish within {timeout_s} s:\n{stdout[-3000:]}")
    finally:
        if proc.poll() is None:  # an exception above: the launcher could not clean up
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            _kill_children(out)
    report_path = out / "report.json"
    assert report_path.exists(), f"no report.json; launcher said:\n{stdout[-3000:]}"
    return UpResult(proc.returncode, json.loads(report_path.read_text()), out, stdout)
