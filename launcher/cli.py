"""The `swarm` command line (DESIGN.md §8). Each command is `main(args) -> int`."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class UsageError(Exception):
    """A user mistake: printed as one line, exit code 2."""


def _zenoh_args(parser: argparse.ArgumentParser) -> None:
    from swarm.transport import add_zenoh_arguments

    add_zenoh_arguments(parser)


def _opts(args: argparse.Namespace):
    from swarm.transport import TransportConfigError, options_from_args

    try:
        return options_from_args(args)
    except TransportConfigError as err:
        raise UsageError(str(err)) from None


def _load(name: str, seed: int | None):
    from sim_world.scenario import ScenarioError, load_scenario

    try:
        return load_scenario(name, seed=seed)
    except ScenarioError as err:
        raise UsageError(str(err)) from None


def _out_dir(value: str | None) -> Path | None:
    """--out: None, or a folder (made if missing); a file there is a usage error."""
    if value is None:
        return None
    out = Path(value)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: not a directory: {value}")
    return out


def _positive(value: float, flag: str, what: str) -> float:
    if not (value > 0 and math.isfinite(value)):  # NaN fails both
        raise UsageError(f"{flag}: expected {what}, got {value}")
    return value


def _nrid_list(value: str, flag: str, nrids: Sequence[int]) -> frozenset[int]:
    """A comma list of the mission's nRIDs ("" is none)."""
    out = set()
    for part in filter(None, (p.strip() for p in value.split(","))):
        try:
            nrid = int(part)
        except ValueError:
            raise UsageError(f"{flag}: expected a comma list of nRIDs, got {value!r}") from None
        if nrid not in nrids:
            raise UsageError(f"{flag}: robot {nrid} is not in the mission ({sorted(nrids)})")
        out.add(nrid)
    return frozenset(out)


def cmd_world(args: argparse.Namespace) -> int:
    from launcher.procs import main_thread_back_to_normal
    from sim_world.world import ResumeError, WorldConfig, read_checkpoint, run_world

    seed = args.seed
    if args.resume is not None:
        # The run folder says which scenario and seed; the world goes on where it stopped.
        try:
            saved = read_checkpoint(Path(args.resume))
            scenario_path, saved_seed = saved["scenario"], saved["seed"]
        except (ResumeError, KeyError, TypeError):
            raise UsageError(f"--resume: no readable checkpoint in {args.resume}") from None
        if args.scenario is not None and args.scenario != scenario_path:
            raise UsageError("--resume: the scenario comes from the checkpoint; drop --scenario")
        args.scenario, seed, args.out = scenario_path, saved_seed, args.resume
    elif args.scenario is None:
        raise UsageError("--scenario: required (or --resume RUN_DIR)")
    scenario = _load(args.scenario, seed)
    if args.swarm_id is not None:  # the flag names the swarm this world serves
        mission = dataclasses.replace(scenario.mission, swarm_id=args.swarm_id)
        scenario = dataclasses.replace(scenario, mission=mission)
    else:
        args.swarm_id = scenario.mission.swarm_id
    _positive(args.speed, "--speed", "a positive factor")
    _positive(args.startup_timeout, "--startup-timeout", "a positive number of seconds")
    if not (math.isfinite(args.await_observer) and args.await_observer >= 0):
        raise UsageError(f"--await-observer: expected seconds >= 0, got {args.await_observer}")
    out = _out_dir(args.out) or Path("runs") / scenario.name
    sensors_last = _nrid_list(args.sensors_last, "--sensors-last", scenario.mission.nrids)
    cfg = WorldConfig(
        scenario=scenario,
        out_dir=out,
        zenoh=_opts(args),
        realtime=args.realtime,
        speed=args.speed,
        seed=args.seed if args.seed is not None else 0,
        startup_timeout_s=args.startup_timeout,
        await_observer_s=args.await_observer,
        record=not args.no_record,
        record_all_scans=args.record_all_scans,
        viewer_url=args.viewer_url,
        sensors_last=sensors_last,
        resume=args.resume is not None,
        on_started=main_thread_back_to_normal,  # a no-op unless swarm up asked (launcher.procs)
    )
    try:
        return run_world(cfg)
    except ResumeError as err:
        raise UsageError(f"--resume: {err}") from None


