"""The run's recording, written by a helper process off the world's tick (`RecordingWorker`).

Logging one tick into rerun costs the world's main thread about 0.4 ms
(`benchmarks/bench_recording.py`), a tenth of a lockstep tick, and it sits on the critical
path: the robots wait for the next sensors meanwhile. So the world hands each tick to a child
process instead, as one pickled frame on a pipe (`TickFrame`: the poses, who is alive, the
formation state when it changed, the scans the recording shows, the new events), and goes on.

The child (``python -m sim_world.recording_worker``) runs under SCHED_IDLE on any CPU. Without
a live viewer it only copies the frames to an anonymous spool file while the run goes on (in
pauses: `_spool`), and imports rerun and turns them into the recording once its input ends
(`child_main`): rerun's work, ~0.6 ms of CPU a tick, and its threads slowed a lockstep run by a
fifth even at SCHED_IDLE on a 2-core machine (time the cores seemed to idle was not free:
docs/decisions.md). With a live viewer (`Opening.viewer_url`) it converts every frame as it
comes, as the viewer needs.

The pipe never blocks the world. A frame the pipe cannot take now waits in memory, and is
handed over at the next tick; beyond MAX_PENDING_BYTES, ticks are left out of the recording and
counted (`dropped_ticks`, in the report's timing). `close` hands over the rest, with the
outcome, and waits for the child to finish the file.

The child says when it is ready (one byte on its stdout, once it has imported what it needs
and read the opening frame), and the world waits for that before its first tick
(`wait_ready`): started at the same moment as the robots, its start-up ran alongside the
first hundred ticks and doubled their round trip (docs/decisions.md, "The recording's helper
is ready before the first tick").

The child runs in a session of its own and ignores SIGINT and SIGTERM: it ends when its input
ends. A world stopped by a signal (`swarm up` signals the world's whole process group) still
closes the recording properly, and a world killed outright still leaves everything it wrote to
the pipe in the file.
"""

from __future__ import annotations

import contextlib
import fcntl
import importlib.util
import logging
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from sim_world.recording import SCAN_EVERY, RunRecording, scanned_robots
from sim_world.scenario import Scenario
from swarm.messages import EventMsg, FormationMsg

log = logging.getLogger("swarm.recording")

READY = b"r"  # what the child writes on its stdout once it can take frames
READY_TIMEOUT_S = 10.0  # [s] the longest the world waits for it before its first tick
MAX_PENDING_BYTES = 64 << 20  # frames held for a child that falls behind; beyond, ticks drop
CLOSE_TIMEOUT_S = 12.0  # [s] for the child to finish the file (`swarm up` waits 15 s in all)
CLOSE_S_PER_TICK = 0.005  # [s] more per tick sent: a deferred child converts them all at the end
SPOOL_CHUNK = 1 << 20  # [bytes] read from the pipe at a time while spooling
# [s] the spooling child waits this long after emptying the pipe: frames gather there instead
# of waking it at every tick (docs/decisions.md, "The recording's child reads the pipe
# 50 times a second")
SPOOL_PAUSE_S = 0.02
PIPE_BYTES = 1 << 20  # [bytes] asked for the pipe (Linux): a pause's frames fit many times
_HEADER = struct.Struct("<I")  # each frame: its length, then the pickle
_SAME = "same"  # TickFrame.formation: unchanged since the previous frame


@dataclass(frozen=True)
class Opening:
    """The first frame: what `RunRecording` is opened with."""

    scenario: Scenario
    out_dir: Path
    all_scans: bool
    viewer_url: str | None


