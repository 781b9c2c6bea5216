"""What the rerun recording costs per world tick: the world core with and without RunRecording.

The same scene both times (a built-in scenario, paper-fig16 by default): WorldSim steps every
robot (physics + lidar) with seeded random wheel speeds, RunRecorder scores the tick, and, in
the second pass, RunRecording logs it into a real run.rrd (leader's lidar, trails, slots,
time series, text log). No Zenoh, no robot processes: the formation state is the scenario's
nominal formation, with a passage waypoint every 50 ticks so that the passage is logged too.
Wall time per tick (main thread) and process CPU time per tick (all threads, rerun's batcher
included) are printed with their ratio, and the size of the recording.

    .venv/bin/python benchmarks/bench_recording.py [--scenario paper-fig16] [--ticks 2000]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from sim_world.physics import WorldSim
from sim_world.recording import RunRecording
from sim_world.report import RunRecorder
from sim_world.scenario import Scenario, load_scenario
from swarm.messages import EventMsg, FormationMsg

RESCHEDULE_STEPS = 10  # new random wheel speeds every this many steps


def formation_at(sc: Scenario, tick: int, t: float) -> FormationMsg:
    """The nominal formation, with a measured passage ahead on every 50th tick."""
    m = sc.mission
    narrow = (tick // 50) % 2 == 1
    return FormationMsg(
        epoch=1,
        leader=m.nrids[0],
        sigma=1 if narrow else 0,
        rho=0.8 if narrow else math.inf,
        d_max=3.0 if narrow else math.inf,
        scale=0.8 if narrow else 1.0,
        matrix=m.formation,
        shape=m.shape,
        nominal=m.formation,
        nominal_shape=m.shape,
        spacing=m.spacing_m,
        waypoint=(5.0 + 0.01 * tick, 5.0) if narrow else None,
        goal=m.goal,
        route=m.route,
        route_index=0,
        reason="bench",
        t=t,
        stopped=False,
    )


def run(sc: Scenario, ticks: int, out: Path | None, seed: int) -> tuple[float, float, float]:
    """(wall s, CPU s, close s) for `ticks` steps; with a recording into `out` if given."""
    starts = np.array([[s.x, s.y, s.theta] for s in sc.mission.starts], dtype=float)
    sim = WorldSim(
        sc.mission.robot,
        list(sc.mission.nrids),
        starts,
        sc.polygons,
        sc.circles,
        sc.mission.dt_s,
        np.random.default_rng(seed),
    )
    recorder = RunRecorder(sc, Path(tempfile.mkdtemp()))
    recording = RunRecording(sc, out) if out is not None else None
    rng = np.random.default_rng(seed)
    live = set(sc.mission.nrids)
    events: list[EventMsg] = []
    lim = sc.mission.robot.wheel_speed_max
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for k in range(ticks):
        if k % RESCHEDULE_STEPS == 0:
            sim.set_all_wheels(rng.uniform(0.2 * lim, lim, size=(len(live), 2)))
        if k % 500 == 250:
            events.append(EventMsg(sim.t, "bench", "fault", f"stop robot {k % 5 + 1}"))
        result = sim.step()
        formation = formation_at(sc, sim.tick, sim.t)
        recorder.tick(sim, formation, live)
        if recording is not None:
            recording.tick(sim, formation, live, result.scans, events)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    t_close = time.perf_counter()
    if recording is not None:
        recording.close("bench over", events)
    return wall, cpu, time.perf_counter() - t_close


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-fig16")
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    out = Path(tempfile.mkdtemp(prefix="bench-rec-"))
    run(sc, 50, None, args.seed)  # warm-up (imports, caches)
    base_wall, base_cpu, _ = run(sc, args.ticks, None, args.seed)
    rec_wall, rec_cpu, close_s = run(sc, args.ticks, out, args.seed)
    n = args.ticks
    size = (out / "run.rrd").stat().st_size
    print(f"scenario {sc.name}: {len(sc.mission.nrids)} robots, {n} ticks, seed {args.seed}")
    print(f"{'':24s}{'wall/tick':>12s}{'CPU/tick':>12s}")
    print(f"{'world core':24s}{1e3 * base_wall / n:10.3f}ms{1e3 * base_cpu / n:10.3f}ms")
    print(f"{'world core + recording':24s}{1e3 * rec_wall / n:10.3f}ms{1e3 * rec_cpu / n:10.3f}ms")
    print(
        f"{'recording alone':24s}{1e3 * (rec_wall - base_wall) / n:10.3f}ms"
        f"{1e3 * (rec_cpu - base_cpu) / n:10.3f}ms"
    )
    print(f"ratio with/without: wall {rec_wall / base_wall:.2f}x, CPU {rec_cpu / base_cpu:.2f}x")
    print(f"final flush and close: {1e3 * close_s:.0f} ms")
    print(f"run.rrd: {size / 1e6:.2f} MB ({size / n / 1e3:.2f} kB/tick) in {out}")


if __name__ == "__main__":
    main()
