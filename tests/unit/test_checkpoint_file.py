"""The world's checkpoint file is the old state or the new one, never a mix (CheckpointFile)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_world.world import PAGE_BYTES, CheckpointFile

ROOT = Path(__file__).resolve().parents[2]


def _state(k: int, size: int) -> bytes:
    return json.dumps({"tick": k, "pad": "x" * size}).encode()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 3 * PAGE_BYTES), min_size=1, max_size=12))
def test_the_file_always_holds_exactly_the_last_state(tmp_path_factory, sizes):
    path = tmp_path_factory.mktemp("ck") / "checkpoint.json"
    f = CheckpointFile(path)
    for k, size in enumerate(sizes):
        f.write(_state(k, size))
        assert json.loads(path.read_text()) == {"tick": k, "pad": "x" * size}
    f.close()
    assert json.loads(path.read_text())["tick"] == len(sizes) - 1


def test_small_states_are_rewritten_in_place(tmp_path):
    path = tmp_path / "checkpoint.json"
    f = CheckpointFile(path)
    f.write(_state(0, 100))
    inode = path.stat().st_ino
    f.write(_state(1, 10))
    assert path.stat().st_ino == inode  # no new file: no rename
    f.write(_state(2, 2 * PAGE_BYTES))  # too large for one write: aside, then renamed over
    assert path.stat().st_ino != inode
    assert json.loads(path.read_text())["tick"] == 2
    f.close()


WRITER = r"""
import json, sys
from pathlib import Path
from sim_world.world import CheckpointFile
f = CheckpointFile(Path(sys.argv[1]))
k = 0
while True:
    k += 1
    f.write(json.dumps({"tick": k, "pad": "x" * (k * 37 % 3000)}).encode())
"""


@pytest.mark.timeout(120)
def test_a_writer_killed_at_any_instant_leaves_a_whole_state(tmp_path):
    path = tmp_path / "checkpoint.json"
    for attempt in range(10):
        path.unlink(missing_ok=True)
        writer = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], cwd=ROOT)
        try:
            deadline = time.monotonic() + 30
            while True:  # until the writer is well into its loop
                try:
                    if json.loads(path.read_text())["tick"] > 500 * (attempt + 1):
                        break
                except (OSError, ValueError, KeyError):
                    pass  # not written yet, or read while being rewritten
                assert time.monotonic() < deadline, "the writer did not get going"
                assert writer.poll() is None, "the writer died"
            os.kill(writer.pid, signal.SIGKILL)
        finally:
            writer.kill()
            writer.wait(10)
        state = json.loads(path.read_text())  # whole, after a SIGKILL mid-loop
        assert len(state["pad"]) == state["tick"] * 37 % 3000
