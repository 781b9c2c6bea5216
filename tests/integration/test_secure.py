"""The secure profile (issue 6): TLS with mutual authentication and the router's ACL.

One zenoh router (a real process, `python -m launcher.secure router`) holds the ACL and
listens on TLS only; every session here is a client of it over loopback, with the
certificates of one identity. Each denial test has a positive control: the same key, put by
an identity that may, is received by the same subscribers, so a profile that let everything
through (or nothing) fails.

Ordering, not sleeps: a denied put is followed, on the same session, by a query round trip
through the router (a reply proves the router has processed everything that session sent
before it), and only then does the allowed identity put. Had the router forwarded the
denied put, it would have reached the subscribers before the allowed one.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh

from launcher import secure
from swarm.keys import Keys
from swarm.messages import ClockMsg, decode

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(
        secure.certificate_backend() is None,
        reason="neither the cryptography package nor the openssl command is installed",
    ),
]

NRIDS = (1, 2, 3, 4, 5)  # open-field's robots
KEYS = Keys("default")
TIMEOUT_S = 10.0  # [s] deadline of every wait
MISSION_TIMEOUT_S = 60.0  # [s] wall-clock bound of the secure mission (about 7 s here)
INTRUDER = "intruder"  # signed by the swarm's CA, but named in no ACL subject


# -- helpers -------------------------------------------------------------------------------


def wait_until(pred: Callable[[], bool], what: str, timeout_s: float = TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.005)  # polling period of a condition with a deadline


class Inbox:
    """Payloads received by a subscriber, waited on with a deadline."""

    def __init__(self) -> None:
        self.items: list[tuple[str, bytes]] = []
        self.cond = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.cond:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes()))
            self.cond.notify_all()

    def payloads(self) -> list[bytes]:
        with self.cond:
            return [p for _, p in self.items]

    def seen_keys(self) -> list[str]:
        with self.cond:
            return [k for k, _ in self.items]

    def wait_for(self, payload: bytes, timeout_s: float = TIMEOUT_S) -> None:
        with self.cond:
            ok = self.cond.wait_for(lambda: payload in [p for _, p in self.items], timeout_s)
        assert ok, f"{payload!r} never arrived; got {self.payloads()!r}"


def spawn(cmd: list[str], log: Path, env: dict[str, str] | None = None) -> subprocess.Popen:
    with log.open("wb") as f:
        return subprocess.Popen(
            cmd,
            stdout=f,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            env=env,
        )


def end(proc: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL, by the PID we hold."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


@contextlib.contextmanager
def router_process(run: secure.SecureRun, log: Path) -> Iterator[subprocess.Popen]:
    proc = secure.start_router(run, log)
    try:
        yield proc
    finally:
        end(proc)


def client_conf(certs: Path, name: str | None, endpoint: str) -> zenoh.Config:
    return zenoh.Config.from_json5(json.dumps(secure.client_config(certs, name, [endpoint])))


@pytest.fixture(scope="module")
def swarm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[secure.SecureRun]:
    out = tmp_path_factory.mktemp("secure")
    secure.make_certs(out / "certs", NRIDS, extra_names=(INTRUDER,))
    run = secure.prepare(out, NRIDS, certs_dir=out / "certs")
    with router_process(run, out / "router.log"):
        yield run


@pytest.fixture
def open_as(swarm: secure.SecureRun) -> Iterator[Callable[[str], zenoh.Session]]:
    """open_as(name): a client session with `name`'s certificate, closed after the test."""
    sessions: list[zenoh.Session] = []

    def opener(name: str) -> zenoh.Session:
        conf = (
            zenoh.Config.from_file(str(swarm.configs[name]))
            if name in swarm.configs
            else client_conf(swarm.certs, name, swarm.endpoint)
        )
        s = zenoh.open(conf)
        sessions.append(s)
        return s

    try:
        yield opener
    finally:
        for s in reversed(sessions):
            s.close()


def answers(session: zenoh.Session, key: str = KEYS.mission) -> list[bytes]:
    """Payloads of every reply to a query sent to all queryables on `key`."""
    replies = session.get(key, target=zenoh.QueryTarget.ALL, timeout=TIMEOUT_S)
    return sorted(r.ok.payload.to_bytes() for r in replies if r.ok is not None)


def round_trip(session: zenoh.Session) -> None:
    """A query answered through the router: everything `session` sent before is processed.

    Asked again while the world's queryable is not yet known to the router (a fresh
    session): any later answer still proves the order.
    """
    wait_until(lambda: b"real" in answers(session), f"the world's answer on {KEYS.mission}")


