"""deploy/docker-compose.yml cannot drift from what works (issue 4, "The docker-compose demo").

There is no Docker engine here, so the tests do what compose would (tests/lan/compose.py):
interpolate the file, validate its structure strictly (what `docker compose config` would
reject cannot pass), then run every service's command and environment as written, each in its
own network namespace. The mission must succeed.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import pytest

from tests.lan.compose import (
    ComposeRun,
    flag_values,
    interpolate,
    load_compose,
    validate,
)
from tests.lan.netlab import ROOT, NetLab, tails, wait_exit

COMPOSE = ROOT / "deploy" / "docker-compose.yml"
DOCKERFILE = ROOT / "deploy" / "Dockerfile"
ROBOTS = {f"robot{n}" for n in range(1, 6)}
SERVICES = {"world", *ROBOTS}
SCENARIO = "open-field"  # the quick mission; the file's default is paper-fig16
MISSION_WALL_S = 60.0  # [s]


def test_compose_file_is_valid_and_defaults_to_the_paper_mission() -> None:
    doc = load_compose(COMPOSE, {})
    validate(doc, COMPOSE)
    assert set(doc["services"]) == SERVICES
    world = doc["services"]["world"]["command"]
    assert flag_values(world, "--scenario") == ["paper-fig16"]
    quick = load_compose(COMPOSE, {"SCENARIO": SCENARIO})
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
    assert stops == dict.fromkeys(stops, 0), f"robots did not stop cleanly: {stops}"
