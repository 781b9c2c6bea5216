"""`swarm up` pins each child to one CPU when they outnumber the cores (launcher.procs)."""

from __future__ import annotations

import collections
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from launcher.procs import (
    BATCH_ENV,
    CPUS_ENV,
    available_cpus,
    cpu_placement,
    end_process,
    sensors_last_args,
    spawn,
)

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT_S = 30.0

cpu_sets = st.lists(st.integers(0, 255), min_size=0, max_size=12, unique=True).map(sorted)


@given(st.integers(1, 60), cpu_sets)
def test_placement_balances_the_processes_over_the_cpus(n_robots: int, cpus: list[int]) -> None:
    world, robots = cpu_placement(n_robots, cpus)
    assert len(robots) == n_robots
    if len(cpus) < 2 or len(cpus) > n_robots:  # nothing to share, or nothing to keep apart
        assert world is None and robots == [None] * n_robots
        return
    assert world == cpus[0]  # the world's core takes the fewest robots
    assert set(robots) <= set(cpus)
    load = collections.Counter([world, *robots])
    assert set(load) == set(cpus)  # every core is used
    assert max(load.values()) - min(load.values()) <= 1


@given(st.integers(1, 60), cpu_sets)
def test_the_world_sends_last_to_exactly_the_robots_on_its_cpu(
    n_robots: int, cpus: list[int]
) -> None:
    world, robots = cpu_placement(n_robots, cpus)
    nrids = list(range(1, n_robots + 1))
    args = sensors_last_args(nrids, world, robots)
    mine = [n for n, cpu in zip(nrids, robots, strict=True) if world is not None and cpu == world]
    if not mine:
        assert args == []
    else:
        assert args == ["--sensors-last", ",".join(map(str, mine))]
        assert len(mine) < n_robots  # the other cores' robots always go first


def _child_affinity(tmp_path: Path, cpu: int | None, batch: bool = False) -> str:
    """What a child started by `spawn` reports: its main thread's CPUs and a later thread's,
    then whether each runs under SCHED_BATCH."""
    code = (
        "import os, threading\n"
        "from launcher.procs import pin_from_env\n"
        "pin_from_env()\n"
        "seen = []\n"
        "def probe():\n"
        "    tid = threading.get_native_id()\n"
        "    seen.append((sorted(os.sched_getaffinity(tid)), os.sched_getscheduler(tid)))\n"
        "t = threading.Thread(target=probe)\n"
        "t.start(); t.join()\n"
        "batch = os.sched_getscheduler(0) == os.SCHED_BATCH\n"
        "print(sorted(os.sched_getaffinity(0)), seen[0][0], batch, seen[0][1] == os.SCHED_BATCH)\n"
    )
    log = tmp_path / "child.log"
    proc = spawn([sys.executable, "-c", code], log, cpu, batch)
    try:
        proc.wait(TIMEOUT_S)
    finally:
        end_process(proc)
    return log.read_text().strip()


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity here")
def test_a_spawned_child_and_its_threads_run_on_the_cpu_given(tmp_path: Path) -> None:
    cpu = available_cpus()[-1]
    assert _child_affinity(tmp_path, cpu) == f"[{cpu}] [{cpu}] False False"


