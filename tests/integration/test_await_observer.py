"""`swarm world --await-observer`: the first tick waits for a subscriber of the truth.

`swarm up` executes the scenario's faults from the truth's time, and its session opens after it
has spawned the robots. A world that started as soon as the robots were up could be seconds
into the mission before the launcher heard it, and then ran a `stop` and its `resume` at the
same moment (seen in a fault test: the freeze lasted no time). Real processes, real Zenoh.
"""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest
import zenoh

from launcher.up import end_process, spawn
from sim_world.scenario import load_scenario
from swarm.keys import Keys, nrid_from_key
from swarm.messages import TruthMsg, decode
from swarm.transport import direct, free_tcp_port, local_options, local_robot_args, open_session

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

SWARM_ID = "observer-test"
WAIT_S = 30.0  # [s] events that must come, if they come at all, come well within this
HELD_S = 3.0  # [s] with its robots up, a world that does not wait ticks within this (~0.3 s)


def test_the_first_tick_waits_for_a_truth_subscriber(tmp_path):
    sc = load_scenario("open-field")
    nrids = set(sc.mission.nrids)
    port = free_tcp_port()
    common = ["--swarm-id", SWARM_ID, "--no-multicast"]
    cli = [sys.executable, "-m", "launcher.cli"]
    world_cmd = [
        *cli, "world", "--listen", f"tcp/127.0.0.1:{port}", "--no-record", *common,
        "--scenario", "open-field", "--out", str(tmp_path / "run"), "--await-observer", "60",
    ]  # fmt: skip
    # A peer as the launcher is: it opens at once and connects once the world listens.
    watcher = local_options(port, listen=False, swarm_id=SWARM_ID)
    keys = Keys(SWARM_ID)
    tokens: set[int] = set()
    truths: list[TruthMsg] = []
    clocks: list[bytes] = []
    changed = threading.Condition()

    def on_alive(sample: zenoh.Sample) -> None:
        with changed:
            if sample.kind != zenoh.SampleKind.DELETE:
                tokens.add(nrid_from_key(str(sample.key_expr)))
            changed.notify_all()

    def on_clock(sample: zenoh.Sample) -> None:
        with changed:
            clocks.append(sample.payload.to_bytes())
            changed.notify_all()

    def on_truth(sample: zenoh.Sample) -> None:
        with changed:
            truths.append(decode(TruthMsg, sample.payload.to_bytes()))
            changed.notify_all()

    procs: list[subprocess.Popen] = [spawn(world_cmd, tmp_path / "world.log")]
    try:
        for n in sorted(nrids):
            cmd = [*cli, "robot", "--nrid", str(n), *local_robot_args(port), *common]
            procs.append(spawn(cmd, tmp_path / f"robot{n}.log"))
        with open_session(watcher) as session:
            session.liveliness().declare_subscriber(keys.all_alive, direct(on_alive), history=True)
            session.declare_subscriber(keys.clock, direct(on_clock))
            with changed:
                assert changed.wait_for(lambda: tokens >= nrids, timeout=WAIT_S), tokens
                # Every robot is up: a world that did not wait would be ticking now.
                ticked = bool(changed.wait_for(lambda: clocks, timeout=HELD_S))
            assert not ticked, "the world ticked with nobody subscribed to its truth"
            session.declare_subscriber(keys.truth, direct(on_truth))
            with changed:
                assert changed.wait_for(lambda: truths, timeout=WAIT_S)
                first = truths[0]
        assert first.tick == 1, f"the world ran {first.tick - 1} ticks before we subscribed"
    finally:
        for p in procs:
            end_process(p, grace_s=3.0)
