"""deploy/docker-compose.yml cannot drift from what works (issue 4, "The docker-compose demo").

There is no Docker engine here, so the test does what compose would: it interpolates the file
(`${VAR:-default}`), validates its structure strictly (what `docker compose config` would
reject cannot pass), then runs every service's command and environment as written, each
service in its own network namespace on a bridge named after its compose network, with every
service name resolvable through /etc/netns/<ns>/hosts, the image's `swarm` mapped to this
venv's, the image's WORKDIR to the checkout and the named volume to a temporary folder. The
mission must succeed.
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import pytest
import yaml

from tests.lan.netlab import ROOT, NetLab, tails, wait_exit

COMPOSE = ROOT / "deploy" / "docker-compose.yml"
DOCKERFILE = ROOT / "deploy" / "Dockerfile"
SWARM_BIN = Path(sys.executable).parent / "swarm"
SERVICES = {"world", "robot1", "robot2", "robot3", "robot4", "robot5"}
TOP_KEYS = {"services", "networks", "volumes"}
SERVICE_KEYS = {
    "image",
    "build",
    "command",
    "environment",
    "networks",
    "volumes",
    "depends_on",
    "init",
    "stop_signal",
    "stop_grace_period",
    "restart",
    "ports",
}
SUBNET = "10.77.3"  # the compose network's test addresses: .10, .11, ... in service order
SCENARIO = "open-field"  # the quick mission; the file's default is paper-fig16
MISSION_WALL_S = 60.0  # [s]
_VAR = re.compile(
    r"\$(?:(\$)|\{([A-Za-z_][A-Za-z0-9_]*)(?:(:?-)([^}]*))?\}|([A-Za-z_][A-Za-z0-9_]*))"
)


def interpolate(value: object, env: dict[str, str]) -> object:
    """Compose's variable interpolation: $$, $VAR, ${VAR}, ${VAR:-default}, ${VAR-default};
    anything else with a `$` (for example ${VAR:?err}) is refused rather than guessed."""
    if isinstance(value, dict):
        return {k: interpolate(v, env) for k, v in value.items()}
    if isinstance(value, list):
        return [interpolate(v, env) for v in value]
    if not isinstance(value, str):
        return value

    def sub(m: re.Match) -> str:
        if m[1]:
            return "$"
        name = m[2] or m[5]
        op, default = m[3], m[4] or ""
        got = env.get(name)
        if op == ":-":
            return got if got else default
        if op == "-":
            return got if got is not None else default
        return got or ""

    if "$" in _VAR.sub("", value):
        raise ValueError(f"unsupported interpolation in {value!r}")
    return _VAR.sub(sub, value)


def load_compose(env: dict[str, str]) -> dict:
    data = yaml.safe_load(COMPOSE.read_text())
    return interpolate(data, env)


def endpoint_host_port(ep: str) -> tuple[str, int]:
    m = re.fullmatch(r"tcp/([A-Za-z0-9.-]+):(\d+)", ep)
    assert m, f"endpoint {ep!r}: expected tcp/<host>:<port>"
    return m[1], int(m[2])


def flag_values(cmd: list[str], flag: str) -> list[str]:
    return [cmd[i + 1] for i, a in enumerate(cmd[:-1]) if a == flag]


def validate(doc: dict) -> None:
    """Everything `docker compose config` checks that this file uses, and the demo's rules."""
    assert isinstance(doc, dict), "the compose file must be a mapping"
    assert set(doc) <= TOP_KEYS, f"unknown top-level keys: {set(doc) - TOP_KEYS}"
    services, networks, volumes = doc["services"], doc.get("networks"), doc.get("volumes")
    assert set(services) == SERVICES, f"services: {sorted(services)}"
    assert isinstance(networks, dict) and networks, "top-level networks must be a mapping"
    assert isinstance(volumes, dict) and volumes, "top-level volumes must be a mapping"
    for name, spec in {**networks, **volumes}.items():
        assert spec is None or isinstance(spec, dict), f"{name}: expected a mapping or nothing"
    listening: dict[str, str] = {}  # endpoint -> service
    host_ports: list[str] = []
    for name, svc in services.items():
        where = f"services.{name}"
        assert isinstance(svc, dict), f"{where}: expected a mapping"
        assert set(svc) <= SERVICE_KEYS, f"{where}: unknown keys {set(svc) - SERVICE_KEYS}"
        assert "image" in svc or "build" in svc, f"{where}: needs image or build"
        if "build" in svc:
            build = svc["build"]
            assert isinstance(build, dict), f"{where}.build: expected a mapping"
            assert set(build) <= {"context", "dockerfile"}, f"{where}.build: {set(build)}"
            context = (COMPOSE.parent / build["context"]).resolve()
            assert context == ROOT, f"{where}.build.context: {context}"
            assert (context / build.get("dockerfile", "Dockerfile")).is_file()
        cmd = svc["command"]
        assert isinstance(cmd, list) and all(isinstance(a, str) for a in cmd), (
            f"{where}.command: expected a list of strings (exec form), got {cmd!r}"
        )
        assert cmd[0] == "swarm", f"{where}.command: runs {cmd[0]!r}, not swarm"
        env = svc.get("environment", {})
        assert isinstance(env, dict), f"{where}.environment: expected a mapping"
        for k, v in env.items():
            assert isinstance(k, str) and isinstance(v, str), f"{where}.environment.{k}: {v!r}"
        nets = svc["networks"]
        assert isinstance(nets, list) and nets, f"{where}.networks: expected a list"
        for net in nets:
            assert net in networks, f"{where}.networks: {net!r} is not declared"
        for vol in svc.get("volumes", []):
            assert isinstance(vol, str) and vol.count(":") in (1, 2), f"{where}.volumes: {vol!r}"
            src, dst = vol.split(":")[:2]
            assert src in volumes, f"{where}.volumes: named volume {src!r} is not declared"
            assert dst.startswith("/"), f"{where}.volumes: {dst!r} is not absolute"
        for dep in svc.get("depends_on", []):
            assert dep in services and dep != name, f"{where}.depends_on: {dep!r}"
        for port in svc.get("ports", []):
            host_ports.append(str(port).rsplit(":", 1)[0])
        assert "0.0.0.0" not in " ".join(cmd), f"{where}: listen on the service's name"
        for ep in flag_values(cmd, "--listen"):
            host, _port = endpoint_host_port(ep)
            assert host == name, f"{where}: listens on {ep}, not on its own name {name}"
            assert ep not in listening, f"{where}: {ep} also used by {listening.get(ep)}"
            listening[ep] = name
        assert "--no-multicast" in cmd, f"{where}: multicast does not cross Docker networks"
    assert len(host_ports) == len(set(host_ports)), f"host port conflict: {host_ports}"
    for name, svc in services.items():
        for ep in flag_values(svc["command"], "--connect"):
            assert ep in listening, f"services.{name}: connects to {ep}, which nobody listens on"
            target = listening[ep]
            assert target in svc.get("depends_on", []), f"services.{name}: depends on {target}"