@pytest.mark.skipif(not hasattr(os, "SCHED_BATCH"), reason="no SCHED_BATCH here")
def test_a_robot_sharing_a_core_runs_under_sched_batch_with_all_its_threads(
    tmp_path: Path,
) -> None:
    cpu = available_cpus()[-1]
    assert _child_affinity(tmp_path, cpu, batch=True) == f"[{cpu}] [{cpu}] True True"


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity here")
def test_without_a_cpu_the_child_keeps_every_cpu(tmp_path: Path) -> None:
    every = list(available_cpus())
    assert _child_affinity(tmp_path, None) == f"{every} {every} False False"


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity here")
@pytest.mark.parametrize(
    ("variable", "value", "expected"),
    [
        (CPUS_ENV, "zero", "expected a comma list of CPU numbers"),
        (CPUS_ENV, "100000", "cannot run on CPUs [100000]"),
        (BATCH_ENV, "yes", "expected 1 or helpers (or 0, or unset)"),
    ],
)
def test_a_bad_placement_is_a_usage_error_naming_the_variable(
    variable: str, value: str, expected: str
) -> None:
    env = {**os.environ, variable: value}
    done = subprocess.run(
        [sys.executable, "-m", "launcher.cli", "robot", "--nrid", "1"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert done.returncode == 2
    assert f"{variable}={value!r}" in done.stderr and expected in done.stderr
    assert "Traceback" not in done.stderr


def _policies(pid: int) -> dict[str, set[int]]:
    """Thread name -> scheduling policies of the threads of `pid` (from /proc)."""
    out: dict[str, set[int]] = collections.defaultdict(set)
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            name = (task / "comm").read_text().strip()
            stat = (task / "stat").read_text()
        except OSError:
            continue  # a thread that just ended
        fields = stat[stat.rindex(")") + 2 :].split()
        out[name].add(int(fields[38]))  # field 41 of stat(5): policy
    return out


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="no /proc here")
@pytest.mark.skipif(not hasattr(os, "SCHED_BATCH"), reason="no SCHED_BATCH here")
def test_the_world_keeps_its_main_thread_normal_and_its_zenoh_threads_batch(
    tmp_path: Path,
) -> None:
    from swarm.transport import free_tcp_port, local_options, open_session

    port = free_tcp_port()
    cmd = [
        sys.executable, "-m", "launcher.cli", "world", "--scenario", "open-field",
        "--out", str(tmp_path / "run"), "--no-record", "--no-multicast",
        "--listen", f"tcp/127.0.0.1:{port}", "--startup-timeout", "60",
    ]  # fmt: skip
    world = spawn(cmd, tmp_path / "world.log", available_cpus()[0], batch_helpers=True)
    try:
        # A peer links to the world, which then starts its receive and transmit threads.
        with open_session(local_options(port, listen=False)):
            policies = _wait_for_link_threads(world, tmp_path)
        zenoh_threads = {n: p for n, p in policies.items() if n[:3] in ("rx-", "tx-", "acc")}
        assert zenoh_threads and all(p == {os.SCHED_BATCH} for p in zenoh_threads.values())
        assert os.sched_getscheduler(world.pid) == os.SCHED_OTHER  # the main thread
    finally:
        end_process(world)


def _wait_for_link_threads(world: subprocess.Popen, tmp_path: Path) -> dict[str, set[int]]:
    deadline = time.monotonic() + TIMEOUT_S
    while True:  # until the world has linked to us and is waiting for its robots
        policies = _policies(world.pid)
        main = os.sched_getscheduler(world.pid)  # the main thread's policy
        linked = all(any(n.startswith(k) for n in policies) for k in ("rx-", "tx-"))
        if linked and main == os.SCHED_OTHER:
            return policies
        assert world.poll() is None, (tmp_path / "world.log").read_text()
        assert time.monotonic() < deadline, f"the world did not get going: {dict(policies)}"
        time.sleep(0.05)  # polling /proc


@pytest.mark.skipif(
    not (sys.platform.startswith("linux") and os.confstr("CS_GNU_LIBC_VERSION")),
    reason="glibc's mallopt",
)
def test_the_malloc_arenas_are_capped_on_glibc() -> None:
    from launcher.procs import limit_malloc_arenas

    assert limit_malloc_arenas(2) is True  # mallopt found and the setting taken


# Four temporaries of 256 kB made and freed a round, as a follower's avoidance makes them.
_FAULTS_A_ROUND = r"""
import resource, sys
import numpy as np
from launcher.procs import keep_freed_memory
if sys.argv[1] == "keep":
    assert keep_freed_memory()
def round_():
    a = np.ones(32768); b = a * 2.0; c = a + b; d = c - a
    return float(d.sum())
for _ in range(20):
    round_()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(200):
    round_()
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 200)
"""


@pytest.mark.skipif(
    not (sys.platform.startswith("linux") and os.confstr("CS_GNU_LIBC_VERSION")),
    reason="glibc's mallopt",
)
def test_memory_a_tick_frees_is_kept_for_the_next_without_page_faults() -> None:
    """Every swarm process calls `keep_freed_memory` at start (launcher.cli): the same
    allocations then fault no page in again, where glibc's defaults fault each one."""

    def faults(mode: str) -> float:
        out = subprocess.run(
            [sys.executable, "-c", _FAULTS_A_ROUND, mode],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
            cwd=ROOT,
        )
        return float(out.stdout)

    assert faults("default") > 50  # the control: without it, the pages come back every round
    assert faults("keep") < 1
