"""Every robot frozen (SIGSTOP) past the lease, then thawed (SIGCONT).

Real processes over real Zenoh: a world and five robots started the way `swarm up` starts
them. The world sees every robot's token go, as it does when it is the one frozen (its links
all time out at once) or cut off. That is not yet the end of the mission: the world waits,
without stepping, for a robot to come back (`sim_world.world.ALL_LOST_HOLD_S`), where it
used to end the run "all robots lost" at once; the thawed robots reconnect and fly on.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading

import pytest
import zenoh

from launcher.up import end_process, spawn
from sim_world.scenario import load_scenario
from swarm.keys import Keys, nrid_from_key
from swarm.messages import EventMsg, decode
from swarm.transport import (
    ZenohOptions,
    direct,
    free_tcp_port,
    local_connect_endpoint,
    local_robot_args,
    open_session,
)
from tests.support.checkpoints import checkpoint_tick, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

SWARM_ID = "freeze-test"
LEASE_MS = 1000
FREEZE_AT_TICK = 100  # the robots are stopped after this many ticks (10 s of the mission)


def test_a_world_that_lost_every_robot_waits_for_them_and_the_mission_goes_on(tmp_path):
    sc = load_scenario("open-field")
    nrids = set(sc.mission.nrids)
    run = tmp_path / "run"
    run.mkdir()
    port = free_tcp_port()
    common = ["--swarm-id", SWARM_ID, "--no-multicast", "--lease-ms", str(LEASE_MS)]
    cli = [sys.executable, "-m", "launcher.cli"]
    world_cmd = [*cli, "world", "--listen", f"tcp/127.0.0.1:{port}", "--no-record", *common]
    # A client of the world: it hears the robots' tokens, and the world's events.
    watcher = ZenohOptions(
        mode="client",
        connect=(local_connect_endpoint(port),),
        swarm_id=SWARM_ID,
        lease_ms=LEASE_MS,
        multicast=False,
    )
    tokens: set[int] = set()
    changed = threading.Condition()

    def on_alive(sample: zenoh.Sample) -> None:
        nrid = nrid_from_key(str(sample.key_expr))
        with changed:
            if sample.kind == zenoh.SampleKind.DELETE:
                tokens.discard(nrid)
            else:
                tokens.add(nrid)
            changed.notify_all()

    def wait_tokens(want: set[int], what: str) -> None:
        with changed:
            if not changed.wait_for(lambda: tokens == want, timeout=30):
                pytest.fail(f"timed out waiting for {what}: tokens {sorted(tokens)}")

    lost: set[str] = set()  # the world's own "robot N lost" events

    def on_event(sample: zenoh.Sample) -> None:
        msg = decode(EventMsg, sample.payload.to_bytes())
        if msg.source == "world" and msg.kind == "robot_lost":
            with changed:
                lost.add(msg.text)
                changed.notify_all()

    every_one_lost = {f"robot {n} lost" for n in nrids}

    procs: list[subprocess.Popen] = []
    world = spawn([*world_cmd, "--scenario", "open-field", "--out", str(run)], tmp_path / "w.log")
    procs.append(world)
    try:
        for s in sc.mission.starts:
            cmd = [*cli, "robot", "--nrid", str(s.nrid), *local_robot_args(port), *common]
            procs.append(spawn(cmd, tmp_path / f"robot{s.nrid}.log"))
        wait_for(lambda: checkpoint_tick(run) >= FREEZE_AT_TICK, 120, "the world to run")
        with open_session(watcher) as session:
            keys = Keys(SWARM_ID)
            session.liveliness().declare_subscriber(keys.all_alive, direct(on_alive), history=True)
            session.declare_subscriber(keys.events, direct(on_event))
            wait_tokens(nrids, "every robot's token through the world")
            robots = procs[1:]
            for p in robots:
                p.send_signal(signal.SIGSTOP)
            try:
                # The world itself must have taken every robot for lost (it polls the tokens
                # once a tick): thawed earlier, one could be back before it noticed.
                with changed:
                    if not changed.wait_for(lambda: lost >= every_one_lost, timeout=30):
                        pytest.fail(f"the world lost only {sorted(lost)}")
            finally:
                for p in robots:
                    p.send_signal(signal.SIGCONT)
        assert world.wait(240) == 0, (tmp_path / "w.log").read_text()[-2000:]
        report = json.loads((run / "report.json").read_text())
    finally:
        for p in procs:
            end_process(p, grace_s=3.0)

    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    logged_lost = {e["text"] for e in events if e["kind"] == "robot_lost"}
    back = {e["text"] for e in events if e["kind"] == "robot_back"}
    assert logged_lost == every_one_lost
    assert back == {f"robot {n} is back" for n in nrids}
    assert report["outcome"] == "goal reached"
    assert report["success"] is True
    assert report["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