@pytest.fixture
def mission_server(open_as) -> zenoh.Session:
    """A session with the world's certificate serving the mission queryable (b"real")."""
    world = open_as(secure.WORLD)
    world.declare_queryable(KEYS.mission, lambda q: q.reply(KEYS.mission, b"real"))
    return world


def matched(pub) -> Callable[[], bool]:
    return lambda: pub.matching_status.matching


# -- authentication ------------------------------------------------------------------------


def test_session_with_certificate_connects_to_the_router(swarm, open_as) -> None:
    s = open_as(secure.robot_name(1))
    assert list(s.info.routers_zid()), "a certified client has a router"


@pytest.mark.parametrize("how", ["no certificate", "certificate of another CA", "plain tcp"])
def test_session_without_certificate_cannot_connect(swarm, tmp_path, how: str) -> None:
    port = swarm.endpoint.rsplit(":", 1)[1]
    if how == "no certificate":
        conf = client_conf(swarm.certs, None, swarm.endpoint)
    elif how == "certificate of another CA":
        rogue = secure.make_certs(tmp_path / "rogue", [1])
        c = secure.client_config(rogue.dir, secure.robot_name(1), [swarm.endpoint])
        c["transport"]["link"]["tls"]["root_ca_certificate"] = str(swarm.certs / secure.CA_CERT)
        conf = zenoh.Config.from_json5(json.dumps(c))
    else:
        c = {
            "mode": "client",
            "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
            "scouting": {"multicast": {"enabled": False}},
        }
        conf = zenoh.Config.from_json5(json.dumps(c))
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(conf).close()


def test_peer_without_certificate_gets_no_link_and_no_data(swarm, open_as) -> None:
    c = secure.client_config(swarm.certs, None, [swarm.endpoint])
    c["mode"] = "peer"  # a peer opens even when it cannot connect: it must stay alone
    world_in, rogue_in = Inbox(), Inbox()
    with zenoh.open(zenoh.Config.from_json5(json.dumps(c))) as rogue_s:
        rogue_s.declare_subscriber(KEYS.all_poses, rogue_in)
        world = open_as(secure.WORLD)
        world.declare_subscriber(f"{KEYS.prefix}/**", world_in)
        robot = open_as(secure.robot_name(1))
        pub = robot.declare_publisher(KEYS.pose(1))
        wait_until(matched(pub), "robot 1's pose publisher to match the world's subscriber")
        rogue_s.put(KEYS.formation, b"rogue")
        pub.put(b"pose-1")
        world_in.wait_for(b"pose-1")
        assert list(rogue_s.info.routers_zid()) == []
        assert list(rogue_s.info.peers_zid()) == []
        assert b"rogue" not in world_in.payloads()
        assert rogue_in.payloads() == []


# -- authorisation: denied puts, each with its positive control -----------------------------

DENIED_PUTS = [
    # (who tries, key, who may)
    ("monitor", KEYS.formation, "robot-1"),
    ("monitor", KEYS.pose(1), "robot-1"),
    ("monitor", KEYS.events, "world"),
    ("robot-1", KEYS.pose(2), "robot-2"),
    ("robot-1", KEYS.cmd(2), "robot-2"),
    ("robot-1", KEYS.sensors(1), "world"),
    ("robot-1", KEYS.sensors(2), "world"),
    ("robot-1", KEYS.clock, "world"),
    ("robot-1", KEYS.truth, "world"),
    ("world", KEYS.formation, "robot-2"),
    ("world", KEYS.pose(1), "robot-1"),
    ("launcher", KEYS.formation, "robot-1"),
]


@pytest.mark.parametrize(("who", "key", "allowed"), DENIED_PUTS)
def test_credentials_cannot_publish_what_they_do_not_own(
    swarm, open_as, mission_server, who: str, key: str, allowed: str
) -> None:
    inboxes = {}
    for reader in ("world", "robot-3"):
        inboxes[reader] = Inbox()
        s = mission_server if reader == "world" else open_as(reader)
        s.declare_subscriber(key, inboxes[reader])
    bad_s, good_s = open_as(who), open_as(allowed)
    bad, good = bad_s.declare_publisher(key), good_s.declare_publisher(key)
    # both know the subscribers: without the ACL, the denied put would be routed
    wait_until(matched(bad), f"{who}'s publisher on {key} to match")
    wait_until(matched(good), f"{allowed}'s publisher on {key} to match")
    bad.put(f"from {who}".encode())
    round_trip(bad_s)
    good.put(f"from {allowed}".encode())
    for reader, inbox in inboxes.items():
        inbox.wait_for(f"from {allowed}".encode())
        assert f"from {who}".encode() not in inbox.payloads(), f"{reader} received {who}'s put"


