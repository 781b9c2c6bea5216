"""`swarm up`: the world and one process per robot on this machine, over Zenoh on loopback.

Every child runs in its own process group and is ended by the PID the launcher holds. The
scenario's faults are executed here (kill = SIGKILL, stop = SIGSTOP, resume = SIGCONT) at
simulated times read from the world's clock. Ctrl-C stops everything and still leaves the run
folder (the world writes its report on SIGINT).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from launcher.cpu_latency import cpu_latency_held
from launcher.procs import (
    available_cpus,
    cpu_placement,
    end_process,
    sensors_last_args,
    spawn,
)
from launcher.view import ViewError, start_live_viewer
from launcher.view import stop as stop_viewer
from sim_world.recording import rerun_available
from sim_world.scenario import Scenario
from sim_world.world import kernels_note
from swarm.keys import Keys
from swarm.messages import (
    DecodeError,
    EventMsg,
    FormationMsg,
    SensorsMsg,
    TruthMsg,
    decode,
    encode,
)
from swarm.topology import supersedes
from swarm.transport import (
    LOW_LATENCY_MAX_PUT_B,
    LOW_LATENCY_MAX_ROBOTS,
    RUNTIME_LOCAL,
    USER_RUNTIME,
    ZenohOptions,
    free_tcp_port,
    local_options,
    local_robot_args,
    open_session,
)

SIGNALS = {"kill": signal.SIGKILL, "stop": signal.SIGSTOP, "resume": signal.SIGCONT}
OBSERVER_WAIT_S = 30.0  # [s] the world waits this long at most for our truth subscriber


@dataclass
class UpConfig:
    scenario: Scenario
    scenario_arg: str
    out: Path | None = None
    realtime: bool = False
    speed: float = 1.0
    seed: int | None = None
    quiet: bool = False
    extra_world_args: tuple[str, ...] = ()
    viewer: bool = False  # open the rerun viewer live
    secure: bool = False  # TLS + mTLS + ACL through a local zenoh router (deploy/secure/)
    pin: bool = True  # pin each child to one CPU when they outnumber the cores (launcher.procs)
    cpu_latency: bool = True  # hold a 0 µs CPU latency request while the run lasts


@dataclass
class _Live:
    t: float = 0.0
    truth: TruthMsg | None = None
    formation: FormationMsg | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)


def _swarm_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "launcher.cli", *args]


def largest_put_bytes(sc: Scenario) -> int:
    """Bytes of the largest message a run of `sc` puts: a robot's sensors (its lidar scan) or
    the world's truth (every robot's pose), both of a fixed size per scenario."""
    import numpy as np

    m = sc.mission
    n = len(m.nrids)
    big = 2**62  # msgpack's widest integers: an upper bound on every count
    ranges = np.zeros(m.robot.lidar.beams, np.float32)
    sensors = SensorsMsg(big, big, 1e9, big, big, ranges, big, big)
    truth = TruthMsg(big, 1e9, tuple(range(big - n, big)), np.zeros((n, 3)), (True,) * n, big, big)
    return max(len(encode(sensors)), len(encode(truth)))


LOW_LATENCY_FLAG = "--low-latency"


def transport_args(sc: Scenario, *, secure: bool = False) -> list[str]:
    """The Zenoh flags that the world and every robot of a local run of `sc` share: loopback
    only, a 1 s lease, and the low-latency transport when every put fits it
    (LOW_LATENCY_MAX_PUT_B) and the team is small enough for its mesh to form
    (LOW_LATENCY_MAX_ROBOTS); a secure run goes through its TLS router instead."""
    args = ["--swarm-id", sc.mission.swarm_id, "--no-multicast", "--lease-ms", "1000"]
    return [*args, LOW_LATENCY_FLAG] if uses_low_latency(sc, secure=secure) else args


def uses_low_latency(sc: Scenario, *, secure: bool = False) -> bool:
    """True when a local run of `sc` uses Zenoh's low-latency transport (`transport_args`)."""
    return (
        not secure
        and largest_put_bytes(sc) <= LOW_LATENCY_MAX_PUT_B
        and len(sc.mission.starts) <= LOW_LATENCY_MAX_ROBOTS
    )


