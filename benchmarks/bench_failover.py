"""Take-over time: from a leader's death to the first formation state with a higher epoch.

Real processes over real Zenoh on loopback (a world and five robots, lockstep, an open field
with a far goal so the mission never ends during the measurement). The benchmark kills the
current leader (SIGKILL), or freezes it (SIGSTOP), notes the wall clock, and waits for the
first formation state with a higher epoch; then it brings the robot back (a restart, or
SIGCONT) and waits until it holds a slot again before the next fault. Robots declare a 1 s
lease: a frozen robot's own lease is what lets the others notice (DESIGN.md §9).

    .venv/bin/python benchmarks/bench_failover.py [--kills 20] [--freezes 5]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import queue
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from launcher.procs import available_cpus, cpu_placement  # noqa: E402
from launcher.up import (  # noqa: E402
    LOW_LATENCY_FLAG,
    end_process,
    local_env,
    spawn,
    uses_low_latency,
)
from sim_world.scenario import load_scenario  # noqa: E402
from swarm.keys import Keys  # noqa: E402
from swarm.messages import DecodeError, FormationMsg, decode  # noqa: E402
from swarm.transport import (  # noqa: E402
    free_tcp_port,
    local_options,
    local_robot_args,
    open_session,
)

LEASE_MS = 1000
SETTLE_S = 2.0  # [s] wall clock between a robot's return and the next fault


def scenario_file(tmp: Path) -> Path:
    data = yaml.safe_load((ROOT / "sim_world/scenarios/open-field.yaml").read_text())
    data.update(name="failover-bench", duration=1.0e6, goal=[1.0e5, 0.0], obstacles=[])
    data.pop("route", None)
    path = tmp / "failover.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--freezes", type=int, default=5)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="swarm-failover-"))
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    common = ["--no-multicast", "--lease-ms", str(LEASE_MS)]
    scenario_path = scenario_file(tmp)
    sc = load_scenario(scenario_path)
    env = local_env(sc)  # as swarm up runs it
    if uses_low_latency(sc):
        common.append(LOW_LATENCY_FLAG)
    cli = [sys.executable, "-m", "launcher.cli"]
    world_cpu, robot_cpus = cpu_placement(5, available_cpus())  # as swarm up places them
    world = spawn(
        [
            *cli,
            "world",
            "--scenario",
            str(scenario_path),
            "--out",
            str(tmp / "run"),
            "--listen",
            endpoint,
            "--no-record",
            *common,
        ],
        tmp / "world.log",
        world_cpu,
        batch_helpers=world_cpu is not None,
        extra_env=env,
    )
    robots = {}

    robot_at = local_robot_args(port)

    def start(nrid: int) -> None:
        cpu = robot_cpus[nrid - 1]
        robots[nrid] = spawn(
            [*cli, "robot", "--nrid", str(nrid), *robot_at, *common],
            tmp / f"robot{nrid}-{time.monotonic_ns()}.log",
            cpu,
            batch=cpu is not None,
            extra_env=env,
        )

    for n in range(1, 6):
        start(n)
    states: queue.Queue = queue.Queue()
    gone: queue.Queue = queue.Queue()  # wall clock of each liveliness token that went
    detect: list[float] = []
    latest: dict[str, FormationMsg] = {}

    def on_formation(sample) -> None:
        try:
            msg = decode(FormationMsg, sample.payload.to_bytes())
        except DecodeError:
            return
        states.put((time.monotonic(), msg))

    def current(timeout_s: float = 20.0) -> FormationMsg:
        """Newest formation state (draining what arrived), waiting for one if none yet."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                _, msg = states.get(timeout=0.2)
                if "f" not in latest or msg.epoch >= latest["f"].epoch:
                    latest["f"] = msg
                if states.empty():
                    return latest["f"]
            except queue.Empty:
                if "f" in latest:
                    return latest["f"]
        raise RuntimeError("no formation state heard")

    def wait_full(n: int = 5, timeout_s: float = 30.0) -> FormationMsg:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            f = current()
            if f.matrix.n == n:
                return f
        raise RuntimeError(f"the formation did not take back all {n} robots")

    def take_over(action: str) -> float:
        wait_full()
        # Let the swarm settle: a robot that just came back is still loading what leading
        # needs (scipy.optimize, ~0.3 s), and the protocol measures a leader lost in steady
        # state, not one lost while its successor is still starting up.
        time.sleep(SETTLE_S)
        f = wait_full()
        leader = f.leader
        sig = signal.SIGKILL if action == "kill" else signal.SIGSTOP
        while not states.empty():
            states.get_nowait()
        while not gone.empty():
            gone.get_nowait()
        t0 = time.monotonic()
        os.killpg(robots[leader].pid, sig)
        deadline = t0 + 15.0
        while True:
            t, msg = states.get(timeout=max(0.01, deadline - time.monotonic()))
            if msg.epoch > f.epoch:
                latest["f"] = msg
                dt = t - t0
                break
        with contextlib.suppress(queue.Empty):
            detect.append((gone.get(timeout=0.1) - t0) * 1e3)
        if action == "kill":
            robots[leader].wait(5)
            start(leader)
        else:
            os.killpg(robots[leader].pid, signal.SIGCONT)
        return dt * 1e3

    try:
        with open_session(local_options(port, listen=False)) as session:
            sub = session.declare_subscriber(Keys().formation, on_formation)

            def on_alive(sample) -> None:
                if sample.kind == zenoh.SampleKind.DELETE:
                    gone.put(time.monotonic())

            alive_sub = session.liveliness().declare_subscriber(
                Keys().all_alive, on_alive, history=True
            )
            wait_full(timeout_s=60)
            kills = [take_over("kill") for _ in range(args.kills)]
            freezes = [take_over("stop") for _ in range(args.freezes)]
            sub.undeclare()
            alive_sub.undeclare()
    finally:
        for p in [world, *robots.values()]:
            end_process(p, grace_s=3.0)

    for name, xs in (("SIGKILL", kills), ("SIGSTOP (freeze)", freezes)):
        if xs:
            a = np.asarray(xs)
            print(
                f"{name:>16}: n={len(a):3d}  p50 {np.percentile(a, 50):7.1f} ms  "
                f"p99 {np.percentile(a, 99):7.1f} ms  max {a.max():7.1f} ms"
            )
    if detect:
        d = np.asarray(detect)
        print(
            f"token gone (seen by this process): p50 {np.percentile(d, 50):.1f} ms  "
            f"max {d.max():.1f} ms"
        )
    print(f"lease {LEASE_MS} ms; targets: SIGKILL p99 <= 100 ms, freeze <= the lease")
    return 0


if __name__ == "__main__":
    sys.exit(main())
