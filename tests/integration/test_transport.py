"""Transport flags and real zenoh sessions over loopback (DESIGN.md §8, §9)."""

from __future__ import annotations

import argparse
import functools
import json
import queue
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
import zenoh

import launcher.up as up_mod
from benchmarks.bench_scale import scenario as wedge_scenario
from launcher.procs import end_process, spawn
from launcher.up import largest_put_bytes, local_env, transport_args
from sim_world.scenario import load_scenario
from swarm.transport import (
    AUTOCONNECT_STRATEGY_KEYS,
    LISTEN_PORT_FLOOR,
    LOCAL_CONNECT_RETRY,
    LOW_LATENCY_KEYS,
    LOW_LATENCY_MAX_PUT_B,
    LOW_LATENCY_MAX_ROBOTS,
    PEER_DIAL_STRATEGY,
    RUNTIME_LOCAL,
    TransportConfigError,
    ZenohOptions,
    add_zenoh_arguments,
    direct,
    ephemeral_port_range,
    free_tcp_port,
    local_connect_endpoint,
    local_options,
    make_config,
    open_session,
    options_from_args,
)

TIMEOUT_S = 10.0


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_zenoh_arguments(p)
    return p.parse_args(argv)


# -- flags ------------------------------------------------------------------------------------


def test_defaults_give_a_plain_peer() -> None:
    assert options_from_args(parse([])) == ZenohOptions()


def test_flags_become_options() -> None:
    opts = options_from_args(
        parse(
            [
                "--connect", "tcp/10.0.0.1:7447",
                "--connect", "tcp/[::1]:7448",
                "--listen", "tcp/127.0.0.1:0",
                "--mode", "client",
                "--swarm-id", "lab",
                "--lease-ms", "1000",
                "--no-multicast",
                "--low-latency",
            ]
        )
    )  # fmt: skip
    assert opts == ZenohOptions(
        mode="client",
        connect=("tcp/10.0.0.1:7447", "tcp/[::1]:7448"),
        listen=("tcp/127.0.0.1:0",),
        swarm_id="lab",
        lease_ms=1000,
        multicast=False,
        low_latency=True,
    )
    assert options_from_args(parse([])).low_latency is False


@pytest.fixture
def bad_config(tmp_path: Path) -> str:
    p = tmp_path / "bad.json5"
    p.write_text('{ mode: "peer", ')
    return str(p)


@pytest.fixture
def unknown_key_config(tmp_path: Path) -> str:
    p = tmp_path / "unknown.json5"
    p.write_text("{ banana: 1 }")
    return str(p)


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--connect", "127.0.0.1:7447"], "--connect"),
        (["--connect", "tcp/127.0.0.1"], "--connect"),
        (["--connect", "tcp/127.0.0.1:99999"], "--connect"),
        (["--listen", "nonsense"], "--listen"),
        (["--listen", ""], "--listen"),
        (["--zenoh-config", "/nonexistent/zenoh.json5"], "--zenoh-config"),
        (["--zenoh-config", "BAD"], "--zenoh-config"),
        (["--zenoh-config", "UNKNOWN"], "--zenoh-config"),
        (["--swarm-id", "a/b"], "--swarm-id"),
        (["--swarm-id", ""], "--swarm-id"),
        (["--lease-ms", "0"], "--lease-ms"),
        (["--no-multicast", "--multicast-interface", "lo"], "--multicast-interface"),
    ],
)
def test_bad_flags_give_one_line_errors_naming_the_flag(
    argv: list[str], flag: str, bad_config: str, unknown_key_config: str
) -> None:
    argv = [{"BAD": bad_config, "UNKNOWN": unknown_key_config}.get(a, a) for a in argv]
    with pytest.raises(TransportConfigError) as err:
        options_from_args(parse(argv))
    msg = str(err.value)
    assert msg.startswith(flag), msg
    assert "\n" not in msg and len(msg) < 400, msg
    assert ".rs:" not in msg, msg  # no Rust source locations