def local_env(sc: Scenario, *, secure: bool = False) -> dict[str, str]:
    """The environment that the world and every robot of a local run of `sc` add: with the
    low-latency transport (a small mesh), Zenoh's runtime of `swarm.transport.RUNTIME_LOCAL`,
    unless the user has chosen a ZENOH_RUNTIME of their own. Not for larger meshes, routers or
    `--secure`: there four receive threads keep a cut link's linger from stalling a process,
    and a merged runtime was never measured (docs/decisions.md, "One runtime for a local
    run's links")."""
    if USER_RUNTIME is not None or not uses_low_latency(sc, secure=secure):
        return {}
    return {"ZENOH_RUNTIME": RUNTIME_LOCAL}


def run_up(cfg: UpConfig) -> int:
    """Run the scenario locally; the exit code of DESIGN.md §8."""
    console = Console(stderr=False)
    note = kernels_note()
    if note and not cfg.quiet:
        console.print(f"[yellow]{note}[/yellow]")
    with cpu_latency_held(cfg.cpu_latency) as held:
        if held and not cfg.quiet:
            console.print(
                "[dim]idle CPUs poll while the run lasts (/dev/cpu_dma_latency; "
                "--no-cpu-latency: they may sleep)[/dim]"
            )
        return _run_up(cfg, console)


