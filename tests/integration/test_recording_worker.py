"""The recording's helper process (`RecordingWorker`): what the world hands it ends up in the
file, whatever happens to the world; the world's tick never waits for it.

Each test drives a real child (``python -m sim_world.recording_worker``) with ticks of a real
`WorldSim`, and reads the file back with rerun's reader.
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rerun.chunk", reason="rerun-sdk (the viz extra) is not installed")

from sim_world import recording_worker
from sim_world.physics import WorldSim
from sim_world.recording import RRD_NAME
from sim_world.recording_worker import RecordingWorker
from swarm.transport import free_tcp_port
from tests.integration.test_recording import read_recording, with_field
from tests.support.inprocess import driving_sim

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
EVENT_TIMEOUT_S = 30.0  # [s] wall clock for a process to reach a state or end
_HEADER_SIZE = recording_worker._HEADER.size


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


def _send_ticks(worker: RecordingWorker, sim: WorldSim, sc, n: int) -> None:
    """Step `sim` n times and hand each step to `worker`, every robot live."""
    for _ in range(n):
        result = sim.step()
        worker.tick(sim, None, set(sc.mission.nrids), result.scans)


def _kill_if_running(worker: RecordingWorker) -> None:
    if worker.proc.poll() is None:
        worker.proc.kill()
        worker.proc.wait()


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


def test_the_writer_says_when_it_is_ready_and_only_then_runs_idle(tmp_path: Path) -> None:
    """The world waits for READY before its first tick: by then the child has imported what
    it needs and read the opening, at normal priority, and has gone idle."""
    sim, sc = _sim()
    worker = RecordingWorker.start(sc, tmp_path)
    assert worker is not None
    try:
        assert worker.wait_ready(EVENT_TIMEOUT_S)
        if sys.platform.startswith("linux"):
            assert os.sched_getscheduler(worker.proc.pid) == os.SCHED_IDLE
        assert worker.wait_ready(EVENT_TIMEOUT_S) is False  # once: it says so only once
        _send_ticks(worker, sim, sc, 5)
        worker.close("test over")
    finally:
        _kill_if_running(worker)
    assert worker.proc.returncode == 0
    assert len(_robot_rows(tmp_path / RRD_NAME)) == 5


def test_a_writer_that_dies_before_it_is_ready_is_not_waited_for(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    _, sc = _sim()
    worker = RecordingWorker.start(sc, tmp_path)
    assert worker is not None
    worker.proc.kill()
    worker.proc.wait()
    assert worker.wait_ready(EVENT_TIMEOUT_S) is False
    assert "exited before it was ready" in caplog.text  # its end, not the timeout
    worker.close("test over")  # from here on, any dead writer (the test below)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SIGSTOP semantics")
def test_a_writer_not_ready_in_time_is_waited_for_no_longer(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    sim, sc = _sim()
    worker = RecordingWorker.start(sc, tmp_path)
    assert worker is not None
    os.kill(worker.proc.pid, signal.SIGSTOP)  # frozen before it could say READY
    try:
        assert worker.wait_ready(0.2) is False
        assert "not ready after" in caplog.text
        _send_ticks(worker, sim, sc, 5)  # the frames wait in the pipe meanwhile
    finally:
        os.kill(worker.proc.pid, signal.SIGCONT)
    try:
        worker.close("test over")
    finally:
        _kill_if_running(worker)
    assert worker.proc.returncode == 0
    assert len(_robot_rows(tmp_path / RRD_NAME)) == 5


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
        _send_ticks(worker, sim, sc, 10)
        assert worker.proc.poll() is None
        worker.close("test over")
    finally:
        _kill_if_running(worker)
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


def _spooled_bytes(pid: int, out_dir: Path) -> int | None:
    """Size of the writer's spool (its anonymous file in `out_dir`), None if it has none."""
    fd_dir = Path(f"/proc/{pid}/fd")
    for fd in fd_dir.iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith(str(out_dir)) and target.endswith("(deleted)"):
            return os.stat(fd).st_size
    return None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_without_a_viewer_the_writer_spools_every_frame_until_the_run_ends(
    tmp_path: Path,
) -> None:
    """rerun's work waits for the end of the run: meanwhile every byte the world sent after
    the opening sits in an anonymous file, and the recording is whole after `close`."""
    sim, sc = _sim()
    worker = RecordingWorker.start(sc, tmp_path)
    assert worker is not None
    try:
        sent = 0  # bytes after the opening
        real_send = worker._send

        def counting_send(obj: object) -> None:
            nonlocal sent
            real_send(obj)
            sent += _HEADER_SIZE + len(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))

        worker._send = counting_send  # type: ignore[method-assign]
        _send_ticks(worker, sim, sc, 25)
        assert sent > 0
        _wait_until(
            lambda: _spooled_bytes(worker.proc.pid, tmp_path) == sent and not worker._pending,
            f"the {sent} bytes sent after the opening in the writer's spool",
        )
        worker.close("test over")
    finally:
        _kill_if_running(worker)
    assert worker.proc.returncode == 0
    assert [r["tick"] for r in _robot_rows(tmp_path / RRD_NAME)] == list(range(1, 26))
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith("tmp")]  # no leftover