def test_bad_mode_in_a_namespace_is_rejected() -> None:
    with pytest.raises(TransportConfigError, match=r"^--mode"):
        options_from_args(argparse.Namespace(mode="server"))


def test_config_file_mode_is_kept_unless_mode_is_given(tmp_path: Path) -> None:
    p = tmp_path / "client.json5"
    p.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7447"] } }')
    assert options_from_args(parse(["--zenoh-config", str(p)])).mode == "client"
    assert options_from_args(parse(["--zenoh-config", str(p), "--mode", "peer"])).mode == "peer"


def test_make_config_applies_options_over_the_file(tmp_path: Path) -> None:
    p = tmp_path / "z.json5"
    p.write_text('{ mode: "peer", connect: { endpoints: ["tcp/127.0.0.1:1"] } }')
    conf = make_config(
        ZenohOptions(
            config_file=str(p),
            listen=("tcp/127.0.0.1:0",),
            lease_ms=1000,
            multicast_interface="127.0.0.1",
        )
    )
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1"]  # from the file
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 1000
    assert json.loads(conf.get_json("scouting/multicast/interface")) == "127.0.0.1"


def test_peers_dial_only_the_greater_zid_unless_the_file_says_otherwise(tmp_path: Path) -> None:
    conf = make_config(ZenohOptions())
    for key in AUTOCONNECT_STRATEGY_KEYS:
        assert json.loads(conf.get_json(key)) == PEER_DIAL_STRATEGY
    p = tmp_path / "z.json5"
    p.write_text('{ scouting: { gossip: { autoconnect_strategy: "always" } } }')
    conf = make_config(ZenohOptions(config_file=str(p)))
    assert json.loads(conf.get_json("scouting/gossip/autoconnect_strategy")) == "always"
    assert json.loads(conf.get_json("scouting/multicast/autoconnect_strategy")) == (
        PEER_DIAL_STRATEGY
    )


def test_low_latency_turns_on_zenohs_low_latency_transport_without_qos() -> None:
    conf = make_config(ZenohOptions(low_latency=True))
    assert dict(LOW_LATENCY_KEYS) == {
        "transport/unicast/lowlatency": True,
        "transport/unicast/qos/enabled": False,
    }
    for key, value in LOW_LATENCY_KEYS:
        assert json.loads(conf.get_json(key)) == value
    plain = make_config(ZenohOptions())
    assert json.loads(plain.get_json("transport/unicast/lowlatency")) is False


def test_a_local_run_uses_low_latency_only_while_its_puts_fit(tmp_path: Path) -> None:
    sc = load_scenario("paper-fig16")
    assert largest_put_bytes(sc) < LOW_LATENCY_MAX_PUT_B
    assert "--low-latency" in transport_args(sc)
    assert "--low-latency" not in transport_args(sc, secure=True)  # its TLS router decides
    # a lidar of 10,000 beams: 40 kB of sensors a tick, too large for it
    data = yaml.safe_load(Path(sc.path).read_text())
    data.setdefault("robot", {}).setdefault("lidar", {})["beams"] = 10_000
    big = tmp_path / "big-lidar.yaml"
    big.write_text(yaml.safe_dump(data))
    sc_big = load_scenario(str(big))
    assert largest_put_bytes(sc_big) > 40_000
    assert "--low-latency" not in transport_args(sc_big)


@pytest.mark.parametrize(
    ("robots", "low_latency"),
    [(5, True), (LOW_LATENCY_MAX_ROBOTS, True), (25, False), (50, False)],
)
def test_a_local_run_uses_low_latency_only_for_a_team_its_mesh_forms_with(
    tmp_path: Path, robots: int, low_latency: bool
) -> None:
    path = wedge_scenario(robots, 10.0, tmp_path)  # bench_scale's open-field wedge
    sc = load_scenario(str(path))
    assert largest_put_bytes(sc) < LOW_LATENCY_MAX_PUT_B  # the size alone would allow it
    assert ("--low-latency" in transport_args(sc)) is low_latency


