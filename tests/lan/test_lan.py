"""One process per robot on a virtual LAN of network namespaces (issue 4, DESIGN.md §1, §9).

Each robot and the world get their own namespace with one veth leg on a Linux bridge: separate
hosts as far as the network goes (own interfaces, addresses, routing, loopback). The robots
and the world are started with the deploy/lan/ scripts and the deploy/zenoh/ profiles, exactly
as on a real LAN:

- multicast scouting, no endpoints: the paper mission succeeds across hosts; cutting the
  leader's link is detected within the profile's lease, succession happens, and after the
  link heals there is exactly one leader;
- explicit `--connect tcp/...` endpoints with multicast off;
- routed: robots on one bridge, the world on another, joined only by `swarm router`.

A passive observer peer (tests/lan/observer.py) in the world's namespace logs what it hears
with wall-clock times; the cut-link test measures detection from its log.
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import pytest
import yaml
import zenoh

from tests.lan.netlab import (
    PYTHON,
    ROOT,
    Host,
    NetLab,
    read_jsonl,
    tails,
    wait_exit,
    wait_for,
)

pytestmark = [pytest.mark.lan, pytest.mark.integration]

DEPLOY = ROOT / "deploy"
RUN_WORLD = DEPLOY / "lan" / "run-world.sh"
RUN_ROBOT = DEPLOY / "lan" / "run-robot.sh"
PEER_LAN = DEPLOY / "zenoh" / "peer-lan.json5"
PEER_STATIC = DEPLOY / "zenoh" / "peer-static.json5"
CLIENT_ROUTER = DEPLOY / "zenoh" / "client-router.json5"
ROUTER = DEPLOY / "zenoh" / "router.json5"
SWARM_BIN = Path(sys.executable).parent / "swarm"

NRIDS = (1, 2, 3, 4, 5)
LAN = "10.77.0"  # /24 of the LAN bridge: robot n is .n, the world .10
WORLD_ADDR = f"{LAN}.10"
ROBOTS_NET, WORLD_NET = "10.77.1", "10.77.2"  # routed test: the router is .1 on both
STARTUP_S = "60"  # [s] world --startup-timeout and robot --mission-timeout in the scripts
MISSION_WALL_S = {"open-field": 60.0, "paper-fig16": 150.0}  # [s] wall clock, generous
STARTUP_DEADLINE_S = 30.0  # [s] for every process to be up and discovered
SETTLE_S = 1.0  # [s] after the old leader is back, before the one-leader window
WINDOW_S = 2.0  # [s] of formation traffic inspected for a second leader
LINGER_S = 10.0  # [s] zenoh's compiled-in SO_LINGER on TCP links (TCP_LINGER_TIMEOUT)


def config_value(path: Path, key: str) -> object:
    return json.loads(zenoh.Config.from_file(str(path)).get_json(key))


def script_env(run_dir: Path, config: Path = PEER_LAN) -> dict[str, str]:
    env = {
        "SWARM_ZENOH_CONFIG": str(config),
        "SWARM_OUT": str(run_dir),
        "SWARM_STARTUP_TIMEOUT": STARTUP_S,
        "SWARM_MISSION_TIMEOUT": STARTUP_S,
    }
    if SWARM_BIN.exists():
        env["SWARM"] = str(SWARM_BIN)
    return env


def scenario_file(tmp_path: Path, base: str, **changes: object) -> Path:
    """A copy of a built-in scenario with some top-level fields changed."""
    data = yaml.safe_load((ROOT / "sim_world" / "scenarios" / f"{base}.yaml").read_text())
    data.update(changes)
    path = tmp_path / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def build_lan(lab: NetLab) -> tuple[Host, dict[int, Host]]:
    lab.bridge("lan")
    world = lab.host("world", [("lan", f"{WORLD_ADDR}/24")])
    robots = {n: lab.host(f"r{n}", [("lan", f"{LAN}.{n}/24")]) for n in NRIDS}
    return world, robots


def start_observer(lab: NetLab, host: Host, out: Path, zenoh_args: list[str]) -> Path:
    lines = out / "observer.jsonl"
    lab.popen(host, [PYTHON, "-m", "tests.lan.observer", str(lines), *zenoh_args], out / "obs.log")
    wait_for(
        lambda: any(x["k"] == "ready" for x in read_jsonl(lines)),
        STARTUP_DEADLINE_S,
        "the observer",
    )
    return lines


# A sample of one key handed to another key's subscriber: a message of the wrong type (a pose
# on the formation or sensors key...), or a robot's pose on another robot's pose key. The
# robot drops each one (swarm.messages, swarm.guard) and logs the first, second, fourth...
CROSSED_KEY = re.compile(
    r"dropped \w+_malformed message .*: (\w+)Msg\.type: expected '\w+', got '\w+'"
    r"|dropped pose_wrong_key message"
)


def crossed_keys(logs: Path) -> list[str]:
    """What each robot's log shows of samples zenoh delivered under the wrong key."""
    found = []
    for log in sorted(logs.glob("robot*.log")):
        m = CROSSED_KEY.search(log.read_text(errors="replace"))
        if m:
            found.append(f"{log.stem}: {m.group(0)[:90]}")
    return found


