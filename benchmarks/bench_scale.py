"""Many robot processes in realtime: do they keep up with a 10 Hz world?

For N = 10, 25, 50 robot processes (one Zenoh session each, peers on loopback), an open-field
mission in a wedge is run in realtime mode (dt 0.1 s, speed 1) for a fixed simulated time.
Prints, per N: ticks, missed ticks (a tick that started after its slot ended), commands that
arrived for an older tick, and CPU and peak RSS of the world and of the robots (mean / max).

    .venv/bin/python benchmarks/bench_scale.py [--robots 10 25 50] [--seconds 30]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._procs import ProcSample, sample  # noqa: E402
from launcher.cpu_latency import cpu_latency_held, idle_cpus  # noqa: E402
from launcher.procs import available_cpus, cpu_placement, sensors_last_args  # noqa: E402
from launcher.up import (  # noqa: E402
    LOW_LATENCY_FLAG,
    end_process,
    local_env,
    spawn,
    uses_low_latency,
)
from sim_world.scenario import load_scenario  # noqa: E402
from swarm.formation import library_shape  # noqa: E402
from swarm.transport import free_tcp_port, local_connect_endpoint, local_robot_args  # noqa: E402


def scenario(n: int, seconds: float, tmp: Path) -> Path:
    m = library_shape("wedge", n, 1.3)
    robots = [
        {"nrid": nrid, "pose": [float(m.slot(nrid)[0]), float(m.slot(nrid)[1]), 0.0]}
        for nrid in m.nrids
    ]
    data = {
        "name": f"scale-{n}",
        "description": f"{n} robots in a wedge, open field",
        "dt": 0.1,
        "duration": seconds,
        "formation": {"shape": "wedge", "spacing": 1.3},
        "robots": robots,
        "goal": [200.0, 0.0],
    }
    path = tmp / f"scale-{n}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run(n: int, seconds: float, tmp: Path, topology: str, pin: bool) -> dict:
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    # as swarm up places them (the router, when there is one, is left to the OS)
    world_cpu, robot_cpus = cpu_placement(n, available_cpus() if pin else ())
    common = ["--no-multicast", "--lease-ms", "1000"]
    scenario_path = scenario(n, seconds, tmp)
    sc = load_scenario(scenario_path)
    env: dict[str, str] = {}
    if topology == "peer" and uses_low_latency(sc):
        common.append(LOW_LATENCY_FLAG)  # as swarm up runs it
        env = local_env(sc)
    cli = [sys.executable, "-m", "launcher.cli"]
    out = tmp / f"run-{n}-{topology}"
    router = None
    if topology == "router":
        # one router, everybody its client: N links instead of a full mesh of N (N - 1) / 2
        router = spawn([*cli, "router", "--listen", endpoint, *common], tmp / f"router-{n}.log")
        common = [*common, "--mode", "client"]
        world_at = ["--connect", endpoint]
        robot_at = ["--connect", local_connect_endpoint(port)]  # a client listens nowhere
    else:
        world_at = ["--listen", endpoint]
        robot_at = local_robot_args(port)  # as swarm up runs them: loopback only
    robots = [
        spawn(
            [
                *cli,
                "robot",
                "--nrid",
                str(k),
                *robot_at,
                *common,
                "--mission-timeout",
                "120",
            ],
            tmp / f"robot{k}.log",
            robot_cpus[k - 1],
            batch=robot_cpus[k - 1] is not None,
            extra_env=env,
        )
        for k in range(1, n + 1)
    ]
    world = spawn(
        [
            *cli,
            "world",
            "--scenario",
            str(scenario_path),
            "--out",
            str(out),
            *world_at,
            "--realtime",
            "--no-record",
            "--startup-timeout",
            "120",
            *common,
            *sensors_last_args(sc.mission.nrids, world_cpu, robot_cpus),
        ],
        tmp / f"world-{n}.log",
        world_cpu,
        batch_helpers=world_cpu is not None,
        extra_env=env,
    )
    everyone = [world, *robots] + ([router] if router is not None else [])
    stats = {p.pid: ProcSample() for p in everyone}
    try:
        deadline = time.monotonic() + seconds + 180
        while world.poll() is None and time.monotonic() < deadline:
            for pid, st in stats.items():
                sample(pid, st)
            time.sleep(0.5)  # /proc sampling period
    finally:
        for p in everyone:
            end_process(p, grace_s=3.0)
    report = json.loads((out / "report.json").read_text())
    cpu = np.array([stats[p.pid].cpu_s for p in robots])
    rss = np.array([stats[p.pid].peak_rss_mb for p in robots])
    return {
        "n": n,
        "ticks": report["ticks"],
        "missed": report["timing"]["missed_ticks"],
        "late": report["timing"]["late_commands"],
        "world_cpu": stats[world.pid].cpu_s,
        "world_rss": stats[world.pid].peak_rss_mb,
        "robot_cpu": (cpu.mean(), cpu.max()),
        "robot_rss": (rss.mean(), rss.max()),
        "sim": report["sim_time"],
        "router_cpu": stats[router.pid].cpu_s if router is not None else None,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[10, 25, 50])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument(
        "--topology",
        choices=["peer", "router"],
        nargs="+",
        default=["peer", "router"],
        help="peer: a full mesh on loopback (what swarm up runs); router: clients of one router",
    )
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
    tmp = Path(tempfile.mkdtemp(prefix="swarm-scale-"))
    placed = "placed by the OS" if args.no_pin else "pinned one CPU each, as swarm up does"
    print(
        f"realtime, dt 0.1 s, {args.seconds:.0f} s simulated per run; CPU in s over the run; "
        f"{len(available_cpus())} CPUs, processes {placed}; idle CPUs {idle_cpus(held)}"
    )
    print(
        f"{'topology':>8} | {'N':>3} | {'ticks':>5} | {'missed':>6} | {'late cmds':>9} | "
        f"{'world CPU':>9} | {'world RSS MB':>12} | {'robot CPU mean/max':>18} | "
        f"{'robot RSS MB mean/max':>21} | {'router CPU':>10}"
    )
    for topology in args.topology:
        for n in args.robots:
            r = run(n, args.seconds, tmp, topology, pin=not args.no_pin)
            router_cpu = "-" if r["router_cpu"] is None else f"{r['router_cpu']:.1f}"
            print(
                f"{topology:>8} | {r['n']:>3} | {r['ticks']:>5} | {r['missed']:>6} | "
                f"{r['late']:>9} | {r['world_cpu']:>9.1f} | {r['world_rss']:>12.0f} | "
                f"{r['robot_cpu'][0]:>8.1f} / {r['robot_cpu'][1]:<7.1f} | "
                f"{r['robot_rss'][0]:>9.0f} / {r['robot_rss'][1]:<9.0f} | {router_cpu:>10}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