@pytest.mark.parametrize("robots", [5, LOW_LATENCY_MAX_ROBOTS, 25])
def test_only_a_local_low_latency_run_gets_the_local_runtime(
    tmp_path: Path, robots: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    sc = load_scenario(str(wedge_scenario(robots, 10.0, tmp_path)))
    low_latency = "--low-latency" in transport_args(sc)
    assert local_env(sc) == ({"ZENOH_RUNTIME": RUNTIME_LOCAL} if low_latency else {})
    assert local_env(sc, secure=True) == {}  # through its TLS router: Zenoh's runtime as it is
    monkeypatch.setattr(up_mod, "USER_RUNTIME", "(rx: (worker_threads: 2))")
    assert local_env(sc) == {}  # the user's own ZENOH_RUNTIME is passed on untouched


THREAD_NAMES = r"""
import glob, sys, time
from swarm.transport import free_tcp_port, local_options, open_session
port = free_tcp_port()
with open_session(local_options(port, listen=True)) as world:
    got = []
    world.declare_subscriber("threads/ping", lambda s: got.append(1))
    with open_session(local_options(port, listen=False)) as robot:  # a link, dialled and accepted
        pub = robot.declare_publisher("threads/ping")
        deadline = time.monotonic() + 20
        while not got:  # until a message came over the link: every runtime it needs is up
            assert time.monotonic() < deadline, "no message over the link"
            pub.put(b"x")
            time.sleep(0.01)  # put rate, not synchronisation
        tasks = glob.glob("/proc/self/task/*/comm")
        print(" ".join(sorted({open(f).read().strip().rstrip("0123456789") for f in tasks})))
"""


@pytest.mark.integration
@pytest.mark.timeout(60)
@pytest.mark.parametrize("runtime", ["local", "default"])
def test_a_child_given_the_local_runtime_runs_its_links_on_one_runtime(
    tmp_path: Path, runtime: str
) -> None:
    """The environment `spawn` adds reaches Zenoh in the child, although the child imports
    swarm.transport (which sets our default only where none is set) before its session: with
    it, a link dialled and accepted and a message over it start no acceptor's and no receive
    threads (the `net` runtime's do it all); without it, they start both."""
    sc = load_scenario("paper-fig16")
    env = local_env(sc) if runtime == "local" else {}
    log = tmp_path / "child.log"
    proc = spawn([sys.executable, "-c", THREAD_NAMES], log, extra_env=env)
    try:
        assert proc.wait(timeout=45) == 0, log.read_text()
    except subprocess.TimeoutExpired:
        pytest.fail(f"the child did not finish: {log.read_text()}")
    finally:
        end_process(proc)
    names = log.read_text().split()
    assert "net-" in names, names
    assert ("acc-" in names) is (runtime == "default"), names
    assert ("rx-" in names) is (runtime == "default"), names


def test_local_options_are_loopback_peers_without_multicast() -> None:
    world = local_options(7447, listen=True)
    robot = local_options(7447, listen=False, lease_ms=500)
    assert world.listen == ("tcp/127.0.0.1:7447",) and world.connect == ()
    # the world's endpoint, retried every 50 ms at first: the robots start with the world
    assert robot.connect == (f"tcp/127.0.0.1:7447#{LOCAL_CONNECT_RETRY}",)
    assert robot.connect == (local_connect_endpoint(7447),)
    assert robot.listen == ("tcp/127.0.0.1:0",)
    assert world.multicast is False and robot.multicast is False
    assert world.mode == robot.mode == "peer"
    assert robot.lease_ms == 500
    conf = make_config(robot)
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("connect/endpoints")) == [local_connect_endpoint(7447)]


