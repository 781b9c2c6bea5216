"""The recording's helper process (`RecordingWorker`): what the world hands it ends up in the
file, whatever happens to the world; the world's tick never waits for it.

Each test drives a real child (``python -m sim_world.recording_worker``) with ticks of a real
`WorldSim`, and reads the file back with rerun's reader.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rerun.chunk", reason="rerun-sdk (the viz extra) is not installed")

from sim_world import recording_worker
from sim_world.physics import WorldSim
from sim_world.recording import RRD_NAME
from sim_world.recording_worker import RecordingWorker
from tests.integration.test_recording import read_recording, with_field
from tests.support.inprocess import driving_sim

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
EVENT_TIMEOUT_S = 30.0  # [s] wall clock for a process to reach a state or end


def _sim(name: str = "open-field") -> tuple[WorldSim, object]:
    return driving_sim(name, (2.0, 2.5))


def _wait_until(predicate, what: str, timeout_s: float = EVENT_TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)  # polling a state another process reaches


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _robot_rows(rrd: Path) -> list[dict]:
    return with_field(read_recording(rrd)["/world/robots"], "Points2D:positions")


def test_the_writer_records_every_tick_the_world_hands_it(tmp_path: Path) -> None:
    sim, sc = _sim()
    worker = RecordingWorker.start(sc, tmp_path, all_scans=True)
    assert worker is not None
    poses = []
    for _ in range(30):
        result = sim.step()
        worker.tick(sim, None, set(sc.mission.nrids), result.scans)
        poses.append(sim.poses[:, :2].copy())
    worker.close("test over")
    assert worker.proc.returncode == 0
    rows = _robot_rows(tmp_path / RRD_NAME)
    assert [r["tick"] for r in rows] == list(range(1, 31))
    for row, xy in zip(rows, poses, strict=True):
        np.testing.assert_allclose(np.array(row["Points2D:positions"]), xy, atol=1e-5)
    got = read_recording(tmp_path / RRD_NAME)
    for n in sc.mission.nrids:
        assert len(with_field(got[f"/world/lidar/{n}"], "Points2D:positions")) == 30
    assert any("run ended: test over" in r["TextLog:text"][0] for r in got["/log"])


KILLED_WORLD = """
import os, signal, sys
import numpy as np
sys.path.insert(0, {root!r})
from tests.integration.test_recording_worker import _sim
from sim_world.recording_worker import RecordingWorker
sim, sc = _sim()
worker = RecordingWorker.start(sc, {out!r})
print(worker.proc.pid, flush=True)
for _ in range({ticks}):
    result = sim.step()
    worker.tick(sim, None, set(sc.mission.nrids), result.scans)
os.set_blocking(worker._fd, True)
while worker._pending:
    worker._flush()
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_world_killed_mid_run_leaves_every_tick_it_sent(tmp_path: Path) -> None:
    ticks = 40
    script = KILLED_WORLD.format(root=str(ROOT), out=str(tmp_path), ticks=ticks)
    world = subprocess.Popen(
        [sys.executable, "-c", script], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    writer_pid = None
    try:
        writer_pid = int(world.stdout.readline())
        assert world.wait(timeout=EVENT_TIMEOUT_S) == -signal.SIGKILL
        _wait_until(lambda: _gone(writer_pid), "the writer to finish after its world died")
    finally:
        if world.poll() is None:
            world.kill()
            world.wait()
        if writer_pid is not None and not _gone(writer_pid):
            os.kill(writer_pid, signal.SIGKILL)
    rows = _robot_rows(tmp_path / RRD_NAME)
    assert [r["tick"] for r in rows] == list(range(1, ticks + 1))
    log = read_recording(tmp_path / RRD_NAME)["/log"]
    assert any("the world stopped sending" in r["TextLog:text"][0] for r in log)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SCHED_IDLE is Linux's")
def test_the_writer_runs_idle_and_outlives_the_stop_signals_of_its_group(tmp_path: Path) -> None:
    sim, sc = _sim()
    worker = RecordingWorker.start(sc, tmp_path)
    assert worker is not None
    pid = worker.proc.pid
    try:
        _wait_until(lambda: os.sched_getscheduler(pid) == os.SCHED_IDLE, "SCHED_IDLE")
        for sig in (signal.SIGINT, signal.SIGTERM):
            os.kill(pid, sig)  # what `swarm up` sends the world's process group
        for _ in range(10):
            result = sim.step()
            worker.tick(sim, None, set(sc.mission.nrids), result.scans)
        assert worker.proc.poll() is None
        worker.close("test over")
    finally:
        if worker.proc.poll() is None:
            worker.proc.kill()
            worker.proc.wait()
    assert worker.proc.returncode == 0
    assert len(_robot_rows(tmp_path / RRD_NAME)) == 10


def test_a_dead_writer_turns_the_recording_off_and_the_world_goes_on(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    sim, sc = _sim()
    worker = RecordingWorker.start(sc, tmp_path)
    assert worker is not None
    worker.proc.kill()
    worker.proc.wait()
    for _ in range(5):  # a broken pipe: logged once, never raised
        result = sim.step()
        worker.tick(sim, None, set(sc.mission.nrids), result.scans)
    worker.close("test over")
    assert "recording is off" in caplog.text
    assert worker.proc.returncode == -signal.SIGKILL


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SIGSTOP semantics")
def test_the_tick_never_waits_for_a_writer_that_falls_behind(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A frozen writer: frames wait in memory up to the bound, then ticks are dropped and
    counted; no tick blocks (a blocking write would hang here until pytest-timeout)."""
    monkeypatch.setattr(recording_worker, "MAX_PENDING_BYTES", 256 << 10)
    sim, sc = _sim()
    worker = RecordingWorker.start(sc, tmp_path, all_scans=True)
    assert worker is not None
    try:
        os.kill(worker.proc.pid, signal.SIGSTOP)
        sent = 400  # ~8 kB a tick with every robot's scan: well over the pipe and the bound
        for _ in range(sent):
            result = sim.step()
            worker.tick(sim, None, set(sc.mission.nrids), result.scans)
        assert worker.dropped_ticks > 0
        os.kill(worker.proc.pid, signal.SIGCONT)
        worker.close("test over")
    finally:
        if worker.proc.poll() is None:
            os.kill(worker.proc.pid, signal.SIGCONT)
            worker.proc.kill()
            worker.proc.wait()
    rows = _robot_rows(tmp_path / RRD_NAME)
    assert len(rows) == sent - worker.dropped_ticks
    assert [r["tick"] for r in rows] == list(range(1, len(rows) + 1))  # the first ones, in order
