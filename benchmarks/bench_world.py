"""Benchmark WorldSim.step (physics + 360-beam lidar for every robot) against IR-SIM.

Same scene for both: a 30 x 30 m map, boundary walls (0.2 m thick), 20 seeded random
obstacles (rects and circles), N diff-drive robots of radius 0.2 m, each with a 360-beam 8 m
lidar, driving with seeded random wheel speeds from a non-colliding start. Only the world
step is timed (no Zenoh, no rendering). BLAS/OpenMP threads are pinned to one.

IR-SIM is never a dependency of the project: it lives in its own venv, made with

    python3 -m venv benchmarks/.venv-irsim && benchmarks/.venv-irsim/bin/pip install ir-sim

(or `--setup-irsim`), and runs headless (`irsim.make(..., display=False,
disable_all_plot=True)`) in a subprocess of that venv. Without it, only our numbers print.

    .venv/bin/python benchmarks/bench_world.py [--sizes 5 20 100] [--steps 50]
"""

from __future__ import annotations

import os

for _var in (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

MAP_M = 30.0
WALL_M = 0.2
N_OBSTACLES = 20
BEAMS = 360
RANGE_M = 8.0
ROBOT_R_M = 0.2
DT_S = 0.1
V_MAX = 0.7  # [m/s]
W_MAX = 1.0  # [rad/s]
RESCHEDULE_STEPS = 10  # new random wheel speeds every this many steps
HERE = Path(__file__).resolve().parent
IRSIM_VENV = HERE / ".venv-irsim"


# ------------------------------------------------------------------- scene (plain data)
def make_scene(seed: int) -> dict[str, Any]:
    """Seeded obstacles: boundary walls and polygon rects as vertex lists, circles as tuples."""
    rng = np.random.default_rng(seed)
    m, w = MAP_M, WALL_M
    walls = [
        [[0, 0], [m, 0], [m, w], [0, w]],
        [[0, m - w], [m, m - w], [m, m], [0, m]],
        [[0, w], [w, w], [w, m - w], [0, m - w]],
        [[m - w, w], [m, w], [m, m - w], [m - w, m - w]],
    ]
    rects, circles = [], []
    for _ in range(N_OBSTACLES):
        cx, cy = rng.uniform(3.0, m - 3.0, size=2)
        if rng.random() < 0.5:
            lx, ly = rng.uniform(0.5, 3.0, size=2)
            a = rng.uniform(-math.pi, math.pi)
            c, s = math.cos(a), math.sin(a)
            corners = [(-lx / 2, -ly / 2), (lx / 2, -ly / 2), (lx / 2, ly / 2), (-lx / 2, ly / 2)]
            rects.append([[cx + c * x - s * y, cy + s * x + c * y] for x, y in corners])
        else:
            circles.append([float(cx), float(cy), float(rng.uniform(0.2, 1.0))])
    return {"polygons": walls + rects, "circles": circles}


def place_robots(scene: dict[str, Any], n: int, seed: int) -> np.ndarray:
    """Non-colliding start poses (n, 3): >= 0.5 m from obstacles, >= 1 m between centres."""
    import shapely

    from sim_world.lidar import LidarScene

    ls = LidarScene([shapely.Polygon(p) for p in scene["polygons"]], scene["circles"])
    rng = np.random.default_rng(seed)
    poses: list[list[float]] = []
    while len(poses) < n:
        xy = rng.uniform(1.0, MAP_M - 1.0, size=(256, 2))
        ok = ls.signed_distance_m(xy) - ROBOT_R_M >= 0.5
        for p in xy[ok]:
            if all(math.hypot(p[0] - q[0], p[1] - q[1]) >= 1.0 for q in poses):
                poses.append([float(p[0]), float(p[1]), float(rng.uniform(-math.pi, math.pi))])
                if len(poses) == n:
                    break
    return np.array(poses)


def wheel_schedule(n: int, steps: int, seed: int) -> np.ndarray:
    """(blocks, n, 2) wheel speeds [rad/s]: forward 0.2..0.7 m/s, turn -1..1 rad/s."""
    from swarm.kinematics import wheels_from_body
    from swarm.params import RobotParams

    p = RobotParams()
    rng = np.random.default_rng(seed)
    blocks = steps // RESCHEDULE_STEPS + 2
    v = rng.uniform(0.2, V_MAX, size=(blocks, n))
    om = rng.uniform(-W_MAX, W_MAX, size=(blocks, n))
    wl, wr = wheels_from_body(v, om, p.wheel_radius_m, p.half_axle_m)
    lim = p.wheel_speed_max
    return np.clip(np.stack([wl, wr], axis=-1), -lim, lim)


def best_rate(step: Callable[[int], object], steps: int, blocks: int = 3) -> float:
    """Steps per second of the fastest of `blocks` consecutive blocks of the run.

    The best block, as timeit takes the minimum, filters out other processes' noise; the
    same rule is applied to both simulators.
    """
    per_block = max(1, steps // blocks)
    best, k = 0.0, 0
    while k < steps:
        m = min(per_block, steps - k)
        t0 = time.perf_counter()
        for j in range(k, k + m):
            step(j)
        best = max(best, m / (time.perf_counter() - t0))
        k += m
    return best


# ------------------------------------------------------------------- ours
def bench_ours(
    scene: dict[str, Any], poses: np.ndarray, wheels: np.ndarray, steps: int, compiled: bool
) -> float:
    """Steps per second of WorldSim.step; `compiled`: the world's kernels that were built
    (the lidar's narrow phase and signed distance, the free step's move), else the numpy and
    GEOS code (the fallback where the install found no C compiler)."""
    import shapely

    from sim_world.physics import WorldSim
    from swarm.params import LidarSpec, RobotParams

    params = RobotParams(lidar=LidarSpec(beams=BEAMS, range_m=RANGE_M))
    n = len(poses)
    sim = WorldSim(
        params,
        list(range(1, n + 1)),
        poses,
        [shapely.Polygon(p) for p in scene["polygons"]],
        [tuple(c) for c in scene["circles"]],
        DT_S,
        np.random.default_rng(0),
        compiled=None if compiled else False,
    )
    for _ in range(3):  # warm-up (grid build, caches)
        sim.set_all_wheels(wheels[0])
        sim.step()

    def one(k: int) -> None:
        sim.set_all_wheels(wheels[k // RESCHEDULE_STEPS])
        sim.step()

    return best_rate(one, steps)


# ------------------------------------------------------------------- IR-SIM (own venv)
def irsim_worker(job_path: str) -> None:
    """Runs inside the IR-SIM venv: build the equivalent world, time env.step, print JSON."""
    import irsim
    import yaml

    job = json.loads(Path(job_path).read_text())
    poses, twists, steps = np.array(job["poses"]), np.array(job["twists"]), job["steps"]
    robots = [
        {
            "kinematics": {"name": "diff"},
            "shape": {"name": "circle", "radius": ROBOT_R_M},
            "state": [float(x), float(y), float(th)],
            "vel_max": [V_MAX, 10.0],
            "vel_min": [-V_MAX, -10.0],
            "sensors": [
                {
                    "name": "lidar2d",
                    "range_min": 0,
                    "range_max": RANGE_M,
                    # IR-SIM wraps angle_range to [0, 2 pi) and spaces beams with linspace
                    # over it inclusive: 359/360 of a turn gives 360 beams 1 degree apart.
                    "angle_range": 2 * math.pi * (BEAMS - 1) / BEAMS,
                    "number": BEAMS,
                    "noise": False,
                }
            ],
        }
        for x, y, th in poses
    ]
    obstacles = [
        {"shape": {"name": "polygon", "vertices": p}, "state": [0, 0, 0]}
        for p in job["scene"]["polygons"]
    ] + [
        {"shape": {"name": "circle", "radius": r}, "state": [cx, cy, 0]}
        for cx, cy, r in job["scene"]["circles"]
    ]
    world = {
        "world": {
            "height": MAP_M,
            "width": MAP_M,
            "step_time": DT_S,
            "sample_time": DT_S,
            "offset": [0, 0],
            "collision_mode": "stop",
            "control_mode": "auto",
        },
        "robot": robots,
        "obstacle": obstacles,
    }
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench_world.yaml"
        path.write_text(yaml.safe_dump(world))
        env = irsim.make(str(path), display=False, disable_all_plot=True, log_level="ERROR")
    n = len(poses)
    if [o.role for o in env.objects[:n]] != ["robot"] * n:
        raise RuntimeError("IR-SIM: expected the robots first in env.objects")

    def actions(k: int) -> list[np.ndarray]:
        return [np.c_[twists[k // RESCHEDULE_STEPS, i]] for i in range(n)]

    env.step([np.zeros((2, 1)) for _ in range(n)])  # scans from the start poses
    start_scans = [r.get_lidar_scan()["ranges"].tolist() for r in env.robot_list]
    for _ in range(3):
        env.step(actions(0))
    rate = best_rate(lambda k: env.step(actions(k)), steps)
    result = {"steps_per_s": rate, "start_scans": start_scans, "version": irsim.__version__}
    print(json.dumps(result))


def scan_agreement(scene: dict[str, Any], poses: np.ndarray, theirs: list) -> tuple[float, ...]:
    """(median, p99 |ours - IR-SIM| [m], share of beams off by > 1 cm) over start-pose beams.

    IR-SIM's beams sit half a beam off ours (linspace over 359/360 of a turn), so ours are
    cast with the heading turned by that half beam. The rest is IR-SIM's polygonised circles
    and, on a handful of beams in 10^4, IR-SIM missing a hit; there ours agreed with an exact
    shapely reference (checked by hand for seed 7).
    """
    import shapely

    from sim_world.lidar import LidarScene
    from swarm.params import LidarSpec

    ls = LidarScene([shapely.Polygon(p) for p in scene["polygons"]], scene["circles"])
    half_beam = math.pi / BEAMS
    ours = ls.cast(
        poses[:, :2],
        poses[:, 2] + half_beam,
        LidarSpec(beams=BEAMS, range_m=RANGE_M),
        poses[:, :2],
        ROBOT_R_M,
        np.arange(len(poses)),
        None,
    )
    diff = np.abs(ours - np.array(theirs))
    return float(np.median(diff)), float(np.percentile(diff, 99)), float((diff > 0.01).mean())


def irsim_python() -> Path | None:
    py = IRSIM_VENV / "bin" / "python"
    return py if py.exists() else None


def bench_irsim(
    py: Path, scene: dict[str, Any], poses: np.ndarray, wheels: np.ndarray, steps: int
) -> dict[str, Any] | None:
    from swarm.kinematics import body_from_wheels
    from swarm.params import RobotParams

    p = RobotParams()
    v, om = body_from_wheels(wheels[..., 0], wheels[..., 1], p.wheel_radius_m, p.half_axle_m)
    job = {
        "scene": scene,
        "poses": poses.tolist(),
        "twists": np.stack([v, om], axis=-1).tolist(),
        "steps": steps,
    }
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(job, f)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    try:
        out = subprocess.run(
            [str(py), __file__, "--irsim-worker", f.name],
            capture_output=True,
            text=True,
            env=env,
            check=False,
        )
    finally:
        os.unlink(f.name)
    if out.returncode != 0:
        print(f"IR-SIM run failed:\n{out.stderr[-2000:]}", file=sys.stderr)
        return None
    return json.loads(out.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 20, 100])
    parser.add_argument("--steps", type=int, default=50, help="timed steps per size")
    parser.add_argument("--irsim-steps", type=int, default=None, help="default: --steps")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--no-irsim", action="store_true")
    parser.add_argument("--setup-irsim", action="store_true", help=f"create {IRSIM_VENV}")
    parser.add_argument("--irsim-worker", metavar="JOB", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.irsim_worker:
        irsim_worker(args.irsim_worker)
        return 0
    sys.path.insert(0, str(HERE.parent))

    if args.setup_irsim and irsim_python() is None:
        subprocess.run([sys.executable, "-m", "venv", str(IRSIM_VENV)], check=True)
        subprocess.run([str(IRSIM_VENV / "bin" / "pip"), "install", "-q", "ir-sim"], check=True)
    py = None if args.no_irsim else irsim_python()
    if py is None and not args.no_irsim:
        print(f"IR-SIM not available ({IRSIM_VENV} missing; run with --setup-irsim): ours only")
    scene = make_scene(args.seed)
    print(
        f"scene: {MAP_M:.0f} x {MAP_M:.0f} m, 4 walls + {N_OBSTACLES} obstacles "
        f"({len(scene['polygons']) - 4} rects, {len(scene['circles'])} circles); "
        f"{BEAMS} beams, {RANGE_M} m range, dt {DT_S} s; one thread"
    )
    from sim_world.world import KERNELS, missing_kernels

    built = [k for k in KERNELS if k.startswith("sim_world.") and k not in missing_kernels()]
    kernel = bool(built)
    print(f"world kernels: {'compiled (' + ', '.join(built) + ')' if kernel else 'numpy'}")
    rows, numpy_rows = [], []
    for n in args.sizes:
        poses = place_robots(scene, n, args.seed + n)
        irsim_steps = args.irsim_steps or args.steps
        wheels = wheel_schedule(n, max(args.steps, irsim_steps) + 3, args.seed + 1000 + n)
        ours = bench_ours(scene, poses, wheels, args.steps, compiled=kernel)
        plain = bench_ours(scene, poses, wheels, args.steps, compiled=False) if kernel else ours
        theirs = None if py is None else bench_irsim(py, scene, poses, wheels, irsim_steps)
        rows.append((n, ours, theirs))
        numpy_rows.append((n, plain))

    version = next((t["version"] for _, _, t in rows if t), None)
    print(f"IR-SIM {version}" if version else "IR-SIM: not run")
    head = f"{'N':>4} | {'ours steps/s':>12} | {'ours robot-beams/s':>18} | "
    head += f"{'IR-SIM steps/s':>14} | {'IR-SIM robot-beams/s':>20} | {'ratio':>7}"
    print(head)
    print("-" * len(head))
    for n, ours, theirs in rows:
        line = f"{n:>4} | {ours:>12.1f} | {ours * n * BEAMS:>18.3e} | "
        if theirs:
            t = theirs["steps_per_s"]
            line += f"{t:>14.2f} | {t * n * BEAMS:>20.3e} | {ours / t:>6.1f}x"
        else:
            line += f"{'-':>14} | {'-':>20} | {'-':>7}"
        print(line)
    if kernel:
        print("the same steps in numpy and GEOS (the fallback without a C compiler):")
        for (n, ours, _), (_, plain) in zip(rows, numpy_rows, strict=True):
            print(f"  N={n:>4}: {plain:8.1f} steps/s; compiled {ours / plain:.1f}x faster")
    for n, _, theirs in rows:
        if theirs:
            poses = place_robots(scene, n, args.seed + n)
            med, p99, off = scan_agreement(scene, poses, theirs["start_scans"])
            print(
                f"scans vs IR-SIM at the start poses, N={n}: |diff| median {med:.1e} m, "
                f"p99 {p99:.1e} m, beams off by > 1 cm {100 * off:.3f} %"
            )
    big = [r for r in rows if r[0] == 100]
    if big:
        ok = big[0][1] >= 10.0
        print(f"ours sustains 10 Hz at N=100 on one core: {'yes' if ok else 'NO'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