def test_free_tcp_port_is_a_port_below_the_ephemeral_range() -> None:
    """Below the range the kernel hands to outgoing connections and `:0` listeners, so none
    of them can take it before the world listens on it."""
    ports = {free_tcp_port() for _ in range(20)}
    assert all(1024 <= p <= 65535 for p in ports)
    rng = ephemeral_port_range()
    if rng is not None and rng[0] > LISTEN_PORT_FLOOR + 1:
        assert all(LISTEN_PORT_FLOOR <= p < rng[0] for p in ports), (ports, rng)
        assert len(ports) > 1  # picked at random: two runs at once rarely meet
    for p in ports:  # free: a listener may bind it
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            sock.bind(("127.0.0.1", p))


# -- real sessions ------------------------------------------------------------------------------


def put_until(pub: zenoh.Publisher, payload: bytes, done: threading.Event) -> bool:
    """Publish until `done` is set (discovery is asynchronous) or the timeout expires."""
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        pub.put(payload)
        if done.wait(0.05):
            return True
    return False


@pytest.mark.integration
def test_put_reaches_subscriber_between_world_and_robot() -> None:
    port = free_tcp_port()
    got: queue.Queue[bytes] = queue.Queue()
    done = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        got.put(sample.payload.to_bytes())
        done.set()

    with (
        open_session(local_options(port, listen=True)) as world,
        open_session(local_options(port, listen=False)) as robot,
    ):
        world.declare_subscriber("swarm/test/robot/1/cmd", on_sample)
        pub = robot.declare_publisher(
            "swarm/test/robot/1/cmd", congestion_control=zenoh.CongestionControl.DROP
        )
        assert put_until(pub, b"hello", done)
        assert got.get(timeout=1) == b"hello"


@pytest.mark.integration
def test_a_zenoh_thread_keeps_its_python_thread_state_between_direct_callbacks() -> None:
    """`direct` callbacks run on Zenoh's threads; each thread keeps its Python thread state
    from one callback to the next (`keep_thread_state`) instead of making one per message.
    A `threading.local` lives in that state: what one callback left there, the next on the
    same thread finds."""
    port = free_tcp_port()
    mine = threading.local()
    runs: list[tuple[int, bool]] = []  # (thread, whether its state was there already)
    enough = threading.Event()

    def on_sample(_sample: zenoh.Sample) -> None:
        runs.append((threading.get_ident(), getattr(mine, "here", False)))
        mine.here = True
        if len(runs) >= 50:
            enough.set()

    with (
        open_session(local_options(port, listen=True)) as world,
        open_session(local_options(port, listen=False)) as robot,
    ):
        world.declare_subscriber("swarm/test/robot/1/cmd", direct(on_sample))
        pub = robot.declare_publisher("swarm/test/robot/1/cmd")
        assert put_until(pub, b"x", enough)
    seen: set[int] = set()
    again = []
    for thread, kept in runs:
        if thread in seen:
            again.append(kept)
        seen.add(thread)
    assert again, f"no Zenoh thread ran two callbacks: {runs}"
    assert all(again), f"a thread lost its state between callbacks: {runs}"


@pytest.mark.integration
def test_robots_hear_each_other_through_gossip_and_after_the_world_left() -> None:
    port = free_tcp_port()
    done = threading.Event()
    with (
        open_session(local_options(port, listen=True)) as world,
        open_session(local_options(port, listen=False)) as r1,
        open_session(local_options(port, listen=False)) as r2,
    ):
        r2.declare_subscriber("swarm/test/robot/1/pose", lambda s: done.set())
        pub = r1.declare_publisher("swarm/test/robot/1/pose")
        assert put_until(pub, b"pose", done)
        # the robots are directly connected: they do not need the world any more
        world.close()
        done.clear()
        assert put_until(pub, b"pose", done)


def links_per_peer(session: zenoh.Session) -> dict[str, int]:
    """{peer ZID: links of our session to it}, from Zenoh's admin space."""
    links: dict[str, int] = {}
    zid = str(session.info.zid())
    for reply in session.get(f"@/{zid}/session/transport/unicast/*/link/*", timeout=TIMEOUT_S):
        if reply.ok is not None:
            peer = str(reply.ok.key_expr).split("/")[5]
            links[peer] = links.get(peer, 0) + 1
    return links


