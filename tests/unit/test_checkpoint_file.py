"""The world's checkpoint is the old state or the new one, never a mix (CheckpointFile)."""

from __future__ import annotations

import base64
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_world.world import (
    CHECKPOINT_SLOTS,
    CheckpointFile,
    HistoryLog,
    ResumeError,
    _CheckpointCache,
    read_checkpoint,
    read_history,
)
from swarm.messages import EventMsg, FormationMsg, decode
from tests.unit.test_messages import EXAMPLES

ROOT = Path(__file__).resolve().parents[2]


def _state(k: int, size: int) -> bytes:
    return json.dumps({"tick": k, "pad": "x" * size}).encode()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 20_000), min_size=1, max_size=12))
def test_the_newest_whole_state_is_always_the_last_written(tmp_path_factory, sizes):
    run = tmp_path_factory.mktemp("ck")
    f = CheckpointFile(run)
    for k, size in enumerate(sizes):
        f.write(_state(k, size))
        assert read_checkpoint(run) == {"tick": k, "pad": "x" * size}
    f.close()
    assert read_checkpoint(run)["tick"] == len(sizes) - 1


def test_both_slots_are_rewritten_in_place_whatever_the_size(tmp_path):
    f = CheckpointFile(tmp_path)
    f.write(_state(0, 100))
    f.write(_state(1, 100))
    inodes = [(tmp_path / name).stat().st_ino for name in CHECKPOINT_SLOTS]
    for k, size in enumerate([10, 50_000, 3, 200_000], start=2):  # shrink and grow
        f.write(_state(k, size))
        assert read_checkpoint(tmp_path) == {"tick": k, "pad": "x" * size}
    assert [(tmp_path / name).stat().st_ino for name in CHECKPOINT_SLOTS] == inodes
    f.close()
    # each slot is JSON a person (or jq) can read
    for name in CHECKPOINT_SLOTS:
        slot = json.loads((tmp_path / name).read_text())
        assert set(slot) == {"seq", "crc32", "state"}


def test_a_torn_slot_falls_back_to_the_other(tmp_path):
    def slots() -> list[bytes]:
        return [(tmp_path / name).read_bytes() for name in CHECKPOINT_SLOTS]

    f = CheckpointFile(tmp_path)
    f.write(json.dumps({"tick": 1, "pad": "a" * 9000}).encode())
    f.write(json.dumps({"tick": 2, "pad": "b" * 9000}).encode())
    before = slots()
    f.write(json.dumps({"tick": 3, "pad": "c" * 9000}).encode())  # over tick 1's slot
    f.close()
    after = slots()
    torn = next(i for i in (0, 1) if after[i] != before[i])
    # the write of tick 3 cut after its first page: new head, old tail
    (tmp_path / CHECKPOINT_SLOTS[torn]).write_bytes(after[torn][:4096] + before[torn][4096:])
    assert read_checkpoint(tmp_path)["tick"] == 2
    (tmp_path / CHECKPOINT_SLOTS[torn]).write_bytes(after[torn][:100])  # cut short
    assert read_checkpoint(tmp_path)["tick"] == 2


def test_no_whole_slot_is_a_resume_error_naming_the_folder(tmp_path):
    with pytest.raises(ResumeError, match=str(tmp_path)):
        read_checkpoint(tmp_path)
    (tmp_path / CHECKPOINT_SLOTS[0]).write_text('{"seq":1,"crc32":0,"state":{}}')
    with pytest.raises(ResumeError, match="no whole checkpoint"):
        read_checkpoint(tmp_path)


WRITER = r"""
import json, sys
from pathlib import Path
from sim_world.world import CheckpointFile
f = CheckpointFile(Path(sys.argv[1]))
k = 0
while True:
    k += 1
    f.write(json.dumps({"tick": k, "pad": "x" * (k * 7919 % 60000)}).encode())
"""


@pytest.mark.timeout(120)
def test_a_writer_killed_at_any_instant_leaves_a_whole_state(tmp_path):
    for attempt in range(10):
        run = tmp_path / f"run{attempt}"
        run.mkdir()
        writer = subprocess.Popen([sys.executable, "-c", WRITER, str(run)], cwd=ROOT)
        try:
            deadline = time.monotonic() + 30
            while True:  # until the writer is well into its loop
                try:
                    if read_checkpoint(run)["tick"] > 200 * (attempt + 1):
                        break
                except ResumeError:
                    pass  # not written yet
                assert time.monotonic() < deadline, "the writer did not get going"
                assert writer.poll() is None, "the writer died"
            os.kill(writer.pid, signal.SIGKILL)
        finally:
            writer.kill()
            writer.wait(10)
        state = read_checkpoint(run)  # whole, after a SIGKILL mid-loop
        assert len(state["pad"]) == state["tick"] * 7919 % 60000


