"""Child processes: each in its own process group, ended by the PID we hold (never by name).

On a machine with fewer cores than processes, `swarm up` pins each child (all its threads) to
one CPU (`cpu_placement`): a process that stays on one core keeps its caches and its Zenoh
threads next to its main thread. The robots also run under SCHED_BATCH (`BATCH_ENV`): woken
by their sensors they do not preempt the world on its core, which then puts every robot's
sensors out before any robot of its core computes. The world's own helper threads (Zenoh's,
rerun's) run under SCHED_BATCH too, its main thread not: the transmit thread then sends the
tick's sensors when the main thread waits, instead of preempting it at every put. The child
applies all this at start (`pin_from_env`), before it has any other thread, so every thread
it creates inherits it; the world's main thread then takes back the normal policy
(`main_thread_back_to_normal`) once its helper threads are up.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

TERM_GRACE_S = 5.0  # [s] after SIGTERM before SIGKILL
CPUS_ENV = "SWARM_CPUS"  # comma list of CPU numbers the child pins itself to
BATCH_ENV = "SWARM_SCHED_BATCH"  # "1": the child runs under SCHED_BATCH; "helpers": its
# helper threads only (see main_thread_back_to_normal)


MALLOC_ARENAS = 2  # glibc malloc arenas a child may use (see limit_malloc_arenas)
_M_ARENA_MAX = -8  # glibc's mallopt parameter number for it (malloc.h)
_M_TRIM_THRESHOLD = -1  # glibc's mallopt parameter numbers (malloc.h) for keep_freed_memory
_M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_B = 16 << 20  # [bytes] blocks below this come from the heap, not a fresh mmap
TRIM_THRESHOLD_B = 32 << 20  # [bytes] free memory at the heap's top kept, not given back


def _mallopt() -> Any:
    """glibc's mallopt, or None where the C library has none (macOS, musl)."""
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return None
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    return mallopt


def limit_malloc_arenas(arenas: int = MALLOC_ARENAS) -> bool:
    """Cap the malloc arenas of this process (glibc's mallopt M_ARENA_MAX); call it before
    other threads start. Returns False where the C library has no such setting.

    A robot's tick runs on whichever of Zenoh's receive threads brought its sensors
    (agents.robot.TickHandOff), and glibc gives each thread that allocates an arena of its
    own: a robot's peak RSS grew from 53-55 to 57-65 MB (paper-fig16, `bench_mission.py`),
    54-57 MB again with two arenas, at the same speed."""
    mallopt = _mallopt()
    if mallopt is None:  # not glibc (macOS, musl): nothing to cap
        return False
    return bool(mallopt(_M_ARENA_MAX, int(arenas)))


def keep_freed_memory(
    mmap_threshold_b: int = MMAP_THRESHOLD_B, trim_threshold_b: int = TRIM_THRESHOLD_B
) -> bool:
    """Keep the memory a tick frees for the next tick (glibc's mallopt M_MMAP_THRESHOLD and
    M_TRIM_THRESHOLD); call it at start. Returns False where the C library has no mallopt.

    A follower's avoidance rolls out 75 arcs against its scan's points: a few temporaries of a
    few hundred kB, allocated and freed every tick. With glibc's default, adaptive thresholds
    they were handed back to the kernel at each free and faulted in, zeroed, at the next
    allocation: 224 page faults a round for four 256 kB arrays
    (tests/integration/test_placement.py), ~18 a tick in each follower on paper-fig16, and
    the rollouts' clearance took 263 µs where it takes 116 µs on memory kept (49 points).
    What is kept is what a tick used at its peak, a few MB; blocks above the mmap threshold
    still get their own mapping."""
    mallopt = _mallopt()
    if mallopt is None:
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold_b))) and bool(
        mallopt(_M_TRIM_THRESHOLD, int(trim_threshold_b))
    )


class PlacementError(ValueError):
    """A bad SWARM_CPUS value: the message names the variable and what was wrong."""


def available_cpus() -> tuple[int, ...]:
    """The CPUs this process may run on, ascending (empty where affinity is not supported)."""
    if not hasattr(os, "sched_getaffinity"):
        return ()
    return tuple(sorted(os.sched_getaffinity(0)))