def test_with_a_live_viewer_the_writer_converts_frames_as_they_come(tmp_path: Path) -> None:
    import rerun as rr

    sim, sc = _sim()
    # a viewer's endpoint on loopback (the stream only owns the server)
    server = rr.RecordingStream("swarm-test-viewer")
    url = rr.serve_grpc(grpc_port=free_tcp_port(), recording=server)
    worker = RecordingWorker.start(sc, tmp_path, viewer_url=url)
    assert worker is not None
    try:
        _send_ticks(worker, sim, sc, 20)

        def in_file() -> bool:
            try:
                with warnings.catch_warnings():  # a file being written has no footer yet
                    warnings.simplefilter("ignore")
                    return len(_robot_rows(tmp_path / RRD_NAME)) >= 1
            except Exception:  # the file is being written: not readable yet
                return False

        _wait_until(in_file, "ticks in run.rrd while the world still sends")
        assert _spooled_bytes(worker.proc.pid, tmp_path) is None
        worker.close("test over")
    finally:
        _kill_if_running(worker)
    assert worker.proc.returncode == 0
    assert [r["tick"] for r in _robot_rows(tmp_path / RRD_NAME)] == list(range(1, 21))


def test_a_tick_frame_crosses_the_pipe_exactly(tmp_path: Path) -> None:
    """A frame pickles its arrays as their bytes: every value comes back, bit for bit."""
    from swarm.messages import EventMsg, FormationMsg
    from tests.unit.test_messages import EXAMPLES

    sim, _ = _sim()
    result = sim.step()
    frame = recording_worker.TickFrame(
        sim.tick,
        sim.t,
        sim.poses,
        sim.alive,
        EXAMPLES[FormationMsg],
        frozenset({1, 3}),
        {0: result.scans[0].astype(np.float32), 2: result.scans[2].astype(np.float32)},
        (EventMsg(0.1, "world", "collision", "robot 1 hit an obstacle"),),
    )
    back = pickle.loads(pickle.dumps(frame, protocol=pickle.HIGHEST_PROTOCOL))
    assert (back.tick, back.t, back.formation, back.live, back.events) == (
        frame.tick,
        frame.t,
        frame.formation,
        frame.live,
        frame.events,
    )
    assert back.poses.dtype == np.float64 and back.poses.tobytes() == sim.poses.tobytes()
    assert back.alive.dtype == np.bool_ and back.alive.tolist() == sim.alive.tolist()
    assert sorted(back.scans) == [0, 2]
    for i in (0, 2):
        assert back.scans[i].dtype == np.float32
        assert back.scans[i].tobytes() == frame.scans[i].tobytes()
    assert not back.poses.flags.writeable  # the child only reads them


class _Chunks:
    """A stream whose `read1` returns the given chunks, then the end."""

    def __init__(self, chunks: list[bytes]) -> None:
        self.chunks = list(chunks)

    def read1(self, _n: int) -> bytes:
        return self.chunks.pop(0) if self.chunks else b""

    read = read1


def test_the_spool_pauses_only_once_the_pipe_is_empty(tmp_path: Path) -> None:
    """After a read that emptied the pipe (less than a chunk) the child sleeps, so the world's
    frames gather instead of waking it at every tick; after a full chunk (more may be
    waiting) it reads on at once; every byte is copied either way."""
    full = b"f" * recording_worker.SPOOL_CHUNK
    chunks = [b"a" * 10, full, full, b"b" * 7, b"c" * 3]
    slept: list[float] = []
    with open(tmp_path / "spool", "w+b", buffering=0) as spool:
        recording_worker._spool(_Chunks(chunks), spool, sleep=slept.append)  # type: ignore[arg-type]
        assert spool.read() == b"".join(chunks)
    # after the 10, 7 and 3 bytes: three pauses; none after the two full chunks
    assert slept == [recording_worker.SPOOL_PAUSE_S] * 3


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="F_SETPIPE_SZ is Linux's")
def test_the_pipe_to_the_writer_holds_many_pauses_of_frames(tmp_path: Path) -> None:
    """The pipe is enlarged (where the system allows it): frames written while the child
    pauses wait there, not in the world's memory."""
    import fcntl

    _, sc = _sim()
    worker = RecordingWorker.start(sc, tmp_path)
    assert worker is not None
    try:
        size = fcntl.fcntl(worker._fd, fcntl.F_GETPIPE_SZ)
        limit = int(Path("/proc/sys/fs/pipe-max-size").read_text())
        assert size >= min(recording_worker.PIPE_BYTES, limit)
        worker.close("test over")
    finally:
        _kill_if_running(worker)
    assert worker.proc.returncode == 0