def _run_up(cfg: UpConfig, console: Console) -> int:
    sc = cfg.scenario
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = cfg.out or Path("runs") / f"{sc.name}-{stamp}"
    out.mkdir(parents=True, exist_ok=True)
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    common = transport_args(sc, secure=cfg.secure)
    child_env = local_env(sc, secure=cfg.secure)
    secure_run = None
    nrids = [s.nrid for s in sc.mission.starts]
    if cfg.secure:  # certificates and one zenoh config per process, in the run folder
        from launcher.secure import prepare

        secure_run = prepare(out, nrids, swarm_id=sc.mission.swarm_id, port=port)
        endpoint = secure_run.endpoint  # tls/127.0.0.1:<port>, the router's
        world_zenoh = ["--zenoh-config", str(secure_run.configs["world"])]
    else:
        world_zenoh = ["--listen", endpoint]
    world_cpu, robot_cpus = cpu_placement(len(nrids), available_cpus() if cfg.pin else ())
    world_cmd = _swarm_cmd(
        "world", "--scenario", str(sc.path), "--out", str(out), *world_zenoh, *common
    )
    world_cmd += sensors_last_args(nrids, world_cpu, robot_cpus)
    # Our session opens after the robots are spawned; the faults are timed by the truth we hear.
    world_cmd += ["--await-observer", str(OBSERVER_WAIT_S)]
    if cfg.seed is not None:
        world_cmd += ["--seed", str(cfg.seed)]
    if cfg.realtime:
        world_cmd += ["--realtime", "--speed", str(cfg.speed)]
    world_cmd += list(cfg.extra_world_args)
    viewer, web_url = None, None
    if not rerun_available():
        console.print("rerun-sdk is not installed: recording is off (pip install .[viz])")
    elif cfg.viewer:
        try:
            viewer, viewer_url, web_url = start_live_viewer(out / "viewer.log")
        except ViewError as err:
            console.print(f"[red]no live viewer: {err}[/red] (the run is still recorded)")
        else:
            world_cmd += ["--viewer-url", viewer_url]
            if web_url:
                console.print(f"rerun web viewer: {web_url}")
    procs: dict[str, subprocess.Popen] = {}
    robots: dict[int, subprocess.Popen] = {}
    interrupted = False
    live = _Live()
    keys = Keys(sc.mission.swarm_id)

    def on_sigint(_s: int, _f: object) -> None:
        nonlocal interrupted
        interrupted = True

    old_int = signal.signal(signal.SIGINT, on_sigint)
    old_term = signal.signal(signal.SIGTERM, on_sigint)
    (out / "launcher.json").write_text(
        json.dumps(
            {
                "world": world_cmd,
                "endpoint": endpoint,
                "secure": secure_run is not None,
                "low_latency": LOW_LATENCY_FLAG in common,
                "env": child_env,
            },
            indent=2,
        )
        + "\n"
    )
    try:
        if secure_run is not None:  # the router first: every other process is its client
            from launcher.secure import start_router

            procs["router"] = start_router(secure_run, out / "router.log")
        cpu_of = dict(zip(nrids, robot_cpus, strict=True))
        procs["world"] = spawn(
            world_cmd,
            out / "world.log",
            world_cpu,
            batch_helpers=world_cpu is not None,
            extra_env=child_env,
        )

        def write_pids() -> None:
            # Whoever supervises this launcher (a test, a CI job) can end the children by PID.
            pids = {"launcher": os.getpid(), **{name: p.pid for name, p in procs.items()}}
            pids.update({f"robot{n}": p.pid for n, p in robots.items()})
            (out / "pids.json").write_text(json.dumps(pids, indent=2) + "\n")

        def start_robot(nrid: int) -> None:
            if secure_run is not None:
                robot_zenoh = ["--zenoh-config", str(secure_run.robot(nrid))]
            else:
                robot_zenoh = local_robot_args(port)
            old = robots.get(nrid)
            if old is not None:
                end_process(old, grace_s=1.0)  # a restart replaces the old process
            log = out / f"robot{nrid}.log"
            if old is not None:
                log = out / f"robot{nrid}.restart{sum(1 for _ in out.glob(f'robot{nrid}.*'))}.log"
            robots[nrid] = spawn(
                _swarm_cmd("robot", "--nrid", str(nrid), *robot_zenoh, *common),
                log,
                cpu_of.get(nrid),
                batch=cpu_of.get(nrid) is not None,  # shares a core: yields to the world
                extra_env=child_env,
            )
            write_pids()

        for s in sc.mission.starts:
            start_robot(s.nrid)
        if secure_run is not None:
            launcher_conf = str(secure_run.configs["launcher"])
            opts = ZenohOptions(
                mode="client", config_file=launcher_conf, swarm_id=sc.mission.swarm_id
            )
        else:
            opts = local_options(
                port,
                listen=False,
                swarm_id=sc.mission.swarm_id,
                low_latency=LOW_LATENCY_FLAG in common,
            )
        with open_session(opts) as session:

            def on_truth(sample) -> None:
                try:
                    msg = decode(TruthMsg, sample.payload.to_bytes())
                except DecodeError:
                    return
                with live.lock:
                    live.truth, live.t = msg, msg.t
                if schedule is not None:
                    schedule.due(msg.t)

            def on_formation(sample) -> None:
                try:
                    msg = decode(FormationMsg, sample.payload.to_bytes())
                except DecodeError:
                    return
                with live.lock:
                    cur = live.formation
                    if supersedes(msg, cur):
                        live.formation = msg

            schedule: FaultSchedule | None = None
            # Faults are timed by each tick's truth, as it comes. With none to time, only the
            # display reads it, at its own rate: the newest waits in a ring of one instead of
            # waking this process, and being decoded, every tick.
            truth_sub = session.declare_subscriber(
                keys.truth, on_truth if sc.faults else zenoh.handlers.RingChannel(1)
            )

            def read_truth() -> None:
                sample = None if sc.faults else truth_sub.try_recv()
                if sample is not None:
                    on_truth(sample)

            subs = [truth_sub, session.declare_subscriber(keys.formation, on_formation)]
            events_pub = session.declare_publisher(keys.events)
            if sc.faults:
                schedule = FaultSchedule(list(sc.faults), robots, start_robot, events_pub)
            try:
                _watch(
                    cfg,
                    console,
                    procs["world"],
                    live,
                    lambda: interrupted,
                    out / "report.json",
                    read_truth,
                )
            finally:
                for s in subs:
                    s.undeclare()
    finally:
        world = procs.get("world")
        if world is not None and world.poll() is None:
            try:
                os.killpg(world.pid, signal.SIGINT)  # the world writes its report on SIGINT
                world.wait(timeout=15)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                end_process(world)
        for proc in robots.values():
            end_process(proc)
        if "router" in procs:  # last: the others are its clients
            end_process(procs["router"])
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    code = world.returncode if world is not None else 1
    report_path = out / "report.json"
    if not report_path.exists():
        console.print(f"[red]no report was written; see {out / 'world.log'}[/red]")
        return 1
    report = json.loads(report_path.read_text())
    print_summary(console, report, out)
    if viewer is not None and web_url is not None:
        _serve_until_interrupted(console, viewer, web_url, interrupted)
    if interrupted:
        return 1
    return 0 if report.get("success") else (code if code in (0, 1) else 1) or 1


