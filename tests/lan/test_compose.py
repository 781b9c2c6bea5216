"""The compose demos cannot drift from what works (issue 4 "The docker-compose demo"; issue 6
"the compose demo can run with the secure profile").

There is no Docker engine here, so the tests do what compose would (tests/lan/compose.py):
interpolate the file, validate its structure strictly (what `docker compose config` would
reject cannot pass), then run every service's command and environment as written, each in its
own network namespace. deploy/docker-compose.yml (peer to peer) and
deploy/docker-compose.secure.yml (one-shot pki, TLS router with the ACL, every process its
client) must both fly the mission; in the secure one a stranger on the compose network must
not get a session without a certificate, nor publish a formation with the monitor's.
"""

from __future__ import annotations

import json
import re
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from launcher import secure
from sim_world.world import KERNELS
from tests.lan.compose import (
    ComposeRun,
    depends_on,
    flag_values,
    interpolate,
    load_compose,
    mounts,
    validate,
)
from tests.lan.netlab import PYTHON, ROOT, NetLab, tails, wait_exit

COMPOSE = ROOT / "deploy" / "docker-compose.yml"
SECURE = ROOT / "deploy" / "docker-compose.secure.yml"
DOCKERFILE = ROOT / "deploy" / "Dockerfile"
ROBOTS = {f"robot{n}" for n in range(1, 6)}
SERVICES = {"world", *ROBOTS}
SECURE_SERVICES = {"pki", "router", "monitor", *SERVICES}
# certificate name (CN) of each service of the secure file
CN = {"router": "router", "world": "world", "monitor": "monitor"}
CN |= {f"robot{n}": secure.robot_name(n) for n in range(1, 6)}
SCENARIO = "open-field"  # the quick mission; the files' default is paper-fig16
MISSION_WALL_S = 60.0  # [s]
PROBE_WALL_S = 60.0  # [s] the ACL probe (about 2 s)


def test_compose_file_is_valid_and_defaults_to_the_paper_mission() -> None:
    doc = load_compose(COMPOSE, {})
    validate(doc, COMPOSE)
    assert set(doc["services"]) == SERVICES
    world = doc["services"]["world"]["command"]
    assert flag_values(world, "--scenario") == ["paper-fig16"]
    quick = load_compose(COMPOSE, {"SCENARIO": SCENARIO})
    assert flag_values(quick["services"]["world"]["command"], "--scenario") == [SCENARIO]


def test_secure_compose_file_is_valid_and_each_key_stays_with_its_owner() -> None:
    doc = load_compose(SECURE, {})
    validate(doc, SECURE)
    services = doc["services"]
    assert set(services) == SECURE_SERVICES
    assert flag_values(services["world"]["command"], "--scenario") == ["paper-fig16"]
    pki = services["pki"]
    assert pki["command"][:4] == ["python", "-m", "launcher.secure", "bundles"]
    assert pki.get("network_mode") == "none", "the CA's service needs no network"
    assert services["monitor"].get("profiles") == ["monitor"], "the monitor runs on demand"
    # the router named in the certificates and configs is the router service, on the network
    router_host = flag_values(pki["command"], "--router")[0].rpartition(":")[0]
    assert router_host == "router" and "networks" in services["router"]
    certs_root = flag_values(pki["command"], "--out")[0]
    (ca_dir,) = flag_values(pki["command"], "--certs")
    users: dict[str, list[str]] = {}
    for name, svc in services.items():
        for dst, (vol, _ro) in mounts(svc).items():
            users.setdefault(vol, []).append(name)
            if name != "pki" and vol != "runs":
                # mounted where pki wrote it: /certs/<the process's certificate name>
                assert dst == f"{certs_root}/{CN[name]}", f"{name}: {vol} at {dst}"
                assert mounts(pki)[dst][0] == vol, f"pki writes {CN[name]}'s folder elsewhere"
    ca_volume = mounts(pki)[ca_dir][0]
    assert users[ca_volume] == ["pki"], "the CA key's volume is mounted by pki alone"
    for vol, who in users.items():
        if vol not in (ca_volume, "runs"):
            assert len(who) == 2 and "pki" in who, f"{vol}: one folder, one owner: {who}"
    for name in ["router", *sorted(SERVICES), "monitor"]:
        deps = depends_on(services[name])
        assert deps.get("pki") == "service_completed_successfully", name
        if name != "router":
            assert deps.get("router") == "service_healthy", name
    assert "healthcheck" in services["router"]


