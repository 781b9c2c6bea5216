"""`swarm world` as a real process, driven by a scripted robot client over real Zenoh.

The client (this test's own session) holds the robots' liveliness tokens, answers every
sensors message with a wheel command, and records what the world sent: ticks, encoder counts,
lidar ranges, ground truth. Lockstep checks the tick protocol and the report; realtime checks
the watchdog that stops a robot whose commands went stale.
"""

from __future__ import annotations

import json
import math
import queue
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import yaml

from launcher.up import end_process, spawn
from swarm.keys import Keys
from swarm.messages import CmdMsg, SensorsMsg, TruthMsg, decode, encode
from swarm.transport import direct, free_tcp_port, local_options, open_session

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

W_FORWARD = 8.0  # [rad/s] both wheels of robot 1: v = 0.4 m/s
LINES = 1024
DT = 0.1
WALL_X = 3.0  # [m] a wall across robot 2's path: its forward beam reads WALL_X - x0


def _scenario(tmp: Path, duration: float) -> Path:
    data = {
        "name": "scripted",
        "dt": DT,
        "duration": duration,
        "formation": {"shape": "column", "spacing": 1.3},
        "robots": [{"nrid": 1, "pose": [0.0, 0.0, 0.0]}, {"nrid": 2, "pose": [0.0, -3.0, 0.0]}],
        "goal": [50.0, 0.0],
        "obstacles": [{"type": "wall", "from": [WALL_X + 0.1, -5], "to": [WALL_X + 0.1, -1],
                       "thickness": 0.2}],
    }  # fmt: skip
    path = tmp / "scripted.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


class ScriptedRobots:
    """Answers sensors for robots 1 and 2: robot 1 drives straight, robot 2 stands still.

    Its callbacks run where the samples arrive (`direct`), so `arrivals` keeps the order in
    which the world's messages came over its one link: ("sensors", nRID, tick), ("truth", 0,
    tick)."""

    def __init__(
        self,
        session,
        keys: Keys,
        answer_robot1_until_tick: int | None = None,
        forge_robot2: bool = False,
    ):
        self.forge_robot2 = forge_robot2
        self.sensors: dict[int, list[SensorsMsg]] = {1: [], 2: []}
        self.truth: list[TruthMsg] = []
        self.arrivals: list[tuple[str, int, int]] = []
        self.ticks: queue.Queue = queue.Queue()
        self.until = answer_robot1_until_tick
        self.lock = threading.Lock()
        self.pubs = {n: session.declare_publisher(keys.cmd(n)) for n in (1, 2)}
        self.subs = [
            session.declare_subscriber(keys.sensors(n), direct(self._on_sensors)) for n in (1, 2)
        ]
        self.subs.append(session.declare_subscriber(keys.truth, direct(self._on_truth)))
        self.tokens = [session.liveliness().declare_token(keys.alive(n)) for n in (1, 2)]

    def _on_sensors(self, sample) -> None:
        msg = decode(SensorsMsg, sample.payload.to_bytes())
        with self.lock:
            self.sensors[msg.nrid].append(msg)
            self.arrivals.append(("sensors", msg.nrid, msg.tick))
        w = W_FORWARD if msg.nrid == 1 else 0.0
        if msg.nrid == 1 and self.until is not None and msg.tick > self.until:
            return  # robot 1's "process" stops answering
        self.pubs[msg.nrid].put(encode(CmdMsg(msg.nrid, msg.tick + 1, msg.tick, w, w)))
        if msg.nrid == 2 and self.forge_robot2:
            # After robot 2's own "stand still": a command for a tick not given yet, and a
            # replay of one already answered, both driving it forward.
            forged = [msg.tick + 5] + ([msg.tick - 3] if msg.tick >= 3 else [])
            for tick in forged:
                self.pubs[2].put(encode(CmdMsg(2, msg.tick + 1, tick, W_FORWARD, W_FORWARD)))
        self.ticks.put(msg.tick)

    def _on_truth(self, sample) -> None:
        msg = decode(TruthMsg, sample.payload.to_bytes())
        with self.lock:
            self.truth.append(msg)
            self.arrivals.append(("truth", 0, msg.tick))

    def close(self) -> None:
        for t in self.tokens:
            t.undeclare()
        for s in self.subs:
            s.undeclare()


def _run_world(
    tmp_path: Path, duration: float, extra: list[str], until: int | None, forge: bool = False
):
    port = free_tcp_port()
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "launcher.cli", "world", "--scenario",
           str(_scenario(tmp_path, duration)), "--out", str(out), "--listen",
           f"tcp/127.0.0.1:{port}", "--no-multicast", "--no-record", *extra]  # fmt: skip
    with open_session(local_options(port, listen=False)) as session:
        client = ScriptedRobots(session, Keys(), until, forge)
        world = spawn(cmd, tmp_path / "world.log")
        try:
            world.wait(timeout=90)
        except subprocess.TimeoutExpired:
            pytest.fail("the world did not end: " + (tmp_path / "world.log").read_text()[-2000:])
        finally:
            end_process(world)
            client.close()
    report = json.loads((out / "report.json").read_text())
    return client, report, world.returncode


