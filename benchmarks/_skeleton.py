"""The swarm's message pattern with no work in it: the floor of a lockstep tick over Zenoh.

One "world" (this process) and N "robot" processes on loopback, exactly the topology and the
payload sizes of a lockstep mission: each tick the world puts one sensors payload per robot;
each robot, when its sensors arrive, empties its pose mailbox (a ring channel on every
robot's pose, as `agents.robot` has), puts a pose (heard by every other robot) and a command;
the tick ends when the world has every command. Nothing is decoded or computed, so what
this measures is what Zenoh, Python's callbacks and the scheduler cost per tick on this
machine: `bench_mission.py` prints the mission's tick next to it.
"""

from __future__ import annotations

import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from launcher.procs import BATCH_ENV

ROOT = Path(__file__).resolve().parents[1]

ROBOT = r"""
import queue, sys, zenoh
from launcher.procs import pin_from_env
from swarm.transport import direct, local_options, open_session
pin_from_env()
port, me, pose_size, cmd_size = (int(a) for a in sys.argv[1:5])
pose, cmd = b"p" * pose_size, b"c" * cmd_size
tick = queue.Queue()
with open_session(local_options(port, listen=False)) as s:
    pose_pub = s.declare_publisher(f"skeleton/pose/{me}")
    cmd_pub = s.declare_publisher(f"skeleton/cmd/{me}")
    poses = s.declare_subscriber("skeleton/pose/*", zenoh.handlers.RingChannel(1024))
    s.declare_subscriber(f"skeleton/sensors/{me}", direct(lambda smp: tick.put(len(smp.payload))))
    token = s.liveliness().declare_token(f"skeleton/alive/{me}")
    while tick.get() > 0:  # an empty payload: the end
        while poses.try_recv() is not None:
            pass
        pose_pub.put(pose)
        cmd_pub.put(cmd)
"""


def skeleton_ticks(
    robots: int,
    ticks: int,
    sensors_size: int,
    pose_size: int,
    cmd_size: int,
    pin: bool = True,
) -> tuple[float, np.ndarray]:
    """(wall seconds per tick, round trips [ms]: sensors out -> last command in) of `ticks`.

    With `pin`, the processes are placed on CPUs as `swarm up` places the mission's.
    """
    from launcher.procs import CPUS_ENV, available_cpus, cpu_placement

    world_cpu, robot_cpus = cpu_placement(robots, available_cpus() if pin else ())
    before = available_cpus()
    if world_cpu is not None:  # this process is the world: its Zenoh threads start below
        os.sched_setaffinity(0, {world_cpu})
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))  # for its helper threads
    try:
        sizes = (sensors_size, pose_size, cmd_size)
        return _ticks(robots, ticks, sizes, robot_cpus, CPUS_ENV)
    finally:
        if world_cpu is not None:
            os.sched_setaffinity(0, before)
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _ticks(
    robots: int,
    ticks: int,
    sizes: tuple[int, int, int],
    robot_cpus: list[int | None],
    cpus_env: str,
) -> tuple[float, np.ndarray]:
    from swarm.transport import direct, free_tcp_port, local_options, open_session

    sensors_size, pose_size, cmd_size = sizes
    port = free_tcp_port()
    answers: queue.Queue = queue.Queue()
    up: set[str] = set()
    all_up = threading.Event()

    def on_alive(sample) -> None:
        up.add(str(sample.key_expr))
        if len(up) == robots:
            all_up.set()

    with open_session(local_options(port, listen=True)) as s:
        # the world's main thread back to normal, its Zenoh threads under SCHED_BATCH, as
        # swarm up runs the world (launcher.procs); a no-op when nothing was changed
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        s.liveliness().declare_subscriber("skeleton/alive/*", direct(on_alive), history=True)
        s.declare_subscriber("skeleton/cmd/*", direct(lambda _s: answers.put(time.perf_counter())))
        pubs = [s.declare_publisher(f"skeleton/sensors/{i}") for i in range(robots)]
        args = [str(port), "", str(pose_size), str(cmd_size)]
        procs = []
        for i in range(robots):
            args[1] = str(i)
            env = dict(os.environ)
            if robot_cpus[i] is not None:  # as swarm up places a robot
                env[cpus_env] = str(robot_cpus[i])
                env[BATCH_ENV] = "1"
            procs.append(subprocess.Popen([sys.executable, "-c", ROBOT, *args], cwd=ROOT, env=env))
        try:
            if not all_up.wait(60):
                raise RuntimeError("the skeleton robots did not come up")
            payload = b"s" * sensors_size
            warm = 200  # ticks before the mesh between the robots has surely formed
            rtt, t0 = [], 0.0
            for k in range(warm + ticks):
                if k == warm:
                    t0 = time.perf_counter()
                start = time.perf_counter()
                for pub in pubs:
                    pub.put(payload)
                last = start
                for _ in range(robots):
                    last = answers.get(timeout=10)
                rtt.append((last - start) * 1e3)
            wall = time.perf_counter() - t0
        finally:
            for pub in pubs:
                pub.put(b"")
            for p in procs:
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(10)
    return wall / ticks, np.asarray(rtt[warm:])