def finish(
    lab: NetLab,
    world,
    robots: dict,
    run_dir: Path,
    logs: Path,
    scenario: str,
    *,
    success: bool = True,
    cut_off: tuple[int, ...] = (),
) -> dict:
    """Wait for the world's end; stop the robots (SIGTERM: each must exit 0, except those in
    `cut_off`, whose sockets to dead peers linger); check and return the report."""
    all_logs = sorted(logs.glob("*.log"))
    code = wait_exit(world, MISSION_WALL_S[scenario], f"the {scenario} mission", all_logs)
    exits = {n: lab.end(p) for n, p in robots.items() if n not in cut_off}
    for n in cut_off:  # closing its sockets to unreachable peers lingers (zenoh: 10 s)
        lab.end(robots[n], grace_s=0.5)
    report_path = run_dir / "report.json"
    assert report_path.exists(), "no report.json\n" + tails(all_logs)
    report = json.loads(report_path.read_text())
    print(
        f"\n{scenario}: success={report['success']} outcome={report['outcome']!r} "
        f"sim {report['sim_time']} s, wall {report['wall_time']} s, leaders {report['leaders']}"
    )
    assert exits == {n: 0 for n in robots if n not in cut_off}, (
        f"robots did not exit cleanly\n{tails(all_logs)}"
    )
    if success:
        assert report["success"], f"{report['outcome']}\n{tails(all_logs)}"
        assert code == 0
        assert report["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    return report


# -- multicast LAN ----------------------------------------------------------------------------


def test_profile_leases_are_one_second() -> None:
    """Every deploy profile declares the 1 s lease the LAN tests rely on, with keep-alives."""
    for path in (PEER_LAN, PEER_STATIC, CLIENT_ROUTER, ROUTER):
        assert config_value(path, "transport/link/tx/lease") == 1000, path.name
        assert config_value(path, "transport/link/tx/keep_alive") == 4, path.name
    assert config_value(PEER_LAN, "mode") == "peer"
    assert config_value(PEER_LAN, "scouting/multicast/enabled") is True
    assert config_value(PEER_LAN, "connect/endpoints") == []
    assert config_value(PEER_STATIC, "scouting/multicast/enabled") is False
    assert config_value(CLIENT_ROUTER, "mode") == "client"
    assert config_value(ROUTER, "mode") == "router"


def test_paper_mission_succeeds_across_hosts_by_multicast_discovery(
    lab: NetLab, tmp_path: Path
) -> None:
    """The paper mission with one namespace per process and nothing configured but the nRID:
    robots name their multicast interface (run-robot.sh NRID eth0), the world uses "auto"."""
    world_host, robot_hosts = build_lan(lab)
    run_dir, logs = tmp_path / "run", tmp_path / "logs"
    env = script_env(run_dir)
    t0 = time.monotonic()
    world = lab.popen(world_host, [str(RUN_WORLD), "paper-fig16"], logs / "world.log", env)
    robots = {
        n: lab.popen(h, [str(RUN_ROBOT), str(n), "eth0"], logs / f"robot{n}.log", env)
        for n, h in robot_hosts.items()
    }
    report = finish(lab, world, robots, run_dir, logs, "paper-fig16")
    print(f"paper-fig16 over multicast: {time.monotonic() - t0:.1f} s wall in all")
    assert [x["sigma"] for x in report["modes"]][:1] == [0]
    assert {m["sigma"] for m in report["modes"]} >= {0, 1, 2, 3}


@pytest.mark.parametrize(
    "heal",
    [
        pytest.param(False, id="cut"),
        pytest.param(True, id="cut-and-heal"),
    ],
)
def test_cut_leader_link_is_detected_within_lease(lab: NetLab, tmp_path: Path, heal: bool) -> None:
    """`ip link set eth0 down` in the leader's namespace: its token goes within the lease of
    deploy/zenoh/peer-lan.json5 and robot 2 takes over with a higher epoch; the mission goes
    on with four. With `heal`, `ip link set eth0 up` again: robot 1 comes back as a follower
    and, after SETTLE_S, only robot 2 leads (formation state and every pose's role)."""
    lease_s = config_value(PEER_LAN, "transport/link/tx/lease") / 1000.0
    world_host, robot_hosts = build_lan(lab)
    run_dir, logs = tmp_path / "run", tmp_path / "logs"
    env = script_env(run_dir)
    # open-field; with a farther goal when healing: time for the take-over and the rejoin.
    goal = [45.0, 0.0] if heal else [20.0, 0.0]
    scen = scenario_file(tmp_path, "open-field", name="lan-cut", goal=goal, duration=300)
    obs = start_observer(lab, world_host, logs, ["--zenoh-config", str(PEER_LAN)])
    world = lab.popen(world_host, [str(RUN_WORLD), str(scen)], logs / "world.log", env)
    robots = {
        n: lab.popen(h, [str(RUN_ROBOT), str(n)], logs / f"robot{n}.log", env)
        for n, h in robot_hosts.items()
    }

    def lines(line_kind: str, /, **match: object) -> list[dict]:
        return [
            x
            for x in read_jsonl(obs)
            if x["k"] == line_kind and all(x.get(k) == v for k, v in match.items())
        ]

    def first_after(
        w0: float, line_kind: str, pred=lambda x: True, /, **match: object
    ) -> dict | None:
        return next((x for x in lines(line_kind, **match) if x["w"] >= w0 and pred(x)), None)

    # Running, formation established, well before the goal.
    wait_for(
        lambda: any(x["t"] >= 5.0 for x in lines("clock")) and lines("formation", leader=1),
        STARTUP_DEADLINE_S,
        "the world clock to reach 5 s and robot 1's formation state",
    )
    assert world.poll() is None
    epoch0 = max(x["epoch"] for x in lines("formation", leader=1))

    # The lockstep world notices at its next tick, which waits <= 0.5 s for robot 1's
    # command; robot 2 sees the token go on its own link to robot 1. Unless zenoh's 10 s
    # SO_LINGER on the dead socket stalls a process (docs/deployment.md): then both come late.
    prompt = lease_s * 1.25 + 0.5 + 0.25
    timeout = prompt + LINGER_S + 1.0
    t_cut = lab.set_link(robot_hosts[1], up=False)
    token = wait_for(
        lambda: first_after(t_cut, "alive", nrid=1, up=False), timeout, "robot 1's token to go"
    )
    lost = wait_for(
        lambda: first_after(t_cut, "event", kind="robot_lost", text="robot 1 lost"),
        timeout,
        "the world's robot_lost event",
    )
    takeover = wait_for(
        lambda: first_after(t_cut, "formation", lambda x: x["epoch"] > epoch0, leader=2),
        timeout,
        "robot 2 to publish a higher epoch",
    )
    d_token, d_lost, d_take = (x["w"] - t_cut for x in (token, lost, takeover))
    print(
        f"\nlink cut, lease {lease_s:.1f} s: token gone after {d_token:.3f} s, world "
        f"robot_lost after {d_lost:.3f} s, robot 2 leads (epoch {takeover['epoch']}) after "
        f"{d_take:.3f} s"
    )
    # Zenoh expires a link after one lease without traffic (keep-alive granularity
    # lease/4): within the lease, with scheduling slack on a loaded 2-core machine.
    assert d_token <= lease_s * 1.25
    stalled = max(d_lost, d_take) > prompt
    assert d_lost <= prompt + LINGER_S and d_take <= prompt + LINGER_S
    if stalled:
        print(f"zenoh linger stall: robot_lost {d_lost:.1f} s, take-over {d_take:.1f} s")
    if not heal:
        report = finish(
            lab, world, robots, run_dir, logs, "open-field", cut_off=(1,), success=not stalled
        )
        if stalled:  # a known upstream behaviour, flagged in the summary whenever it happens
            pytest.xfail(
                f"zenoh TCP SO_LINGER (10 s) stalled a process after the cut: take-over after "
                f"{d_take:.1f} s; mission outcome {report['outcome']!r}"
            )
        assert [x["nrid"] for x in report["leaders"]] == [1, 2]
        assert report["robots"]["1"]["alive"] is False
        return
    assert world.poll() is None, "the mission ended before the link was healed"

    t_heal = lab.set_link(robot_hosts[1], up=True)
    back = wait_for(
        lambda: first_after(t_heal, "event", kind="robot_back", text="robot 1 is back"),
        STARTUP_DEADLINE_S,
        "robot 1 back after the heal",
    )
    print(f"link healed: robot 1 back after {back['w'] - t_heal:.3f} s (multicast re-discovery)")
    w0, w1 = back["w"] + SETTLE_S, back["w"] + SETTLE_S + WINDOW_S
    wait_for(
        lambda: world.poll() is not None or any(x["w"] >= w1 for x in lines("formation")),
        STARTUP_DEADLINE_S,
        "formation traffic after the heal",
    )
    window = [x for x in read_jsonl(obs) if w0 <= x["w"] <= w1]
    formations = [x for x in window if x["k"] == "formation"]
    poses = [x for x in window if x["k"] == "pose"]
    assert formations, "no formation state in the window after the heal"
    publishers = {(x["leader"], x["epoch"]) for x in formations}
    # With both peers dialling, the two links of one session delivered samples under the
    # wrong key (poses to the formation subscriber...) in 1 of 5 heals, and robots 1 and 2
    # could not hear each other: swarm.transport.PEER_DIAL_STRATEGY.
    crossed = crossed_keys(logs)
    assert not crossed, f"samples delivered under the wrong key after the heal: {crossed}"
    assert publishers == {(2, takeover["epoch"])}, f"formation publishers: {publishers}"
    leading = {x["nrid"] for x in poses if x["role"] == "leader"}
    assert leading == {2}, f"robots that say they lead: {leading}"
    old = [x for x in poses if x["nrid"] == 1]
    assert old, "robot 1 publishes no pose after the heal"
    assert all(x["role"] == "follower" and x["epoch"] == takeover["epoch"] for x in old)

    report = finish(lab, world, robots, run_dir, logs, "open-field")
    assert [x["nrid"] for x in report["leaders"]] == [1, 2]


# -- explicit endpoints, no multicast ---------------------------------------------------------


def test_mission_succeeds_with_explicit_endpoints_and_no_multicast(
    lab: NetLab, tmp_path: Path
) -> None:
    """Robots 1-3 get `--connect tcp/<world>:7447 --no-multicast` on the command line (with
    the multicast profile underneath); robots 4-5 run deploy/zenoh/peer-static.json5 as
    shipped (it names the world's test address). The world listens on that endpoint with
    multicast off. Robots still reach each other: gossip hands out the peers' locators."""
    world_host, robot_hosts = build_lan(lab)
    run_dir, logs = tmp_path / "run", tmp_path / "logs"
    endpoint = f"tcp/{WORLD_ADDR}:7447"
    assert config_value(PEER_STATIC, "connect/endpoints") == [endpoint]
    env = script_env(run_dir) | {"SWARM_LISTEN": endpoint}
    static_env = script_env(run_dir, PEER_STATIC)
    world = lab.popen(
        world_host, [str(RUN_WORLD), "open-field", "--no-multicast"], logs / "world.log", env
    )
    robots = {}
    for n, h in robot_hosts.items():
        flags = ["--connect", endpoint, "--no-multicast"] if n <= 3 else []
        robots[n] = lab.popen(
            h,
            [str(RUN_ROBOT), str(n), *flags],
            logs / f"robot{n}.log",
            env if n <= 3 else static_env,
        )
    finish(lab, world, robots, run_dir, logs, "open-field")


# -- routed -----------------------------------------------------------------------------------


def test_mission_succeeds_across_a_router(lab: NetLab, tmp_path: Path) -> None:
    """Robots on one bridge, the world on another, no route between them: only `swarm router`
    (launcher.router, with deploy/zenoh/router.json5) with a leg on each bridge joins them.
    Every robot and the world run deploy/zenoh/client-router.json5."""
    lab.bridge("robots")
    lab.bridge("world")
    router_host = lab.host(
        "router", [("robots", f"{ROBOTS_NET}.1/24"), ("world", f"{WORLD_NET}.1/24")]
    )
    world_host = lab.host("world", [("world", f"{WORLD_NET}.10/24")])
    robot_hosts = {n: lab.host(f"r{n}", [("robots", f"{ROBOTS_NET}.{10 + n}/24")]) for n in NRIDS}
    run_dir, logs = tmp_path / "run", tmp_path / "logs"
    assert config_value(ROUTER, "listen/endpoints") == [
        f"tcp/{ROBOTS_NET}.1:7447",
        f"tcp/{WORLD_NET}.1:7447",
    ]
    router = lab.popen(
        router_host,
        [PYTHON, "-m", "launcher.router", "--zenoh-config", str(ROUTER)],
        logs / "router.log",
    )
    wait_for(
        lambda: "listening on" in (logs / "router.log").read_text(),
        STARTUP_DEADLINE_S,
        "the router",
    )
    # The world's namespace has no route to the robots' network, and vice versa.
    for host, other in ((world_host, f"{ROBOTS_NET}.11"), (robot_hosts[1], f"{WORLD_NET}.10")):
        done = lab.run(host, ["ip", "route", "get", other])
        assert done.returncode != 0, f"{host.name} can reach {other} directly"
    env = script_env(run_dir, CLIENT_ROUTER)
    world_args = ["--connect", f"tcp/{WORLD_NET}.1:7447"]  # its leg of the router
    world = lab.popen(
        world_host, [str(RUN_WORLD), "open-field", *world_args], logs / "world.log", env
    )
    robots = {
        n: lab.popen(h, [str(RUN_ROBOT), str(n)], logs / f"robot{n}.log", env)
        for n, h in robot_hosts.items()
    }
    finish(lab, world, robots, run_dir, logs, "open-field")
    assert lab.end(router) == 0, "the router did not stop cleanly on SIGTERM"
    assert "swarm router: stopped" in (logs / "router.log").read_text()
