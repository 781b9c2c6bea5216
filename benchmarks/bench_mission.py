"""How fast a whole mission runs over Zenoh, next to the floor Zenoh itself sets.

Runs `paper-fig16` in lockstep (world + five robot processes on loopback, exactly what
`swarm up` starts) and prints simulated seconds per wall second, the tick round trip (sensors
published -> last command received, measured by the world) p50/p99/max, and CPU seconds and
peak RSS per robot process, and the CPU each process uses per tick while the world ticks (its
start-up left out: a code change is seen there even when this VM's speed drifts between
runs). In the same run it measures a bare Zenoh ping-pong between two
Python processes with the same payload sizes (a sensors message out, a command back) and prints
our round trip as a ratio to that floor, and the swarm's whole message pattern with no work in
it (`_skeleton.py`): the floor of a lockstep tick for this many robot processes here.

    .venv/bin/python benchmarks/bench_mission.py [--scenario paper-fig16] [--pings 3000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._procs import ProcSample, sample  # noqa: E402
from benchmarks._skeleton import skeleton_ticks  # noqa: E402
from launcher.cpu_latency import cpu_latency_held, idle_cpus  # noqa: E402
from launcher.procs import available_cpus, cpu_placement, sensors_last_args  # noqa: E402
from launcher.up import end_process, local_env, spawn, transport_args  # noqa: E402
from sim_world.scenario import load_scenario  # noqa: E402
from sim_world.world import ResumeError, read_checkpoint  # noqa: E402
from swarm.messages import (  # noqa: E402
    CmdMsg,
    PoseMsg,
    SensorsMsg,
    encode,
)
from swarm.transport import free_tcp_port, local_robot_args  # noqa: E402

PONG = r"""
import sys, zenoh
from swarm.transport import local_options, open_session
port, size = int(sys.argv[1]), int(sys.argv[2])
reply = b"x" * size
with open_session(local_options(port, listen=False)) as s:
    pub = s.declare_publisher("bench/pong")
    sub = s.declare_subscriber("bench/ping", lambda smp: pub.put(reply))
    token = s.liveliness().declare_token("bench/pong/alive")
    sys.stdin.read()  # until the parent closes our stdin
"""


def ping_pong(n: int, out_size: int, back_size: int) -> np.ndarray:
    """Round trips [ms] of `n` pings of out_size bytes answered with back_size bytes."""
    import queue
    import threading

    from swarm.transport import local_options, open_session

    port = free_tcp_port()
    arrived: queue.Queue = queue.Queue()
    with open_session(local_options(port, listen=True)) as s:
        up = threading.Event()
        s.liveliness().declare_subscriber("bench/pong/alive", lambda _s: up.set(), history=True)
        sub = s.declare_subscriber("bench/pong", lambda _s: arrived.put(time.perf_counter()))
        pub = s.declare_publisher("bench/ping")
        pong = subprocess.Popen(
            [sys.executable, "-c", PONG, str(port), str(back_size)],
            stdin=subprocess.PIPE,
            cwd=ROOT,
        )
        try:
            if not up.wait(30):
                raise RuntimeError("the pong process did not come up")
            payload = b"x" * out_size
            rtt = []
            for _ in range(n + 100):
                t0 = time.perf_counter()
                pub.put(payload)
                rtt.append((arrived.get(timeout=5) - t0) * 1e3)
            return np.asarray(rtt[100:])
        finally:
            pong.stdin.close()
            pong.wait(10)
            sub.undeclare()


def checkpoint_tick(out: Path) -> int | None:
    """The tick of the world's newest whole checkpoint in `out`, None before the first."""
    try:
        return int(read_checkpoint(out)["sim"]["tick"])
    except (ResumeError, OSError, KeyError, ValueError):
        return None