@pytest.mark.integration
@pytest.mark.parametrize(("world_low", "robot_low"), [(True, True), (True, False)])
def test_low_latency_sessions_carry_the_largest_put_allowed_and_talk_to_plain_ones(
    world_low: bool, robot_low: bool
) -> None:
    """A put of LOW_LATENCY_MAX_PUT_B after small ones arrives (the first put above ~48 kB
    was lost with the low-latency transport: eclipse-zenoh 1.10.2), and a session without
    the low-latency transport still talks to one with it."""
    port = free_tcp_port()
    got: queue.Queue[int] = queue.Queue()
    heard = threading.Event()
    with (
        open_session(local_options(port, listen=True, low_latency=world_low)) as world,
        open_session(local_options(port, listen=False, low_latency=robot_low)) as robot,
    ):
        robot.declare_subscriber(
            "swarm/test/big", lambda s: (got.put(len(s.payload.to_bytes())), heard.set())
        )
        pub = world.declare_publisher("swarm/test/big")
        assert put_until(pub, b"small", heard)
        for size in (1_500, LOW_LATENCY_MAX_PUT_B):
            pub.put(b"x" * size)
            while (n := got.get(timeout=TIMEOUT_S)) != size:
                assert n == len(b"small"), n  # only put_until's leftovers come before


@pytest.mark.integration
def test_each_pair_of_local_peers_shares_one_link() -> None:
    """Robots that learn of each other by gossip dial once, not both at the same moment: two
    links under one Zenoh session carried declarations and data out of order (see
    PEER_DIAL_STRATEGY). With Zenoh's default every robot pair here had two links. (Not the
    low-latency transport: listing its links in the admin space panics in eclipse-zenoh
    1.10.2, "there is no reactor running".)"""
    port = free_tcp_port()
    plain = functools.partial(local_options, port, low_latency=False)
    with (
        open_session(plain(listen=True)) as world,
        open_session(plain(listen=False)) as r1,
        open_session(plain(listen=False)) as r2,
        open_session(plain(listen=False)) as r3,
    ):
        robots = (r1, r2, r3)
        heard = [threading.Event() for _ in robots]
        subs = [
            r.declare_subscriber(f"swarm/test/links/{i}", lambda _s, e=heard[i]: e.set())
            for i, r in enumerate(robots)
        ]
        for i, r in enumerate(robots):  # every robot reaches every other one directly
            pub = r.declare_publisher(f"swarm/test/links/{(i + 1) % 3}")
            assert put_until(pub, b"x", heard[(i + 1) % 3])
            pub2 = r.declare_publisher(f"swarm/test/links/{(i + 2) % 3}")
            heard[(i + 2) % 3].clear()
            assert put_until(pub2, b"x", heard[(i + 2) % 3])
        for s in (world, *robots):
            links = links_per_peer(s)
            assert len(links) == 3 and set(links.values()) == {1}, links
        for sub in subs:
            sub.undeclare()


@pytest.mark.integration
def test_liveliness_token_is_seen_and_its_delete_arrives_after_undeclare() -> None:
    port = free_tcp_port()
    samples: queue.Queue[tuple[str, zenoh.SampleKind]] = queue.Queue()

    def on_change(sample: zenoh.Sample) -> None:
        samples.put((str(sample.key_expr), sample.kind))

    with (
        open_session(local_options(port, listen=True)) as world,
        open_session(local_options(port, listen=False)) as robot,
    ):
        token = robot.liveliness().declare_token("swarm/test/robot/3/alive")
        world.liveliness().declare_subscriber("swarm/test/robot/*/alive", on_change, history=True)
        assert samples.get(timeout=TIMEOUT_S) == ("swarm/test/robot/3/alive", zenoh.SampleKind.PUT)
        token.undeclare()
        assert samples.get(timeout=TIMEOUT_S) == (
            "swarm/test/robot/3/alive",
            zenoh.SampleKind.DELETE,
        )