def cmd_robot(args: argparse.Namespace) -> int:
    from agents.robot import RobotError, run_robot

    if not 1 <= args.nrid <= 65535:
        raise UsageError(f"--nrid: expected an integer in 1..65535, got {args.nrid}")
    _positive(args.mission_timeout, "--mission-timeout", "a positive number of seconds")
    try:
        return run_robot(args.nrid, _opts(args), args.mission_timeout)
    except RobotError as err:
        print(f"swarm robot {args.nrid}: {err}", file=sys.stderr)
        return EXIT_FAILED


def cmd_up(args: argparse.Namespace) -> int:
    from launcher.secure import SecureProfileError, certificate_backend
    from launcher.up import UpConfig, run_up

    scenario = _load(args.scenario, args.seed)
    _positive(args.speed, "--speed", "a positive factor")
    out = _out_dir(args.out)
    if args.secure and certificate_backend() is None:
        raise UsageError(
            "--secure: needs the cryptography package (pip install "
            "'swarm-formation[secure]') or the openssl command"
        )
    try:
        return run_up(
            UpConfig(
                scenario=scenario,
                scenario_arg=args.scenario,
                out=out,
                realtime=args.realtime,
                speed=args.speed,
                seed=args.seed,
                quiet=args.quiet,
                viewer=args.viewer,
                secure=args.secure,
                pin=not args.no_pin,
                cpu_latency=not args.no_cpu_latency,
                extra_world_args=("--record-all-scans",) if args.record_all_scans else (),
            )
        )
    except SecureProfileError as err:  # e.g. the router could not listen
        print(f"swarm up: {err}", file=sys.stderr)
        return EXIT_FAILED


def cmd_view(args: argparse.Namespace) -> int:
    from launcher.view import ViewError, run_view

    try:
        return run_view(Path(args.run_dir), web=args.web, port=args.port)
    except ViewError as err:
        raise UsageError(str(err)) from None


def cmd_scenarios(_args: argparse.Namespace) -> int:
    from sim_world.scenario import list_scenarios

    rows = list_scenarios()
    width = max(len(n) for n, _ in rows)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    return EXIT_OK


def cmd_monitor(args: argparse.Namespace) -> int:
    from launcher.monitor import run_monitor

    return run_monitor(_opts(args), once=args.once, duration_s=args.duration)


