"""Child processes: each in its own process group, ended by the PID we hold (never by name)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from pathlib import Path

TERM_GRACE_S = 5.0  # [s] after SIGTERM before SIGKILL


def spawn(cmd: list[str], log_path: Path | None) -> subprocess.Popen:
    """Start `cmd` in its own process group, its output to `log_path` (or nowhere)."""
    log = log_path.open("wb") if log_path is not None else None
    try:
        return subprocess.Popen(
            cmd,
            stdout=log if log is not None else subprocess.DEVNULL,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
    finally:
        if log is not None:
            log.close()


def end_process(proc: subprocess.Popen, grace_s: float = TERM_GRACE_S) -> None:
    """SIGTERM (and SIGCONT, in case it is frozen), then SIGKILL: by the PID we hold."""
    if proc.poll() is not None:
        return
    for sig in (signal.SIGCONT, signal.SIGTERM):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
    try:
        proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=grace_s)