_EVENTS = st.lists(
    st.builds(
        EventMsg,
        st.floats(0, 1e4, allow_nan=False),
        st.sampled_from(["world", "robot/1", "launcher"]),
        st.sampled_from(["strategy", "collision", "rejected"]),
        st.text(max_size=40),
    ),
    max_size=30,
)


@settings(max_examples=60, deadline=None)
@given(st.lists(_EVENTS, min_size=1, max_size=6), st.integers(1, 40))
def test_the_cached_events_are_the_last_events_as_json(batches, keep):
    """_CheckpointCache.list_json serialises each event once, yet always equals encoding the
    whole tail afresh, also when the list is replaced (a restore), and one list's cache never
    answers for another's."""
    cache = _CheckpointCache()
    events: list[EventMsg] = []
    modes: list[dict] = []
    for k, batch in enumerate(batches):
        if k == 3:
            events = list(events[:2])  # a restored world: a new, shorter list
        events.extend(batch)
        modes.append({"t": float(k), "sigma": k % 4})
        got = cache.list_json("events", events, vars, keep)
        assert json.loads(got) == [vars(e) for e in events[-keep:]]
        assert json.loads(cache.list_json("modes", modes)) == modes


def test_the_formation_is_encoded_again_only_when_it_changes():
    cache = _CheckpointCache()
    a = EXAMPLES[FormationMsg]
    b = replace(a, epoch=2, sigma=1)
    assert cache.formation_b64(None) is None
    first = cache.formation_b64(a)
    assert decode(FormationMsg, base64.b64decode(first)) == a
    assert cache.formation_b64(a) is first
    assert decode(FormationMsg, base64.b64decode(cache.formation_b64(b))) == b


def _recorder_with_ticks(ticks: int):

    from sim_world.report import RunRecorder
    from tests.support.inprocess import driving_sim

    sim, sc = driving_sim("open-field", (1.0, 1.5))
    m = sc.mission
    recorder = RunRecorder(sc, Path("unused"))
    steps = []

    def step(k: int) -> None:
        for _ in range(k):
            sim.step()
            recorder.tick(sim, None, set(m.nrids) - {3})
            steps.append(sim.t)

    step(ticks)
    return recorder, step, steps


def test_the_history_is_appended_tick_by_tick_and_read_back_whole(tmp_path):
    import numpy as np

    recorder, step, times = _recorder_with_ticks(7)
    log = HistoryLog(tmp_path / "h.f64")
    log.append(recorder)
    step(5)
    log.append(recorder)
    log.append(recorder)  # nothing new: nothing written
    log.close()
    rows = read_history(tmp_path / "h.f64", recorder.row_width, times[-1])
    np.testing.assert_array_equal(rows, recorder.history_rows(0))
    again, _, _ = _recorder_with_ticks(0)
    again.restore_history(rows)
    np.testing.assert_array_equal(again.history_rows(0), rows)
    assert again.sigmas == recorder.sigmas and again.times == recorder.times
    np.testing.assert_array_equal(np.array(again.alive_hist), np.array(recorder.alive_hist))
    # up to a time: the rows after it are left out
    assert len(read_history(tmp_path / "h.f64", recorder.row_width, times[3])) == 4


def test_a_torn_row_is_ignored_and_a_resume_truncates_what_came_after(tmp_path):
    recorder, _, times = _recorder_with_ticks(6)
    path = tmp_path / "h.f64"
    log = HistoryLog(path)
    log.append(recorder)
    log.close()
    with open(path, "ab") as f:
        f.write(b"\x01" * 13)  # a row torn by a kill
    assert len(read_history(path, recorder.row_width, 1e9)) == 6
    # a world resumed at the 4th tick keeps 4 rows and appends after them
    kept = read_history(path, recorder.row_width, times[3])
    resumed = HistoryLog(path, keep_rows=len(kept))
    shorter, step2, _ = _recorder_with_ticks(0)
    shorter.restore_history(kept)
    step2(2)
    resumed.append(shorter)
    resumed.close()
    assert len(read_history(path, recorder.row_width, 1e9)) == 6
    with pytest.raises(ResumeError, match="history rows of"):
        read_history(path, recorder.row_width + 5, 1e9)