class _Parser(argparse.ArgumentParser):
    """argparse with the project's error format: one line ``<prog>: <message>``, exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: {' '.join(message.split())}\n")


def cmd_router(args: argparse.Namespace) -> int:
    from launcher.router import router_options, run_router
    from swarm.transport import TransportConfigError

    try:
        return run_router(router_options(args))
    except TransportConfigError as err:
        raise UsageError(str(err)) from None


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="swarm",
        description="Leader-follower formation control of differential-drive robots over Zenoh.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log more")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    up = sub.add_parser("up", help="world + one process per robot on this machine")
    up.add_argument("--scenario", default="paper-fig16", help="built-in name or YAML path")
    up.add_argument("--out", help="run folder (default runs/<scenario>-<time>)")
    up.add_argument("--realtime", action="store_true", help="realtime clock instead of lockstep")
    up.add_argument("--speed", type=float, default=1.0, help="realtime speed factor")
    up.add_argument("--seed", type=int, default=None, help="seed for random starts and noise")
    up.add_argument("--quiet", action="store_true", help="no progress bar")
    up.add_argument("--viewer", action="store_true", help="open the rerun viewer live")
    up.add_argument(
        "--secure",
        action="store_true",
        help="TLS with mutual authentication and zenoh access control, through a local router",
    )
    up.add_argument(
        "--record-all-scans", action="store_true", help="record every robot's lidar hits"
    )
    up.add_argument(
        "--no-pin",
        action="store_true",
        help="let the OS move the processes between CPUs (default: one CPU each when they "
        "outnumber the cores)",
    )
    up.add_argument(
        "--no-cpu-latency",
        action="store_true",
        help="let idle CPUs sleep (default: ask the kernel, where allowed, to keep them "
        "polling while the run lasts; a lockstep run is ~1.6x faster in a VM)",
    )
    up.set_defaults(func=cmd_up)

    world = sub.add_parser("world", help="the world process alone")
    world.add_argument("--scenario", help="built-in name or YAML path (required unless --resume)")
    world.add_argument(
        "--resume",
        metavar="RUN_DIR",
        help="continue a run from the checkpoint in RUN_DIR (after the world was killed)",
    )
    world.add_argument("--out", help="run folder (default runs/<scenario>)")
    world.add_argument("--realtime", action="store_true")
    world.add_argument("--speed", type=float, default=1.0)
    world.add_argument("--seed", type=int, default=None)
    world.add_argument(
        "--startup-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="seconds to wait for the scenario's robots",
    )
    world.add_argument("--no-record", action="store_true", help="no run.rrd and no plots")
    world.add_argument(
        "--record-all-scans", action="store_true", help="record every robot's lidar hits"
    )
    world.add_argument(
        "--viewer-url", default=None, metavar="URL", help="also stream to this rerun gRPC proxy"
    )
    world.add_argument(
        "--await-observer",
        type=float,
        default=0.0,
        metavar="S",
        help="once the robots are up, wait up to S seconds for a subscriber of world/truth "
        "before the first tick (swarm up: its faults are timed by the truth); 0 (default): "
        "start at once",
    )
    world.add_argument(
        "--sensors-last",
        default="",
        metavar="NRIDS",
        help="comma list of robots whose sensors go out after the tick's recording frame "
        "(swarm up: the robots sharing the world's CPU)",
    )
    _zenoh_args(world)
    world.set_defaults(func=cmd_world)

    robot = sub.add_parser("robot", help="one robot process")
    robot.add_argument("--nrid", type=int, required=True, help="this robot's nRID (1..65535)")
    robot.add_argument(
        "--mission-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="seconds to wait for the world's mission",
    )
    _zenoh_args(robot)
    robot.set_defaults(func=cmd_robot)

    monitor = sub.add_parser("monitor", help="live view of the swarm (read-only)")
    monitor.add_argument("--once", action="store_true", help="print one table and exit")
    monitor.add_argument("--duration", type=float, default=None, metavar="S")
    _zenoh_args(monitor)
    monitor.set_defaults(func=cmd_monitor)

    view = sub.add_parser("view", help="open a finished run in the rerun viewer")
    view.add_argument("run_dir", help="run folder (holds run.rrd)")
    view.add_argument("--web", action="store_true", help="web viewer on 127.0.0.1, not native")
    view.add_argument("--port", type=int, default=0, help="web viewer port (0: a free one)")
    view.set_defaults(func=cmd_view)

    router = sub.add_parser("router", help="a Zenoh router joining networks (zenohd on real sites)")
    _zenoh_args(router)
    router.set_defaults(func=cmd_router)

    scen = sub.add_parser("scenarios", help="list the built-in scenarios")
    scen.set_defaults(func=cmd_scenarios)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    from launcher.procs import (
        PlacementError,
        keep_freed_memory,
        limit_malloc_arenas,
        pin_from_env,
    )

    limit_malloc_arenas()  # before any other thread allocates
    keep_freed_memory()
    try:
        pin_from_env()  # before any Zenoh thread exists (see launcher.procs)
    except PlacementError as err:
        print(f"swarm {args.command}: {err}", file=sys.stderr)
        return EXIT_USAGE
    try:
        return int(args.func(args))
    except UsageError as err:
        print(f"swarm {args.command}: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