def cpu_placement(n_robots: int, cpus: Sequence[int]) -> tuple[int | None, list[int | None]]:
    """(the world's CPU, each robot's CPU in nRID order) for `swarm up` on `cpus`.

    The world is on the first CPU and the robots go round-robin from the second, so that in a
    lockstep tick, where the world waits while the robots compute, the robots spread over
    every core and the world's core takes the fewest. With one CPU, or at least one per
    process, nobody is pinned (None): there is nothing to keep apart, or nothing to share.
    """
    if len(cpus) < 2 or len(cpus) > n_robots:
        return None, [None] * n_robots
    return cpus[0], [cpus[(i + 1) % len(cpus)] for i in range(n_robots)]


def sensors_last_args(
    nrids: Sequence[int], world_cpu: int | None, robot_cpus: Sequence[int | None]
) -> list[str]:
    """`swarm world --sensors-last` for the robots `cpu_placement` put on the world's CPU:
    their sensors go out after the world's own per-tick work, which they would wait for."""
    mine = [
        n
        for n, c in zip(nrids, robot_cpus, strict=True)
        if world_cpu is not None and c == world_cpu
    ]
    return ["--sensors-last", ",".join(map(str, mine))] if mine else []


def pin_from_env() -> None:
    """Pin this process to the CPUs named in SWARM_CPUS (unset or empty: leave it alone), and
    with SWARM_SCHED_BATCH=1 put it under SCHED_BATCH.

    Call it first thing, before any thread starts. Raises PlacementError for a bad value.
    """
    batch = os.environ.get(BATCH_ENV, "").strip()
    if batch not in ("", "0", "1", "helpers"):
        raise PlacementError(f"{BATCH_ENV}={batch!r}: expected 1 or helpers (or 0, or unset)")
    if batch in ("1", "helpers") and hasattr(os, "SCHED_BATCH"):
        # Any thread may lower itself to SCHED_BATCH; only this process is affected.
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    value = os.environ.get(CPUS_ENV, "").strip()
    if not value or not hasattr(os, "sched_setaffinity"):
        return
    try:
        cpus = {int(c) for c in value.split(",")}
    except ValueError:
        raise PlacementError(
            f"{CPUS_ENV}={value!r}: expected a comma list of CPU numbers, e.g. 0,1"
        ) from None
    try:
        os.sched_setaffinity(0, cpus)
    except (OSError, ValueError) as err:  # a CPU this machine (or its cpuset) does not have
        raise PlacementError(
            f"{CPUS_ENV}={value!r}: cannot run on CPUs {sorted(cpus)} here ({err})"
        ) from None


def main_thread_back_to_normal() -> None:
    """With SWARM_SCHED_BATCH=helpers, put the calling (main) thread back under SCHED_OTHER:
    the threads it started so far stay under SCHED_BATCH."""
    if os.environ.get(BATCH_ENV, "").strip() == "helpers" and hasattr(os, "SCHED_OTHER"):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def spawn(
    cmd: list[str],
    log_path: Path | None,
    cpu: int | None = None,
    batch: bool = False,
    batch_helpers: bool = False,
    extra_env: Mapping[str, str] | None = None,
) -> subprocess.Popen:
    """Start `cmd` in its own process group, its output to `log_path` (or nowhere).

    With `cpu`, the child pins itself to that CPU; with `batch`, it runs under SCHED_BATCH,
    with `batch_helpers` its helper threads do (see `pin_from_env`). `extra_env` is added to
    the child's environment.
    """
    log = log_path.open("wb") if log_path is not None else None
    env = None
    if cpu is not None or batch or batch_helpers or extra_env:
        env = {**os.environ, **(extra_env or {})}
        if cpu is not None:
            env[CPUS_ENV] = str(cpu)
        if batch or batch_helpers:
            env[BATCH_ENV] = "1" if batch else "helpers"
    try:
        return subprocess.Popen(
            cmd,
            stdout=log if log is not None else subprocess.DEVNULL,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            env=env,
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