def start_order(services: dict) -> list[str]:
    """Services in depends_on order (what compose starts first)."""
    order: list[str] = []
    while len(order) < len(services):
        ready = [
            n
            for n in sorted(services)
            if n not in order and all(d in order for d in services[n].get("depends_on", []))
        ]
        assert ready, "depends_on has a cycle"
        order += ready
    return order


def test_compose_file_is_valid_and_defaults_to_the_paper_mission() -> None:
    doc = load_compose({})
    validate(doc)
    world = doc["services"]["world"]["command"]
    assert flag_values(world, "--scenario") == ["paper-fig16"]
    quick = load_compose({"SCENARIO": SCENARIO})
    assert flag_values(quick["services"]["world"]["command"], "--scenario") == [SCENARIO]


def test_interpolation_refuses_what_it_does_not_know() -> None:
    assert interpolate("a-${X:-d}-$$-$Y", {"Y": "y"}) == "a-d-$-y"
    assert interpolate("${X-d}", {"X": ""}) == ""
    with pytest.raises(ValueError):
        interpolate("${X:?needed}", {})


def test_dockerfile_installs_the_project() -> None:
    text = DOCKERFILE.read_text()
    assert re.search(r"^FROM python:[0-9.]+-slim\b", text, re.MULTILINE)
    assert re.search(r"^WORKDIR /app$", text, re.MULTILINE)
    assert re.search(r"^RUN pip install \.", text, re.MULTILINE)
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    for pattern in project["tool"]["setuptools"]["packages"]["find"]["include"]:
        pkg = pattern.rstrip("*")
        assert re.search(rf"^COPY {pkg} \./{pkg}$", text, re.MULTILINE), f"COPY of {pkg}"
    assert "pyproject.toml" in text
    assert project["project"]["scripts"]["swarm"] == "launcher.cli:main"


@pytest.mark.lan
@pytest.mark.integration
def test_compose_services_run_as_written_and_the_mission_succeeds(
    lab: NetLab, tmp_path: Path
) -> None:
    doc = load_compose({"SCENARIO": SCENARIO})
    validate(doc)
    services = doc["services"]
    order = start_order(services)
    addresses = {n: f"{SUBNET}.{10 + i}" for i, n in enumerate(order)}
    for net in doc["networks"]:
        lab.bridge(net)
    hosts = {}
    for name in order:
        nets = services[name]["networks"]
        members = {n: addresses[n] for n in order if set(services[n]["networks"]) & set(nets)}
        hosts[name] = lab.host(name, [(net, f"{addresses[name]}/24") for net in nets], members)
    volumes = {v: tmp_path / "volumes" / v for v in doc["volumes"]}
    for path in volumes.values():
        path.mkdir(parents=True)
    logs = tmp_path / "logs"
    procs = {}
    t0 = time.monotonic()
    for name in order:
        svc = services[name]
        mounts = dict(v.split(":")[:2][::-1] for v in svc.get("volumes", []))
        # The image's `swarm` console script is this venv's.
        argv = [str(SWARM_BIN)] if SWARM_BIN.exists() else [sys.executable, "-m", "launcher.cli"]
        for arg in svc["command"][1:]:
            for dst, src in mounts.items():
                if arg == dst or arg.startswith(dst + "/"):
                    arg = str(volumes[src]) + arg[len(dst) :]
            argv.append(arg)
        procs[name] = lab.popen(hosts[name], argv, logs / f"{name}.log", svc.get("environment"))
    all_logs = [logs / f"{n}.log" for n in order]
    code = wait_exit(procs["world"], MISSION_WALL_S, "the compose world", all_logs)
    stops = {n: lab.end(p) for n, p in procs.items() if n != "world"}
    out = flag_values(services["world"]["command"], "--out")[0]
    mounts = dict(v.split(":")[:2][::-1] for v in services["world"]["volumes"])
    dst = next(d for d in mounts if out.startswith(d + "/"))
    report_path = volumes[mounts[dst]] / out[len(dst) + 1 :] / "report.json"
    assert report_path.exists(), tails(all_logs)
    report = json.loads(report_path.read_text())
    print(
        f"\ncompose ({SCENARIO}): success={report['success']} {report['outcome']!r}, "
        f"{time.monotonic() - t0:.1f} s wall"
    )
    assert report["success"], f"{report['outcome']}\n{tails(all_logs)}"
    assert code == 0
    assert stops == dict.fromkeys(stops, 0), f"robots did not stop cleanly: {stops}"
