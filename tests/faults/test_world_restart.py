"""The world killed (SIGKILL) and restarted with `swarm world --resume RUN_DIR`.

Real processes over real Zenoh: a world and five robots started the way `swarm up` starts
them. While the world is gone the robots get no sensors, so they send no commands and nothing
moves; the restarted world goes on from its last checkpoint, not from the scenario's start,
and the report says so.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import numpy as np
import pytest

from launcher.up import end_process, spawn
from sim_world.scenario import load_scenario
from swarm.transport import free_tcp_port, local_robot_args
from tests.support.checkpoints import checkpoint_tick, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

KILL_AT_TICK = 150  # the world dies after this many ticks (15 s of the mission)


def test_world_restart_resumes_from_checkpoint_and_mission_continues(tmp_path):
    sc = load_scenario("corridor")
    run = tmp_path / "run"
    run.mkdir()
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    common = ["--swarm-id", "restart-test", "--no-multicast", "--lease-ms", "1000"]
    robot_at = local_robot_args(port)  # as swarm up starts a robot
    cli = [sys.executable, "-m", "launcher.cli"]
    world_cmd = [*cli, "world", "--listen", endpoint, "--no-record", *common]
    procs: list[subprocess.Popen] = []
    try:
        world = spawn(
            [*world_cmd, "--scenario", "corridor", "--out", str(run)], tmp_path / "world1.log"
        )
        procs.append(world)
        for s in sc.mission.starts:
            procs.append(
                spawn(
                    [*cli, "robot", "--nrid", str(s.nrid), *robot_at, *common],
                    tmp_path / f"robot{s.nrid}.log",
                )
            )
        wait_for(lambda: checkpoint_tick(run) >= KILL_AT_TICK, 120, "the world to run")
        world.send_signal(signal.SIGKILL)
        world.wait(10)
        died_at = checkpoint_tick(run)
        robots = procs[1:]
        assert all(p.poll() is None for p in robots), "robots must outlive the world"

        resumed = spawn([*world_cmd, "--resume", str(run)], tmp_path / "world2.log")
        procs.append(resumed)
        resumed.wait(240)
        report = json.loads((run / "report.json").read_text())
    finally:
        for p in procs:
            end_process(p, grace_s=3.0)

    assert resumed.returncode == 0, (tmp_path / "world2.log").read_text()[-2000:]
    assert report["success"] is True
    assert report["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    [resume] = report["resumed"]
    assert resume["tick"] == died_at >= KILL_AT_TICK  # from the checkpoint, not from tick 0
    # No robot acted while the world was gone: each command sequence goes on by one step, or
    # two when the robot had already taken the tick the checkpoint was written before.
    gaps = resume["cmd_seq_gap"]
    assert sorted(gaps) == ["1", "2", "3", "4", "5"]
    assert all(1 <= g <= 2 for g in gaps.values()), gaps
    assert report["ticks"] > died_at
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    assert any(e["kind"] == "resumed" for e in events)
    # The report covers the whole mission: modes seen before the crash are still there.
    assert report["modes"][0]["t"] < died_at * sc.mission.dt_s
    # ... and so does the trajectory: one row per tick, none lost or doubled by the crash
    with np.load(run / "trajectory.npz") as z:
        t = z["t"]
    assert len(t) == report["ticks"]
    np.testing.assert_allclose(np.diff(t), sc.mission.dt_s, rtol=1e-6)