def test_robot_cannot_declare_another_robots_liveliness_token(swarm, open_as) -> None:
    alive = Inbox()
    world = open_as(secure.WORLD)
    world.liveliness().declare_subscriber(KEYS.all_alive, alive, history=True)
    world.declare_queryable(KEYS.mission, lambda q: q.reply(KEYS.mission, b"real"))
    robot = open_as(secure.robot_name(1))
    robot.liveliness().declare_token(KEYS.alive(2))  # a fake robot 2 (a fake leader)
    round_trip(robot)
    robot.liveliness().declare_token(KEYS.alive(1))
    wait_until(lambda: KEYS.alive(1) in alive.seen_keys(), "robot 1's own liveliness token")
    assert KEYS.alive(2) not in alive.seen_keys()


def test_robot_cannot_serve_the_mission(swarm, open_as, mission_server) -> None:
    robot = open_as(secure.robot_name(1))
    robot.declare_queryable(KEYS.mission, lambda q: q.reply(KEYS.mission, b"fake"))
    # the world's answer through the router proves the router has processed (and refused)
    # the robot's declaration, which the robot sent before its query
    round_trip(robot)
    monitor = open_as(secure.MONITOR)
    got: list[bytes] = []

    def answered() -> bool:
        got[:] = answers(monitor)
        return b"real" in got

    wait_until(answered, "the world's answer to the monitor")
    assert got == [b"real"]  # every queryable was asked: the robot's is not one of them


def test_unknown_common_name_can_neither_publish_nor_subscribe(swarm, open_as) -> None:
    intruder = open_as(INTRUDER)  # TLS accepts it (our CA signed it); the ACL gives it nothing
    spy, world_in = Inbox(), Inbox()
    intruder.declare_subscriber(f"{KEYS.prefix}/**", spy, allowed_origin=zenoh.Locality.REMOTE)
    world = open_as(secure.WORLD)
    world.declare_subscriber(KEYS.formation, world_in)
    robot = open_as(secure.robot_name(1))
    pub = robot.declare_publisher(KEYS.formation)
    wait_until(matched(pub), "robot 1's formation publisher to match")
    intruder.put(KEYS.formation, b"intruder")
    # no round trip is possible for the intruder (its queries are refused too): a stream of
    # allowed puts that the world sees is the deadline for both directions
    for i in range(50):
        pub.put(f"robot-{i}".encode())
    world_in.wait_for(b"robot-49")
    assert b"intruder" not in world_in.payloads()
    assert spy.payloads() == []


# -- certificates made with the openssl command line ----------------------------------------


@pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl command")
def test_openssl_certificates_work_with_the_profile(tmp_path: Path) -> None:
    secure.make_certs(tmp_path / "certs", [1], backend="openssl")
    run = secure.prepare(tmp_path, [1], certs_dir=tmp_path / "certs")
    with (
        router_process(run, tmp_path / "router.log"),
        zenoh.open(zenoh.Config.from_file(str(run.configs["world"]))) as world,
        zenoh.open(zenoh.Config.from_file(str(run.robot(1)))) as robot,
        zenoh.open(zenoh.Config.from_file(str(run.configs["monitor"]))) as monitor,
    ):
        got = formation_puts_seen_by(world, bad=monitor, good=robot)
    assert b"from robot" in got and b"from monitor" not in got, got


def formation_puts_seen_by(
    world: zenoh.Session, *, bad: zenoh.Session, good: zenoh.Session
) -> list[bytes]:
    """What `world`'s formation subscriber receives of a put by `bad`, then one by `good`.

    The order is proved by a query round trip of `bad`'s (the router has processed, and
    refused, its put before `good` puts), so `good`'s arrival means `bad`'s is not coming.
    """
    inbox = Inbox()
    world.declare_subscriber(KEYS.formation, inbox)
    world.declare_queryable(KEYS.mission, lambda q: q.reply(KEYS.mission, b"real"))
    bad_pub, good_pub = (
        bad.declare_publisher(KEYS.formation),
        good.declare_publisher(KEYS.formation),
    )
    wait_until(matched(bad_pub), "the refused publisher to match")
    wait_until(matched(good_pub), "the allowed publisher to match")
    bad_pub.put(b"from monitor")
    round_trip(bad)
    good_pub.put(b"from robot")
    inbox.wait_for(b"from robot")
    return inbox.payloads()


# -- a whole mission with the profile on ---------------------------------------------------


