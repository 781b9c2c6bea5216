"""The robots' decision logic over whole missions, in one process and without Zenoh.

WorldSim stands in for the world and one RobotBrain per robot for the robot processes, in
lockstep: the same code the processes run, minus the transport, so losses at chosen instants
are cheap to test. The real-process versions are in tests/integration.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from sim_world.report import RunRecorder
from sim_world.scenario import load_scenario
from swarm.strategy import BLOCKED
from tests.support.inprocess import InProcessRun

pytestmark = pytest.mark.timeout(300)


def _fly(name: str, kills: dict[float, int], tmp_path: Path) -> tuple[InProcessRun, dict, bool]:
    sc = load_scenario(name)
    run = InProcessRun(sc)
    rec = RunRecorder(sc, tmp_path)
    pending = sorted(kills.items())
    done = False
    while run.sim.t < sc.duration_s and not done:
        while pending and run.sim.t >= pending[0][0]:
            run.kill(pending.pop(0)[1])
        run.step()
        live = set(run.index) - run.dead
        rec.tick(run.sim, run.formation, live)
        done = rec.mission_done(run.sim, run.formation, live)
    report = rec.finish(
        sim=run.sim, outcome="x", wall_time_s=0.0, events=[], rejected={}, dead=run.dead
    )
    return run, report, done


@pytest.mark.parametrize("kill_at", [45.0, 110.0])
def test_leader_loss_in_a_zone_is_taken_over_and_the_mission_completes(tmp_path, kill_at):
    """Killed on entering the shrink zone, or while the formation changes into a column."""
    run, rep, done = _fly("paper-fig16", {kill_at: 1}, tmp_path)
    assert done, f"mission not completed by t = {run.sim.t:.0f} s"
    assert rep["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    assert [(x["nrid"], x["epoch"]) for x in rep["leaders"]] == [(1, 1), (2, 2)]


def test_two_successive_leader_losses_leave_three_to_finish(tmp_path):
    run, rep, done = _fly("paper-fig16", {60.0: 1, 150.0: 2}, tmp_path)
    assert done
    assert rep["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    assert [x["nrid"] for x in rep["leaders"]] == [1, 2, 3]
    assert sorted(run.formation.matrix.nrids) == [3, 4, 5]


SCENARIOS = Path(__file__).parent / "scenarios"


@pytest.mark.parametrize("name", ["seven-into-column", "nine-wedge-corridor"])
def test_a_large_team_forms_a_column_and_crosses_within_the_duration(tmp_path, name):
    """Followers steer by the formation leader until they have taken up the new shape
    (`RobotBrain._taking_up`): tracking chain leaders still on their way, a column of seven
    needed 390 s here and nine never formed one."""
    run, rep, done = _fly(str(SCENARIOS / f"{name}.yaml"), {}, tmp_path)
    assert done, f"mission not completed by t = {run.sim.t:.0f} s"
    assert rep["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    assert 2 in [m["sigma"] for m in rep["modes"]]  # it did turn into a column


def test_a_leader_lost_among_polygons_is_succeeded_to_the_goal(tmp_path):
    """polygons-route, the leader killed at 40 s beside the first polygons. Its successor
    stood where the way between two polygons ran along its line of sight, with the room
    beside closed by the body: no way in sight, so the scan was "blocked", a stop for good
    (25 s here; the world ends a run blocked after 5 s). A way seen end-on now decides
    nothing (swarm.perception, steps 8 and 10), and the leader goes on until it sees it."""
    run, rep, done = _fly(str(SCENARIOS / "polygons-route.yaml"), {40.0: 1}, tmp_path)
    assert done, f"mission not completed by t = {run.sim.t:.0f} s"
    assert rep["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    assert [(x["nrid"], x["epoch"]) for x in rep["leaders"]] == [(1, 1), (2, 2)]
    assert BLOCKED not in [m["sigma"] for m in rep["modes"]]


@pytest.mark.parametrize(("centre_y", "size"), [(0.0, 3.0), (0.5, 3.0), (0.0, 4.0)])
def test_a_block_dead_ahead_without_a_route_is_passed_beside_it(tmp_path, centre_y, size):
    """No route around it: the leader finds the opening beside the block from its scan alone.
    It used to stop "blocked" beside the block, steering into the gaps of the block's own face
    seen end-on (swarm.perception, `_along_sight`)."""
    data = yaml.safe_load((SCENARIOS / "block-on-the-way.yaml").read_text())
    data["obstacles"][0].update(center=[12.0, centre_y], size=[size, size])
    path = tmp_path / "block.yaml"
    path.write_text(yaml.safe_dump(data))
    run, rep, done = _fly(str(path), {}, tmp_path)
    assert done, f"mission not completed by t = {run.sim.t:.0f} s: {rep['outcome']}"
    assert rep["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    assert not rep["blocked"]


def test_follower_loss_reforms_and_the_body_is_avoided(tmp_path):
    run, rep, done = _fly("narrow", {20.0: 3}, tmp_path)
    assert done
    assert rep["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    assert sorted(run.formation.matrix.nrids) == [1, 2, 4, 5]
    assert rep["leaders"] == [{"t": pytest.approx(0.1), "nrid": 1, "epoch": 1}]


def test_the_column_is_released_as_its_last_robot_leaves_the_narrow_passage():
    """paper-fig16's zone C (x 11 -> 3, going west) is followed by turns north and east. The
    column must go back to the triangle once its last robot has left C by d_r' (x <= 2), not
    later: judged along the leader's heading after the turns, the release came only on the
    north leg's last metre, and in ~1 run in 19 not before the goal (docs/decisions.md)."""
    sc = load_scenario("paper-fig16")
    run = InProcessRun(sc)
    c_end_x, d_r = 3.0, sc.mission.robot.theoretical_width_m
    was_column = False
    while run.sim.t < sc.duration_s:
        run.step()
        sigma = run.formation.sigma if run.formation is not None else None
        was_column = was_column or sigma == 2
        if was_column and sigma == 0:
            break
    else:
        pytest.fail("the column was never released")
    xs = run.sim.poses[:, 0]
    assert xs.max() <= c_end_x - d_r + 1e-9, "released before every robot had left C"
    assert xs.max() >= c_end_x - 2 * d_r, f"released late: every robot was far past C ({xs})"


def test_a_corridor_that_turns_at_a_waypoint_is_followed_round_the_bend(tmp_path):
    """A route waypoint in the middle of a bend lies past the bend's inner corner. Past that
    corner, a metre short of the waypoint, the way on to it is closed by the outer wall and
    the opening is beside the leader, not ahead: the scan said "blocked", for good. The next
    leg's scan is open, so the waypoint now counts as passed (agents.brain, `_plan_lead`).
    z-corridor turns right, then left; both bends have their waypoint at their centre."""
    run, rep, done = _fly(str(SCENARIOS / "z-corridor.yaml"), {}, tmp_path)
    assert done, f"mission not completed by t = {run.sim.t:.0f} s: {rep['outcome']}"
    assert rep["collisions"] == {"robot_obstacle": 0, "robot_robot": 0}
    assert not rep["blocked"]