def run_mission(
    scenario: str, out: Path, pin: bool = True
) -> tuple[dict, dict[str, ProcSample], float, dict[str, float]]:
    """Run `scenario` as `swarm up` does (with its CPU placement unless `pin` is False).

    Returns the report, each process's sample, the wall time [s], and each process's CPU per
    tick [ms] while the world ticked: between the first and the last sampling that saw a
    checkpoint, CPU over ticks."""
    sc = load_scenario(scenario)
    world_cpu, robot_cpus = cpu_placement(len(sc.mission.starts), available_cpus() if pin else ())
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    common = transport_args(sc)  # swarm up's Zenoh flags
    cli = [sys.executable, "-m", "launcher.cli"]
    procs = {
        "world": spawn(
            [
                *cli,
                "world",
                "--scenario",
                str(sc.path),
                "--out",
                str(out),
                "--listen",
                endpoint,
                *common,
                *sensors_last_args(sc.mission.nrids, world_cpu, robot_cpus),
            ],
            out.parent / "world.log",
            world_cpu,
            batch_helpers=world_cpu is not None,
        )
    }
    robot_at = local_robot_args(port)
    for s, cpu in zip(sc.mission.starts, robot_cpus, strict=True):
        procs[f"robot{s.nrid}"] = spawn(
            [*cli, "robot", "--nrid", str(s.nrid), *robot_at, *common],
            out.parent / f"robot{s.nrid}.log",
            cpu,
            batch=cpu is not None,
        )
    stats = {name: ProcSample() for name in procs}
    first: tuple[int, dict[str, float]] | None = None  # (tick, CPU s of each) when ticking
    last = first
    t0 = time.monotonic()
    try:
        while procs["world"].poll() is None:
            for name, p in procs.items():
                sample(p.pid, stats[name])
            tick = checkpoint_tick(out)
            if tick is not None:
                last = (tick, {name: st.cpu_s for name, st in stats.items()})
                first = first or last
            time.sleep(0.2)  # sampling period of /proc, not synchronisation
            if time.monotonic() - t0 > 900:
                raise RuntimeError("mission did not end within 900 s")
        wall = time.monotonic() - t0
    finally:
        for p in procs.values():
            end_process(p)
    per_tick: dict[str, float] = {}
    if first is not None and last is not None and last[0] > first[0]:
        ticks = last[0] - first[0]
        per_tick = {n: 1e3 * (last[1][n] - first[1][n]) / ticks for n in procs}
    return json.loads((out / "report.json").read_text()), stats, wall, per_tick


def recording_tail_s(out: Path) -> float | None:
    """[s] from the report being written (the mission's end) to the recording's last write:
    the helper turns the spooled ticks into run.rrd once the run is over."""
    rrd, report = out / "run.rrd", out / "report.json"
    if not rrd.exists():
        return None
    return max(0.0, rrd.stat().st_mtime - report.stat().st_mtime)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-fig16")
    ap.add_argument("--pings", type=int, default=3000)
    ap.add_argument("--skeleton-ticks", type=int, default=2000)
    ap.add_argument(
        "--no-pin",
        action="store_true",
        help="let the OS place the processes (default: swarm up's one CPU per process)",
    )
    ap.add_argument(
        "--no-cpu-latency",
        action="store_true",
        help="let idle CPUs sleep (default: swarm up's 0 µs CPU latency request, where allowed)",
    )
    args = ap.parse_args()
    with cpu_latency_held(not args.no_cpu_latency) as held:
        return measure(args, held)