@dataclass(frozen=True)
class TickFrame:
    """One world step as the recording needs it (duck-types `WorldSim` for `RunRecording`)."""

    tick: int
    t: float  # [s]
    poses: np.ndarray  # (N, 3) x, y, theta
    alive: np.ndarray  # (N,) bool
    formation: FormationMsg | str | None  # _SAME: as in the previous frame
    live: frozenset[int]
    scans: dict[int, np.ndarray]  # robot index -> ranges (float32), the rows the recording shows
    events: tuple[EventMsg, ...]  # new since the previous frame

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # The arrays as their bytes: pickling a dataclass of numpy arrays cost ~13 µs a
        # frame warm on the world's core, its bytes and a tuple ~1 µs.
        poses = np.ascontiguousarray(self.poses, dtype=float)
        return (
            _tick_frame,
            (
                self.tick,
                self.t,
                poses.shape[0],
                poses.tobytes(),
                np.ascontiguousarray(self.alive, dtype=bool).tobytes(),
                self.formation,
                tuple(self.live),
                {
                    i: np.ascontiguousarray(r, dtype=np.float32).tobytes()
                    for i, r in self.scans.items()
                },
                self.events,
            ),
        )


def _tick_frame(
    tick: int,
    t: float,
    n: int,
    poses: bytes,
    alive: bytes,
    formation: FormationMsg | str | None,
    live: tuple[int, ...],
    scans: dict[int, bytes],
    events: tuple[EventMsg, ...],
) -> TickFrame:
    """A `TickFrame` from its pickle (`TickFrame.__reduce__`); its arrays are read-only."""
    return TickFrame(
        tick,
        t,
        np.frombuffer(poses, dtype=float).reshape(n, 3),
        np.frombuffer(alive, dtype=bool),
        formation,
        frozenset(live),
        {i: np.frombuffer(b, dtype=np.float32) for i, b in scans.items()},
        events,
    )


@dataclass(frozen=True)
class Closing:
    """The last frame: the outcome and the events not sent yet."""

    outcome: str | None
    events: tuple[EventMsg, ...]