def test_pki_writes_one_self_contained_folder_per_process(tmp_path: Path) -> None:
    if secure.certificate_backend() is None:
        pytest.skip("neither the cryptography package nor the openssl command is installed")
    doc = load_compose(SECURE, {})
    cmd = doc["services"]["pki"]["command"]
    # the pki command as written, with its two container folders under tmp_path
    argv = [PYTHON, *(str(tmp_path) + a if a in ("/pki", "/certs") else a for a in cmd[1:])]
    done = subprocess.run(argv, capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 0, done.stderr
    names = ["router", "world", *(secure.robot_name(n) for n in range(1, 6)), "monitor"]
    for name in names:
        folder = tmp_path / "certs" / name
        files = sorted(p.name for p in folder.iterdir())
        assert files == sorted([secure.CA_CERT, f"{name}.pem", f"{name}-key.pem", f"{name}.json5"])
        assert stat.S_IMODE(folder.stat().st_mode) == 0o700
        assert stat.S_IMODE((folder / f"{name}-key.pem").stat().st_mode) == 0o600
        conf = json.loads((folder / f"{name}.json5").read_text())
        tls = conf["transport"]["link"]["tls"]
        paths = [v for k, v in tls.items() if k.endswith(("certificate", "private_key"))]
        assert len(paths) == 3 and all(Path(p).parent == folder for p in paths), paths
        if name == "router":
            assert conf["listen"]["endpoints"] == ["tls/router:7447"]
            assert conf["access_control"]["default_permission"] == "deny"
        else:
            assert conf["connect"]["endpoints"] == ["tls/router:7447"]
            assert tls["enable_mtls"] is True
    assert not list((tmp_path / "certs").rglob(secure.CA_KEY)), "the CA key left its folder"
    assert (tmp_path / "pki" / secure.CA_KEY).exists()


def test_interpolation_refuses_what_it_does_not_know() -> None:
    assert interpolate("a-${X:-d}-$$-$Y", {"Y": "y"}) == "a-d-$-y"
    assert interpolate("${X-d}", {"X": ""}) == ""
    with pytest.raises(ValueError):
        interpolate("${X:?needed}", {})


def test_dockerfile_installs_the_project() -> None:
    text = DOCKERFILE.read_text()
    assert re.search(r"^FROM python:[0-9.]+-slim\b", text, re.MULTILINE)
    assert re.search(r"^WORKDIR /app$", text, re.MULTILINE)
    # the secure extra: the pki service makes certificates with the cryptography package
    assert re.search(r'^RUN pip install "\.\[secure\]"', text, re.MULTILINE)
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert any(
        r.startswith("cryptography") for r in project["project"]["optional-dependencies"]["secure"]
    )
    for pattern in project["tool"]["setuptools"]["packages"]["find"]["include"]:
        pkg = pattern.rstrip("*")
        assert re.search(rf"^COPY {pkg} \./{pkg}$", text, re.MULTILINE), f"COPY of {pkg}"
    assert "pyproject.toml" in text
    assert re.search(r"^COPY .*\bsetup\.py\b", text, re.MULTILINE)  # the C kernels
    for ext in KERNELS:
        assert ext in text, f"the image checks that {ext} was built"
    assert project["project"]["scripts"]["swarm"] == "launcher.cli:main"


def fly(run: ComposeRun) -> tuple[dict, int]:
    """`up`, wait for the world, check its report; returns (report, world's exit code)."""
    t0 = time.monotonic()
    run.up()
    code = wait_exit(run.procs["world"], MISSION_WALL_S, "the compose world", run.all_logs())
    out = flag_values(run.services["world"]["command"], "--out")[0]
    report_path = run.host_path("world", out) / "report.json"
    assert report_path.exists(), tails(run.all_logs())
    report = json.loads(report_path.read_text())
    print(
        f"\ncompose ({SCENARIO}): success={report['success']} {report['outcome']!r}, "
        f"{time.monotonic() - t0:.1f} s wall"
    )
    assert report["success"], f"{report['outcome']}\n{tails(run.all_logs())}"
    return report, code


@pytest.mark.lan
@pytest.mark.integration
@pytest.mark.timeout(180)
def test_compose_services_run_as_written_and_the_mission_succeeds(
    lab: NetLab, tmp_path: Path
) -> None:
    doc = load_compose(COMPOSE, {"SCENARIO": SCENARIO})
    validate(doc, COMPOSE)
    run = ComposeRun(lab, doc, tmp_path, subnet="10.77.3")
    _report, code = fly(run)
    assert code == 0
    stops = run.stop(sorted(ROBOTS))
    assert stops == dict.fromkeys(stops, 0), (
        f"robots did not stop cleanly: {stops}\n{tails(run.all_logs())}"  # a hung stop's stacks
    )


@pytest.mark.lan
@pytest.mark.integration
@pytest.mark.timeout(240)
@pytest.mark.skipif(
    secure.certificate_backend() is None,
    reason="neither the cryptography package nor the openssl command is installed",
)
def test_secure_compose_runs_as_written_and_the_acl_is_in_force(
    lab: NetLab, tmp_path: Path
) -> None:
    doc = load_compose(SECURE, {"SCENARIO": SCENARIO})
    validate(doc, SECURE)
    run = ComposeRun(lab, doc, tmp_path, subnet="10.77.4")
    assert "monitor" not in run.services, "a profile's service starts only when asked for"
    report, code = fly(run)
    assert code == 0
    assert run.procs["pki"].returncode == 0
    assert report["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    assert [x["nrid"] for x in report["leaders"]] == [1]
    assert report["rejected_messages"] == {}
    stops = run.stop(sorted(ROBOTS))
    assert stops == dict.fromkeys(stops, 0), (
        f"robots did not stop cleanly: {stops}\n{tails(run.all_logs())}"  # a hung stop's stacks
    )
    # The swarm is gone, its router is up: a stranger on swarmnet, with the folders that
    # world, robot-1 and the monitor service would mount.
    assert run.procs["router"].poll() is None, tails([run.log("router")])
    stranger = run.guest("stranger", ["swarmnet"])
    configs = [run.host_path(s, f"/certs/{CN[s]}/{CN[s]}.json5") for s in ("world", "robot1")]
    configs.append(run.host_path("pki", "/certs/monitor/monitor.json5"))  # the monitor's volume
    log = tmp_path / "logs" / "probe.log"
    probe = lab.popen(
        stranger, [sys.executable, "-m", "tests.lan.acl_probe", *map(str, configs)], log
    )
    rc = wait_exit(probe, PROBE_WALL_S, "the ACL probe", [log, run.log("router")])
    lines = [json.loads(x) for x in log.read_text().splitlines() if x.startswith("{")]
    print("\n".join(f"ACL {x['check']}: ok={x['ok']} ({x['detail']})" for x in lines))
    assert rc == 0, tails([log, run.log("router")], n=40)
    assert {x["check"] for x in lines if x["ok"]} == {"no-certificate", "monitor-formation"}
    assert run.stop(["router"]) == {"router": 0}