def measure(args: argparse.Namespace, held: bool) -> int:
    sc = load_scenario(args.scenario)
    # swarm up's environment for every process here, the mission's, the ping-pong's and the
    # skeleton's (this process's Zenoh runtime starts with its first session, below)
    os.environ.update(local_env(sc))
    beams = sc.mission.robot.lidar.beams
    sensors = len(encode(SensorsMsg(1, 1, 0.1, 10, 10, np.zeros(beams, np.float32), 10, 10)))
    cmd = len(encode(CmdMsg(1, 1, 1, 1.0, 1.0)))
    pose = len(encode(PoseMsg(1, 1, 0.1, 1.0, 1.0, 0.1, 0.5, 0.1, "follower", 1, 1, 0.01)))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        report, stats, wall, cpu_per_tick = run_mission(args.scenario, out, pin=not args.no_pin)
        tail_s = recording_tail_s(out)
    floor = ping_pong(args.pings, sensors, cmd)
    n_robots = len(sc.mission.starts)
    tick_s, bare = skeleton_ticks(
        n_robots, args.skeleton_ticks, sensors, pose, cmd, pin=not args.no_pin
    )
    rt = report["timing"].get("tick_round_trip_ms", {})
    cpus = available_cpus()
    placed = cpu_placement(n_robots, () if args.no_pin else cpus)[0] is not None
    print(
        f"{len(cpus)} CPUs; processes "
        + ("pinned one CPU each, as swarm up does" if placed else "placed by the OS")
        + "; idle CPUs "
        + idle_cpus(held)
        + ", in every measurement below"
    )
    print(
        f"scenario {args.scenario}: success={report['success']}  "
        f"sim {report['sim_time']:.1f} s in wall {report['wall_time']:.1f} s "
        f"-> {report['sim_time'] / report['wall_time']:.1f}x real time"
    )
    if tail_s is not None:
        print(
            f"the recording (run.rrd) was finished {tail_s:.1f} s after the mission's end "
            f"({report['wall_time'] + tail_s:.1f} s of wall in all)"
        )
    print(
        f"tick round trip (world: sensors out -> last command in), n={rt.get('n')}: "
        f"p50 {rt.get('p50')} ms  p99 {rt.get('p99')} ms  max {rt.get('max')} ms"
    )
    p50, p99 = np.percentile(floor, 50), np.percentile(floor, 99)
    print(
        f"bare zenoh ping-pong ({sensors} B out, {cmd} B back), n={len(floor)}: "
        f"p50 {p50:.3f} ms  p99 {p99:.3f} ms"
    )
    if rt:
        print(f"ratio ours / floor: p50 {rt['p50'] / p50:.1f}x  p99 {rt['p99'] / p99:.1f}x")
    b50, b99 = np.percentile(bare, 50), np.percentile(bare, 99)
    per_tick = report["wall_time"] / max(report["ticks"], 1) * 1e3
    print(
        f"the same messages with no work in them (benchmarks/_skeleton.py, {n_robots} robots), "
        f"n={len(bare)}: {tick_s * 1e3:.2f} ms per tick "
        f"({sc.mission.dt_s / tick_s:.0f}x real time at this dt), "
        f"round trip p50 {b50:.2f} ms  p99 {b99:.2f} ms"
    )
    print(
        f"mission wall per tick {per_tick:.2f} ms = {per_tick / (tick_s * 1e3):.1f}x the skeleton's"
    )
    print(
        f"{'process':>8} | {'CPU s':>6} | {'CPU % of wall':>13} | {'CPU ms a tick':>13} "
        f"| {'peak RSS MB':>11}"
    )
    for name, st in stats.items():
        ms = cpu_per_tick.get(name)
        print(
            f"{name:>8} | {st.cpu_s:6.1f} | {100 * st.cpu_s / wall:13.1f} | "
            + (f"{ms:13.2f}" if ms is not None else f"{'-':>13}")
            + f" | {st.peak_rss_mb:11.1f}"
        )
    if cpu_per_tick:
        total = sum(cpu_per_tick.values())
        n_cpus = max(len(cpus), 1)
        best = total / n_cpus  # [ms] a tick with every CPU busy all the time
        print(
            f"all processes: {total:.2f} ms of CPU a tick while ticking (the start-up left "
            f"out); on {n_cpus} CPUs no tick takes less than {best:.2f} ms "
            f"({sc.mission.dt_s * 1e3 / best:.0f}x real time at best)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
