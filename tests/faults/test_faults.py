"""Fault injection: real processes over real Zenoh, faults executed by `swarm up`.

Each case checks the world's report (scored from ground truth) and its event log. The mission
is `narrow` moved 8 m further out (`narrow-far`), so that there is open ground before the
column zone: a loss can be placed before the zone, during the change into a column, or inside
the zone while in column.
"""

from __future__ import annotations

import pytest
import yaml

from sim_world.scenario import load_scenario
from tests.integration.conftest import UpResult, run_up

pytestmark = [pytest.mark.integration, pytest.mark.timeout(420)]

SHIFT_M = 8.0  # [m] the corridor of `narrow` moved this far ahead


def narrow_far(tmp_path, faults: list[dict]):
    with open(load_scenario("narrow").path) as fh:
        data = yaml.safe_load(fh)
    for ob in data["obstacles"]:
        ob["center"][0] += SHIFT_M
    data["goal"][0] += SHIFT_M
    data["name"] = "narrow-far"
    data["duration"] = 400
    data["faults"] = faults
    path = tmp_path / "narrow-far.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def fly(tmp_path, faults: list[dict]) -> UpResult:
    return run_up(tmp_path / "run", "--scenario", str(narrow_far(tmp_path, faults)))


def assert_success(r: UpResult) -> None:
    rep = r.report
    assert r.returncode == 0 and rep["success"], (rep["outcome"], r.stdout[-2000:])
    assert rep["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}


def mode_time(r: UpResult, sigma: int) -> float:
    return next(m["t"] for m in r.report["modes"] if m["sigma"] == sigma)


@pytest.mark.parametrize(
    ("at_s", "where"),
    [(8.0, "before the zone"), (19.0, "while changing into a column"), (60.0, "in column")],
)
def test_leader_kill_is_taken_over_by_lowest_live_nrid(tmp_path, at_s, where):
    r = fly(tmp_path, [{"at": at_s, "robot": 1, "action": "kill"}])
    assert_success(r)
    rep = r.report
    assert [(x["nrid"], x["epoch"]) for x in rep["leaders"]] == [(1, 1), (2, 2)], where
    assert rep["leaders"][1]["t"] >= at_s
    assert rep["final_formation"]["leader"] == 2
    assert rep["final_formation"]["nrids"] == [2, 3, 4, 5]
    if where == "before the zone":
        assert mode_time(r, 2) > at_s, "the column came after the take-over"
    if where == "in column":
        column = [m for m in rep["modes"] if m["sigma"] == 2]
        assert column[0]["t"] < at_s, "the formation was in column when its leader died"
    assert any(e["kind"] == "robot_lost" and "robot 1" in e["text"] for e in r.events())


def test_frozen_leader_is_replaced_and_rejoins_without_split_brain(tmp_path):
    stop_s, resume_s = 8.0, 13.0
    r = fly(
        tmp_path,
        [
            {"at": stop_s, "robot": 1, "action": "stop"},
            {"at": resume_s, "robot": 1, "action": "resume"},
        ],
    )
    assert_success(r)
    rep = r.report
    assert [(x["nrid"], x["epoch"]) for x in rep["leaders"]] == [(1, 1), (2, 2)]
    assert rep["robots"]["1"]["alive"] is True, "the frozen leader came back"
    # After it resumed, only robot 2 published the formation state: robot 1 may have sent a
    # stale epoch-1 heartbeat while it caught up, for at most 1 s.
    pubs = rep["formation_publishers"]
    assert {(p["leader"], p["epoch"]) for p in pubs} == {(1, 1), (2, 2)}
    old = next(p for p in pubs if p["leader"] == 1)
    assert old["last_t"] <= resume_s + 1.0, pubs
    assert rep["final_formation"]["leader"] == 2 and 1 in rep["final_formation"]["nrids"]
    kinds = [e["kind"] for e in r.events()]
    assert "robot_lost" in kinds and "robot_back" in kinds


def test_follower_kill_reforms_and_the_body_stays_an_obstacle(tmp_path):
    r = fly(tmp_path, [{"at": 8.0, "robot": 3, "action": "kill"}])
    assert_success(r)
    rep = r.report
    assert [x["nrid"] for x in rep["leaders"]] == [1]
    assert rep["final_formation"]["nrids"] == [1, 2, 4, 5]
    assert rep["robots"]["3"]["alive"] is False
    x3, _, _ = rep["robots"]["3"]["final_pose"]
    assert x3 < 6.0 + SHIFT_M, "the dead robot stayed where it died, before the corridor"
    assert rep["min_separation"] > 0.4  # others passed its body without touching


def test_two_successive_leader_losses_leave_three(tmp_path):
    r = fly(
        tmp_path,
        [{"at": 8.0, "robot": 1, "action": "kill"}, {"at": 40.0, "robot": 2, "action": "kill"}],
    )
    assert_success(r)
    rep = r.report
    assert [(x["nrid"], x["epoch"]) for x in rep["leaders"]] == [(1, 1), (2, 2), (3, 3)]
    assert rep["final_formation"]["nrids"] == [3, 4, 5]


def test_restarted_robot_rejoins_as_follower_and_takes_a_slot(tmp_path):
    r = fly(
        tmp_path,
        [
            {"at": 6.0, "robot": 4, "action": "kill"},
            {"at": 12.0, "robot": 4, "action": "restart"},
        ],
    )
    assert_success(r)
    rep = r.report
    assert [x["nrid"] for x in rep["leaders"]] == [1]
    assert rep["robots"]["4"]["alive"] is True
    assert 4 in rep["final_formation"]["nrids"]
    assert rep["formation_error"]["per_robot"]["4"]["final"] <= 0.2
    assert [f["action"] for f in rep["faults"]] == ["kill", "restart"]
