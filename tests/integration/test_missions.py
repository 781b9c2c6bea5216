"""Whole missions as real processes over real Zenoh sessions (`swarm up`, lockstep).

Every check is made on the world's report, which is scored from ground truth.
"""

from __future__ import annotations

import re

import pytest

from sim_world.scenario import load_scenario
from tests.integration.conftest import run_up

pytestmark = [pytest.mark.integration, pytest.mark.timeout(420)]


def _assert_clean_success(r) -> None:
    rep = r.report
    assert r.returncode == 0, r.stdout[-2000:]
    assert rep["success"] is True and rep["reached_goal"] is True
    assert rep["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    for nrid, err in rep["formation_error"]["per_robot"].items():
        if rep["robots"][nrid]["alive"]:
            assert err["final"] <= 0.2, (nrid, err)


def test_the_progress_display_follows_the_truth_when_no_fault_is_scheduled(tmp_path):
    """Without faults to time, the launcher reads the world's truth at its display's rate
    (a ring of one, not a callback a tick): its last line still shows where the run ended."""
    sc = load_scenario("open-field")
    assert not sc.faults
    r = run_up(tmp_path, "--scenario", "open-field", quiet=False)
    _assert_clean_success(r)
    shown = re.findall(r"t=\s*([0-9.]+)s\s+goal\s+([0-9.]+) m\s+σ=(\d+)\s+leader=(\d+)", r.stdout)
    assert shown, r.stdout[-2000:]
    t, goal_m, sigma, leader = shown[-1]
    assert abs(float(t) - r.report["sim_time"]) <= 0.15  # the last tick's truth, to 0.1 s
    assert float(goal_m) < 1.0 and int(sigma) == 0 and int(leader) == 1


def test_open_field_followers_converge_and_stay(tmp_path):
    r = run_up(tmp_path, "--scenario", "open-field")
    _assert_clean_success(r)
    assert r.sigmas() == [0]
    # Every follower converged below 5 cm and ended there (world's ground truth).
    for nrid, err in r.report["formation_error"]["per_robot"].items():
        assert err["final"] < 0.05, (nrid, err)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_formation_init_assembles_without_collision(tmp_path, seed):
    r = run_up(tmp_path, "--scenario", "formation-init", "--seed", str(seed))
    _assert_clean_success(r)
    for nrid, err in r.report["formation_error"]["per_robot"].items():
        assert err["final"] < 0.05, (nrid, err)
        assert err["max"] > 0.3, "robots started scattered, far from their slots"


@pytest.mark.parametrize(("scenario", "sigma"), [("corridor", 1), ("narrow", 2), ("scattered", 3)])
def test_formation_changes_to_pass_and_restores(tmp_path, scenario, sigma):
    r = run_up(tmp_path, "--scenario", scenario)
    _assert_clean_success(r)
    seq = r.sigmas()
    assert sigma in seq, seq
    assert seq[-1] == 0, f"formation not restored after the zone: {seq}"
    assert seq.index(sigma) < len(seq) - 1


def test_paper_fig16_zones_in_order(tmp_path):
    r = run_up(tmp_path, "--scenario", "paper-fig16")
    _assert_clean_success(r)
    seq = r.sigmas()
    assert seq[:5] == [0, 1, 2, 0, 3], seq
    leader = r.report["leaders"][-1]["nrid"]
    x, y, _ = r.report["robots"][str(leader)]["final_pose"]
    assert abs(x - 25.0) <= 0.3 and abs(y - 25.0) <= 0.3


def test_dead_end_stops_blocked_without_collision(tmp_path):
    r = run_up(tmp_path, "--scenario", "dead-end")
    rep = r.report
    assert r.returncode == 1
    assert rep["success"] is False and rep["blocked"] is True
    assert "blocked" in rep["outcome"] and rep["blocked_reason"]
    assert rep["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    assert -1 in r.sigmas()


def test_leader_loss_promotes_lowest_live_nrid(tmp_path):
    r = run_up(tmp_path, "--scenario", "leader-loss")
    _assert_clean_success(r)
    leaders = r.report["leaders"]
    assert [(x["nrid"], x["epoch"]) for x in leaders] == [(1, 1), (2, 2)]
    assert leaders[1]["t"] >= 30.0
    assert r.report["faults"] == [{"t": pytest.approx(30.0, abs=0.5), "robot": 1, "action": "kill"}]
    assert r.report["robots"]["1"]["alive"] is False
    kinds = [e["kind"] for e in r.events()]
    assert "robot_lost" in kinds and "fault" in kinds