def _serve_until_interrupted(console, viewer, url: str, interrupted: bool) -> None:
    """Keep the web viewer (it lives in a child process) up until Ctrl-C or SIGTERM."""
    done = threading.Event()
    old = {
        sig: signal.signal(sig, lambda *_: done.set()) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        if not interrupted:
            console.print(f"the run is over; the viewer stays at {url} until Ctrl-C")
            while not done.wait(0.2) and viewer.poll() is None:
                pass
    finally:
        stop_viewer(viewer)
        for sig, handler in old.items():
            signal.signal(sig, handler)


class FaultSchedule:
    """The scenario's faults, each executed as soon as the world's truth shows its time.

    Called from the truth subscriber's callback, not from the display loop: that one wakes
    every 50 ms of wall clock, which in lockstep at 16x real time is most of a simulated
    second; from the callback a fault lands within a tick or two of its time.
    """

    def __init__(
        self,
        faults: list,
        robots: dict[int, subprocess.Popen],
        restart: Callable[[int], None],
        events_pub: zenoh.Publisher,
    ) -> None:
        self.pending = sorted(faults, key=lambda f: f.at_s)
        self.robots, self.restart, self.events_pub = robots, restart, events_pub
        self.lock = threading.Lock()

    def due(self, t: float) -> None:
        """Execute every fault whose time `t` [s] (simulated) has reached."""
        with self.lock:
            while self.pending and t >= self.pending[0].at_s:
                fault = self.pending.pop(0)
                proc = self.robots.get(fault.robot)
                if fault.action == "restart":
                    self.restart(fault.robot)
                elif proc is not None and proc.poll() is None:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(proc.pid, SIGNALS[fault.action])
                text = f"{fault.action} robot {fault.robot}"
                self.events_pub.put(encode(EventMsg(t, "launcher", "fault", text)))


def _watch(
    cfg, console, world, live, interrupted, report: Path, read_truth: Callable[[], None]
) -> None:
    """The progress display until the world ends; `read_truth` brings `live` up to date
    where no callback does."""
    sc = cfg.scenario
    started = time.time()  # a report older than this is an earlier run's, in the same --out
    goal = sc.mission.goal
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        console=console,
        disable=cfg.quiet,
        transient=False,
    )
    with progress:
        task = progress.add_task(sc.name, total=sc.duration_s, info="waiting for robots")
        while world.poll() is None and not interrupted():
            time.sleep(0.05)  # UI refresh period, not synchronisation
            read_truth()
            with live.lock:
                t, truth, formation = live.t, live.truth, live.formation
            info = f"t={t:6.1f}s"
            if formation is not None and truth is not None:
                idx = {n: i for i, n in enumerate(truth.nrids)}
                if formation.leader in idx:
                    p = truth.poses[idx[formation.leader]]
                    info += f"  goal {math.hypot(goal[0] - p[0], goal[1] - p[1]):5.1f} m"
                info += f"  σ={formation.sigma}  leader={formation.leader}"
                info += f"  epoch={formation.epoch}"
            if _written_since(report, started):  # the world's last step: the recording
                info += "  writing run.rrd"
            progress.update(task, completed=min(t, sc.duration_s), info=info)


def _written_since(path: Path, since: float) -> bool:
    try:
        return path.stat().st_mtime >= since
    except OSError:
        return False


def sigma_sequence(modes: list[dict]) -> str:
    """The report's modes as σ values in order, a re-scaled mode of the same σ once (the
    report keeps every one): "0 → 1 → 2 → 0", "-" for none."""
    sigmas = [sigma for sigma, _ in itertools.groupby(m["sigma"] for m in modes)]
    return " → ".join(map(str, sigmas)) or "-"


def print_summary(console: Console, report: dict, out: Path) -> None:
    table = Table(title=f"swarm up: {report['scenario']}", show_header=False)
    ok = "[green]yes[/green]" if report["success"] else "[red]no[/red]"
    table.add_row("success", ok)
    table.add_row("outcome", str(report.get("outcome", "")))
    table.add_row("simulated / wall", f"{report['sim_time']:.1f} s / {report['wall_time']:.1f} s")
    c = report["collisions"]
    table.add_row("collisions", f"obstacle {c['robot_obstacle']}, robot {c['robot_robot']}")
    table.add_row(
        "min clearance / separation", f"{report['min_clearance']} m / {report['min_separation']} m"
    )
    table.add_row("σ sequence", sigma_sequence(report["modes"]))
    table.add_row("leaders", ", ".join(f"{x['nrid']}@{x['t']:.0f}s" for x in report["leaders"]))
    table.add_row("final formation error", f"{report['formation_error']['final_max']:.3f} m")
    console.print(table)
    console.print(f"run folder: {out}")