def run_mission(swarm: secure.SecureRun, tmp_path: Path, kill_leader_at_s: float | None) -> dict:
    """open-field with world and robots as real processes, each with its own identity.

    With `kill_leader_at_s`, robot 1 is SIGKILLed when the world's clock (read with the
    launcher's credentials, through the router) reaches that simulated time.
    """
    cli = [sys.executable, "-m", "launcher.cli"]
    common = ["--no-multicast", "--lease-ms", "1000"]
    out = tmp_path / "run"
    procs: dict[str, subprocess.Popen] = {}
    reached = threading.Event()

    def on_clock(sample: zenoh.Sample) -> None:
        if kill_leader_at_s is not None and decode(ClockMsg, sample.payload.to_bytes()).t >= (
            kill_leader_at_s
        ):
            reached.set()

    try:
        with zenoh.open(zenoh.Config.from_file(str(swarm.configs[secure.LAUNCHER]))) as watch:
            watch.declare_subscriber(KEYS.clock, on_clock)
            procs["world"] = spawn(
                [*cli, "world", "--scenario", "open-field", "--out", str(out),
                 "--zenoh-config", str(swarm.configs["world"]), *common],
                tmp_path / "world.log",
            )  # fmt: skip
            for n in NRIDS:
                cmd = [*cli, "robot", "--nrid", str(n), "--zenoh-config", str(swarm.robot(n))]
                procs[f"robot{n}"] = spawn([*cmd, *common], tmp_path / f"robot{n}.log")
            if kill_leader_at_s is not None:
                assert reached.wait(MISSION_TIMEOUT_S), "the world's clock never got there"
                os.killpg(procs["robot1"].pid, signal.SIGKILL)
            try:
                code = procs["world"].wait(timeout=MISSION_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                pytest.fail(f"mission still running after {MISSION_TIMEOUT_S} s")
        report = json.loads((out / "report.json").read_text())
        log = (tmp_path / "world.log").read_text(errors="replace")[-2000:]
        assert report["success"], f"mission failed: {report.get('outcome')}\n{log}"
        assert code == 0
        assert report["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
        return report
    finally:
        for p in procs.values():
            end(p)


def test_open_field_mission_succeeds_with_the_secure_profile(swarm, tmp_path) -> None:
    report = run_mission(swarm, tmp_path, kill_leader_at_s=None)
    assert [x["nrid"] for x in report["leaders"]] == [1]


def test_leader_loss_fails_over_through_the_router(swarm, tmp_path) -> None:
    report = run_mission(swarm, tmp_path, kill_leader_at_s=20.0)
    assert [x["nrid"] for x in report["leaders"]] == [1, 2]
    assert report["robots"]["1"]["alive"] is False


# -- the generated rules and the router launcher --------------------------------------------


def test_acl_gives_each_robot_only_its_own_keys() -> None:
    acl = secure.acl_config("lab", [1, 2])
    rules = {r["id"]: r for r in acl["rules"]}
    by_subject: dict[str, set[str]] = {}
    for pol in acl["policies"]:
        for subject in pol["subjects"]:
            by_subject.setdefault(subject, set()).update(pol["rules"])
    own = {k for rid in by_subject["robot-2"] for k in rules[rid]["key_exprs"]}
    assert "swarm/lab/robot/2/pose" in own and "swarm/lab/robot/2/alive" in own
    assert not any("/robot/1/" in k for k in own)
    assert by_subject["monitor"] == {"read", "egress"}
    assert acl["default_permission"] == "deny"
    assert all("delete" not in r["messages"] for r in acl["rules"] if r["flows"] == ["ingress"])


def test_router_that_cannot_listen_is_reported(swarm, tmp_path) -> None:
    port = int(swarm.endpoint.rsplit(":", 1)[1])  # taken by the module's router
    run = secure.prepare(tmp_path, NRIDS, port=port, certs_dir=swarm.certs)
    with pytest.raises(secure.SecureProfileError, match="did not start"):
        secure.start_router(run, tmp_path / "router.log")


@pytest.mark.timeout(400)
def test_swarm_up_secure_flies_the_paper_mission(tmp_path) -> None:
    """`swarm up --secure`: router, certificates and ACL set up by the launcher itself."""
    from tests.integration.conftest import run_up

    r = run_up(tmp_path / "run", "--scenario", "paper-fig16", "--secure")
    assert r.returncode == 0 and r.report["success"], r.stdout[-2000:]
    assert r.report["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    assert json.loads((tmp_path / "run" / "launcher.json").read_text())["secure"] is True
    assert r.report["rejected_messages"] == {}