def test_lockstep_world_serves_ticks_sensors_and_a_report(tmp_path):
    client, report, code = _run_world(tmp_path, 3.0, [], None)
    assert code == 1 and report["outcome"] == "duration 3 s exceeded"
    ticks = [m.tick for m in client.sensors[1]]
    assert ticks == list(range(len(ticks))) and len(ticks) == 30  # every tick, in order, once
    assert [m.tick for m in client.sensors[2]] == ticks
    assert all(math.isclose(m.t, m.tick * DT) for m in client.sensors[1])
    # Encoders: w dt Z / 2 pi = 130.4 ticks per step, integer, the remainder carried.
    per_step = W_FORWARD * DT * LINES / (2 * math.pi)
    counts = [m.ticks_left for m in client.sensors[1][1:]]
    assert all(c in (math.floor(per_step), math.ceil(per_step)) for c in counts)
    assert abs(sum(counts) - per_step * len(counts)) < 1.0
    assert all(m.ticks_left == m.ticks_right == 0 for m in client.sensors[2])
    # Lidar: 360 beams; robot 2's forward beam (angle 0 is index 180) sees the wall.
    r2 = client.sensors[2][-1].ranges
    assert len(r2) == 360 and r2[180] == pytest.approx(WALL_X, abs=1e-4)
    # The report, from ground truth: robot 1 drove 0.4 m/s for 30 steps (the last command
    # answered tick 29, applied during the 30th step).
    assert report["ticks"] == 30 and report["sim_time"] == pytest.approx(3.0)
    x1, y1, _ = report["robots"]["1"]["final_pose"]
    assert x1 == pytest.approx(0.4 * 3.0, abs=1e-3) and y1 == pytest.approx(0.0, abs=1e-6)
    assert report["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    assert report["timing"]["tick_round_trip_ms"]["n"] == 30


def test_realtime_watchdog_stops_a_robot_whose_commands_went_stale(tmp_path):
    stop_after = 10  # robot 1 is answered for ticks 0..10, then never again
    client, report, _ = _run_world(tmp_path, 3.0, ["--realtime"], stop_after)
    poses = [(t.tick, float(t.poses[0, 0])) for t in client.truth]
    moving = [x for tick, x in poses if tick <= stop_after + 1]
    assert moving[-1] > 0.3, "robot 1 drove while it was answered"
    # After the watchdog's 0.5 s (5 ticks) plus one tick, robot 1 stands still.
    settled = [x for tick, x in poses if tick >= stop_after + 7]
    assert settled, "the run went on long enough to see the watchdog act"
    assert max(settled) - min(settled) < 1e-9
    assert report["robots"]["1"]["final_pose"][0] == pytest.approx(settled[-1])


@pytest.mark.parametrize("clock", [[], ["--realtime"]], ids=["lockstep", "realtime"])
def test_commands_for_ticks_not_given_or_already_answered_never_move_a_robot(tmp_path, clock):
    client, report, _ = _run_world(tmp_path, 2.0, clock, None, forge=True)
    forged = sum(1 + (m.tick >= 3) for m in client.sensors[2])
    assert forged > 10
    # Robot 2 was told to stand still by its own commands; every forged one would drive it.
    assert max(abs(float(t.poses[1, 0])) for t in client.truth) < 1e-9
    assert report["robots"]["2"]["final_pose"][0] == pytest.approx(0.0, abs=1e-9)
    assert report["rejected_messages"].get("cmd", 0) >= forged - 2  # the last may come late
    x1 = report["robots"]["1"]["final_pose"][0]
    assert x1 > 0.3, "robot 1's own commands were applied"


@pytest.mark.parametrize(
    ("extra", "after_truth"),
    [pytest.param([], set(), id="every-robot-first"), (["--sensors-last", "2"], {2})],
)
def test_a_tick_starts_before_its_truth_message_except_for_the_sensors_last(
    tmp_path, extra, after_truth
):
    """The world starts the next tick (clock, sensors) as soon as the step is checkpointed,
    before the recording frame and the truth message of that state; the robots named by
    --sensors-last (swarm up: those on the world's CPU) get theirs after the truth message."""
    client, report, _ = _run_world(tmp_path, 2.0, extra, None)
    assert report["ticks"] == 20
    where = {event: k for k, event in enumerate(client.arrivals)}
    truths = [tick for kind, _, tick in client.arrivals if kind == "truth"]
    assert truths == list(range(1, 21))
    for tick in range(1, 20):  # states 1..19 each start a tick; the last, 20, ends the run
        for nrid in (1, 2):
            late = where[("sensors", nrid, tick)] > where[("truth", 0, tick)]
            assert late == (nrid in after_truth), (nrid, tick, client.arrivals[:12])
    # the state that ended the run got its truth message and no sensors
    assert ("sensors", 1, 20) not in where and ("sensors", 2, 20) not in where


def test_sensors_last_must_name_robots_of_the_mission(tmp_path):
    port = free_tcp_port()
    cmd = [sys.executable, "-m", "launcher.cli", "world", "--scenario",
           str(_scenario(tmp_path, 1.0)), "--out", str(tmp_path / "run"), "--listen",
           f"tcp/127.0.0.1:{port}", "--no-multicast", "--no-record"]  # fmt: skip
    for value, says in (("2,7", "robot 7 is not in the mission"), ("x", "comma list of nRIDs")):
        r = subprocess.run(
            [*cmd, "--sensors-last", value], capture_output=True, text=True, timeout=60
        )
        assert r.returncode == 2 and says in r.stderr, r.stderr
        assert "Traceback" not in r.stderr
    assert not (tmp_path / "run" / "report.json").exists()