class RecordingWorker:
    """The world's side: same `tick` and `close` as `RunRecording`, never blocking the tick."""

    def __init__(self, proc: subprocess.Popen, scenario: Scenario, all_scans: bool) -> None:
        self.proc = proc
        self._fd = proc.stdin.fileno()  # type: ignore[union-attr]
        os.set_blocking(self._fd, False)
        if hasattr(fcntl, "F_SETPIPE_SZ"):
            with contextlib.suppress(OSError):  # beyond /proc/sys/fs/pipe-max-size: keep 64 kB
                fcntl.fcntl(self._fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        self._pending = bytearray()
        self._nrids = list(scenario.mission.nrids)
        self._all_scans = all_scans
        self._formation: object = _SAME  # the last formation state sent
        self._event_cursor = 0
        self._failed = False
        self._closed = False
        self.dropped_ticks = 0
        self.sent_ticks = 0

    @classmethod
    def start(
        cls,
        scenario: Scenario,
        out_dir: Path,
        *,
        all_scans: bool = False,
        viewer_url: str | None = None,
    ) -> RecordingWorker | None:
        """Start the child and send it the opening; None (recording off) when rerun is missing."""
        if importlib.util.find_spec("rerun") is None:  # the child imports it, not the world
            log.warning("rerun-sdk is not installed: recording is off (pip install .[viz])")
            return None
        # In a session of its own: a signal to the world's process group (`swarm up`'s
        # SIGINT) must not reach it, not even while it is still importing, before it could
        # ignore signals; it ends when the world closes its input.
        proc = subprocess.Popen(
            [sys.executable, "-m", "sim_world.recording_worker"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,  # READY, once; nothing else
            close_fds=True,
            start_new_session=True,
        )
        worker = cls(proc, scenario, all_scans)
        worker._send(Opening(scenario, Path(out_dir), all_scans, viewer_url))
        return worker

    def tick(
        self,
        sim: Any,
        formation: FormationMsg | None,
        live: set[int],
        scans: np.ndarray,
        events: Sequence[EventMsg] = (),
    ) -> None:
        """Hand one world step (after `sim.step()`) to the child; `events` is the whole list."""
        if self._closed or self._failed:
            return
        if len(self._pending) > MAX_PENDING_BYTES:
            self.dropped_ticks += 1
            if self.dropped_ticks == 1:
                log.warning("recording falls behind: ticks left out from tick %d", sim.tick)
            self._flush()
            return
        rows: dict[int, np.ndarray] = {}
        if sim.tick % SCAN_EVERY == 0:
            leader = formation.leader if formation is not None else None
            who = scanned_robots(self._nrids, leader, live, self._all_scans)
            rows = {i: scans[i].astype(np.float32) for i, n in enumerate(self._nrids) if n in who}
        sent_formation: object = _SAME if formation is self._formation else formation
        self._formation = formation
        new_events = tuple(events[self._event_cursor :])
        self._event_cursor += len(new_events)
        frame = TickFrame(
            int(sim.tick),
            float(sim.t),
            sim.poses,  # no copy: `_send` pickles the frame at once
            sim.alive,
            sent_formation,  # type: ignore[arg-type]
            frozenset(live),
            rows,
            new_events,
        )
        self._send(frame)
        self.sent_ticks += 1

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> bool:
        """Wait up to `timeout_s` for the child to be ready (True), or to be gone (False).

        A child that is neither after `timeout_s` is waited for no longer: its frames wait in
        the pipe, as any frames do."""
        out = self.proc.stdout
        if out is None:
            return False
        # Read once either way: a READY that comes later finds no reader, and the child goes
        # on all the same.
        self.proc.stdout = None
        with out:
            readable, _, _ = select.select([out], [], [], timeout_s)
            if not readable:
                log.warning("recording: the writer was not ready after %.0f s", timeout_s)
                return False
            if os.read(out.fileno(), 1) != READY:  # b"": it exited before it was ready
                log.error("recording: the writer exited before it was ready")
                return False
            return True

    def close(self, outcome: str | None = None, events: Sequence[EventMsg] = ()) -> None:
        """Send the outcome, end the input, wait for the child to finish the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if not self._failed:
            self._send(Closing(outcome, tuple(events[self._event_cursor :])))
            try:
                os.set_blocking(self._fd, True)
                while self._pending and not self._failed:
                    self._flush()
            except OSError as err:
                self._fail(err)
        with contextlib.suppress(OSError):  # the child is gone: its exit code says why
            self.proc.stdin.close()  # type: ignore[union-attr]
        timeout_s = CLOSE_TIMEOUT_S + CLOSE_S_PER_TICK * self.sent_ticks
        try:
            code = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            log.error("recording: the writer did not finish in %.0f s; killed", timeout_s)
            self.proc.kill()
            code = self.proc.wait()
        if code != 0:
            log.error("recording: the writer exited with code %d", code)
        if self.dropped_ticks:
            log.warning("recording: %d ticks left out (the writer fell behind)", self.dropped_ticks)

    def _send(self, obj: object) -> None:
        data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
        self._pending += _HEADER.pack(len(data))
        self._pending += data
        self._flush()

    def _flush(self) -> None:
        """Write what the pipe takes now; the rest waits for the next call."""
        if self._failed:
            return
        try:
            while self._pending:
                n = os.write(self._fd, self._pending)
                del self._pending[:n]
        except BlockingIOError:
            return
        except OSError as err:  # BrokenPipeError: the child died
            self._fail(err)

    def _fail(self, err: Exception) -> None:
        self._failed = True
        self._pending.clear()
        log.error("recording: the writer is gone (%s): recording is off", err)


# -- the child ---------------------------------------------------------------------------------


def _read_frame(stream: BinaryIO) -> object | None:
    """The next frame, or None at the end of the input (a torn last frame is the end too)."""
    head = stream.read(_HEADER.size)
    if len(head) < _HEADER.size:
        return None
    (size,) = _HEADER.unpack(head)
    data = stream.read(size)
    if len(data) < size:
        return None
    return pickle.loads(data)


def _spool(stream: BinaryIO, spool: BinaryIO, sleep: Callable[[float], None] = time.sleep) -> None:
    """Copy `stream` to `spool` until it ends, then rewind `spool`.

    Copying is all the child does while the run goes on: no unpickling, no rerun. Having
    emptied the pipe, it sleeps SPOOL_PAUSE_S before reading again: a blocking read woke it (and
    cost the world's write a wake-up) at every tick, 500 times a second at 50x real time. What
    the world writes meanwhile waits in the pipe, and the world keeps what the pipe cannot
    take (`RecordingWorker._flush`), so nothing is lost, not even when the world is killed:
    the rest is read after it is gone."""
    read = getattr(stream, "read1", stream.read)  # what the pipe holds now, up to a chunk
    while chunk := read(SPOOL_CHUNK):
        spool.write(chunk)
        if len(chunk) < SPOOL_CHUNK:  # the pipe is empty (or nearly): let frames gather
            sleep(SPOOL_PAUSE_S)
    spool.seek(0)


def _run_idle() -> None:
    """SCHED_IDLE on every CPU this process may use (Linux; elsewhere nice 19)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError):  # a cpuset without some of them: keep ours
            os.sched_setaffinity(0, range(os.cpu_count() or 1))
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            return
        except OSError:
            pass
    with contextlib.suppress(OSError):
        os.nice(19)


def _run_normal() -> None:
    """Back to SCHED_OTHER: the rest of the file is written while the run ends, not idly."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _say_ready() -> None:
    """READY on stdout (the world waits for it), then stdout goes to /dev/null: nothing else
    may reach a pipe the world no longer reads."""
    with contextlib.suppress(OSError):  # the world is gone: the input's end will say so
        os.write(1, READY)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)


def child_main(stream: BinaryIO) -> int:
    """Read frames from `stream` into a `RunRecording` until the input ends."""
    from sim_world.recording import open_recording

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    opening = _read_frame(stream)  # at normal priority: the world waits for READY
    _run_idle()
    if not isinstance(opening, Opening):
        if opening is None:
            return 0  # the world ended before it sent anything
        log.error("recording: the first frame is a %s, not an Opening", type(opening).__name__)
        return 2
    with contextlib.ExitStack() as stack:
        frames = stream
        if opening.viewer_url is None:
            # Nobody watches live: the frames wait in an anonymous file until the run is over,
            # and rerun is not even imported meanwhile (its threads cost the run too).
            # Unbuffered: what the pipe gave is in the file at once (a frame is a few hundred
            # bytes, and a buffer would hold the last dozens until the end).
            frames = stack.enter_context(tempfile.TemporaryFile(dir=opening.out_dir, buffering=0))
            _say_ready()
            _spool(stream, frames)
            _run_normal()
        recording = open_recording(
            opening.scenario,
            opening.out_dir,
            all_scans=opening.all_scans,
            viewer_url=opening.viewer_url,
        )
        if opening.viewer_url is not None:
            _say_ready()  # rerun imported and the viewer connected (or not: then None below)
        if recording is None:
            return 1
        _convert(frames, recording, opening.scenario)
    return 0


def _convert(stream: BinaryIO, recording: RunRecording, scenario: Scenario) -> None:
    """Frames from `stream` into `recording` up to the Closing or the end; then close it."""
    mission = scenario.mission
    n, beams = len(mission.nrids), int(mission.robot.lidar.beams)
    no_hit = float(mission.robot.lidar.range_m)
    formation: FormationMsg | None = None
    events: list[EventMsg] = []
    outcome: str | None = "interrupted: the world stopped sending"
    while True:
        frame = _read_frame(stream)
        if isinstance(frame, TickFrame):
            if not isinstance(frame.formation, str):  # _SAME: unchanged
                formation = frame.formation  # type: ignore[assignment]
            events.extend(frame.events)
            scans = np.full((n, beams), no_hit)
            for i, row in frame.scans.items():
                scans[i] = row
            recording.tick(frame, formation, set(frame.live), scans, events)
            continue
        if isinstance(frame, Closing):
            _run_normal()
            events.extend(frame.events)
            outcome = frame.outcome
        break
    started = time.monotonic()
    recording.close(outcome, events)
    log.debug("recording closed in %.2f s", time.monotonic() - started)


if __name__ == "__main__":
    # The frames' classes must be this module's, not __main__'s copies of them.
    from sim_world import recording_worker

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    sys.exit(recording_worker.child_main(sys.stdin.buffer))
