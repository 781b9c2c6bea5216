"""Scenario loading and validation: built-ins load, bad files get one exact line each."""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from shapely.geometry import Point

from sim_world.scenario import (
    SCENARIO_DIR,
    Fault,
    Scenario,
    ScenarioError,
    list_scenarios,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from swarm.formation import library_shape

BUILTINS = sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))
EXPECTED_BUILTINS = [
    "corridor",
    "dead-end",
    "formation-init",
    "leader-loss",
    "narrow",
    "open-field",
    "paper-fig16",
    "scattered",
]
TOP_KEYS = (
    "name, description, seed, dt, duration, swarm_id, robot, formation, robots, random_robots, "
    "goal, route, goal_tolerance, obstacles, faults"
)


def base() -> dict[str, Any]:
    """A small valid scenario; each bad case changes one thing."""
    return {
        "name": "bad-case",
        "description": "three robots",
        "dt": 0.1,
        "duration": 60,
        "robot": {"width": 0.4, "safety": 0.3, "lidar": {"beams": 180, "range": 8.0}},
        "formation": {"shape": "triangle", "spacing": 1.3},
        "robots": [
            {"nrid": 1, "pose": [0.0, 0.0, 0.0]},
            {"nrid": 2, "pose": [-0.919, 0.919, 0.0]},
            {"nrid": 3, "pose": [-0.919, -0.919, 0.0]},
        ],
        "goal": [10.0, 0.0],
        "route": [[5.0, 0.0]],
        "obstacles": [
            {"type": "rect", "center": [5.0, 4.0], "size": [2.0, 1.0], "angle": 0.0},
            {"type": "polygon", "points": [[8, 5], [10, 5], [9, 7]]},
            {"type": "circle", "center": [6.0, -4.0], "radius": 0.5},
            {"type": "wall", "from": [0.0, 6.0], "to": [6.0, 6.0], "thickness": 0.2},
        ],
        "faults": [{"at": 10.0, "robot": 2, "action": "kill"}],
    }


def write(tmp_path: Path, data: Any, name: str = "bad.yaml") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data), encoding="utf-8")
    return p


def change(fn: Callable[[dict[str, Any]], None]) -> dict[str, Any]:
    d = base()
    fn(d)
    return d


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    """Setter for a dotted path with [i] indices, e.g. "robots[1].pose"."""

    def fn(d: dict[str, Any]) -> None:
        parts = path.replace("]", "").replace("[", ".").split(".")
        cur: Any = d
        for part in parts[:-1]:
            cur = cur[int(part)] if part.isdigit() else cur[part]
        last = parts[-1]
        if last.isdigit():
            cur[int(last)] = value
        else:
            cur[last] = value

    return fn


def _del(key: str) -> Callable[[dict[str, Any]], None]:
    return lambda d: d.pop(key)


def _rename(old: str, new: str) -> Callable[[dict[str, Any]], None]:
    def fn(d: dict[str, Any]) -> None:
        d[new] = d.pop(old)

    return fn


MATRIX_OK = [[1, 0, 0, 0], [2, 1, 1.3, 2.356], [3, 1, 1.3, -2.356]]

BAD_CASES: list[tuple[str, Any, str]] = [
    (
        "unknown top-level key",
        change(_rename("obstacles", "obstacle")),
        f"obstacle: unknown key (did you mean 'obstacles'?); valid keys: {TOP_KEYS}",
    ),
    (
        "unknown nested key",
        change(_set("robot.lidar", {"beam": 90})),
        "robot.lidar.beam: unknown key (did you mean 'beams'?); "
        "valid keys: beams, range, fov, noise",
    ),
    ("missing duration", change(_del("duration")), "duration: missing (required)"),
    (
        "bool is not a number",
        change(_set("duration", True)),
        "duration: expected a positive number [s], got True",
    ),
    (
        "string is not a number",
        change(_set("robot.v_max", "fast")),
        "robot.v_max: expected a positive number [m/s], got 'fast'",
    ),
    (
        "non-finite dt",
        change(_set("dt", float("nan"))),
        "dt: expected a finite number [s], got nan",
    ),
    (
        "infinite range",
        change(_set("robot.lidar.range", float("inf"))),
        "robot.lidar.range: expected a finite number [m], got inf",
    ),
    ("zero dt", change(_set("dt", 0)), "dt: expected a positive number [s], got 0"),
    (
        "dt longer than duration",
        change(lambda d: d.update(dt=5, duration=2, faults=[])),
        "dt: step 5 s is longer than duration 2 s",
    ),
    (
        "negative width",
        change(_set("robot.width", -0.4)),
        "robot.width: expected a positive number [m], got -0.4",
    ),
    (
        "no beams",
        change(_set("robot.lidar.beams", 0)),
        "robot.lidar.beams: expected an integer in [1, 10000], got 0",
    ),
    (
        "absurd beams",
        change(_set("robot.lidar.beams", 100000)),
        "robot.lidar.beams: expected an integer in [1, 10000], got 100000",
    ),
    (
        "fractional encoder lines",
        change(_set("robot.encoder_lines", 10.5)),
        "robot.encoder_lines: expected a positive integer, got 10.5",
    ),
    (
        "fov too wide",
        change(_set("robot.lidar.fov", 7.0)),
        "robot.lidar.fov: expected a number in (0, 2π] [rad], got 7.0",
    ),
    (
        "fov zero",
        change(_set("robot.lidar.fov", 0)),
        "robot.lidar.fov: expected a number in (0, 2π] [rad], got 0",
    ),
    (
        "negative noise",
        change(_set("robot.lidar.noise", -0.1)),
        "robot.lidar.noise: expected a number >= 0 [m], got -0.1",
    ),
    (
        "bad swarm id",
        change(_set("swarm_id", "a/b")),
        "swarm_id: expected a Zenoh key chunk without / * $ ? # or spaces, got 'a/b'",
    ),
    (
        "two-line description",
        change(_set("description", "one\ntwo")),
        "description: expected one line of text, got 2 lines",
    ),
    ("negative seed", change(_set("seed", -3)), "seed: expected an integer >= 0 or null, got -3"),
    (
        "unknown shape",
        change(_set("formation", {"shape": "trinagle", "spacing": 1.3})),
        "formation.shape: unknown shape 'trinagle'; expected one of column, line, wedge, triangle",
    ),
    (
        "shape and matrix",
        change(_set("formation", {"shape": "column", "spacing": 1.0, "matrix": MATRIX_OK})),
        "formation: give either shape (with spacing) or matrix, not both",
    ),
    (
        "neither shape nor matrix",
        change(_set("formation", {})),
        "formation: expected shape (with spacing) or matrix, got neither",
    ),
    (
        "shape without spacing",
        change(_set("formation", {"shape": "line"})),
        "formation.spacing: missing (required with shape) [m]",
    ),
    (
        "non-positive spacing",
        change(_set("formation.spacing", 0)),
        "formation.spacing: expected a positive number [m], got 0",
    ),
    (
        "short matrix column",
        change(_set("formation", {"matrix": [[1, 0, 0, 0], [2, 1, 1.3], [3, 1, 1.3, -2.356]]})),
        "formation.matrix[1]: expected 4 numbers [nRID, leader, l_d, phi_d], got [2, 1, 1.3]",
    ),
    (
        "invalid matrix",
        change(
            _set("formation", {"matrix": [[1, 0, 0, 0], [2, 1, 1.3, 2.356], [3, 7, 1.3, -2.356]]})
        ),
        "formation.matrix: formation matrix column 2: leader 7 of nRID 3 names no column",
    ),
    (
        "two robots sent to one slot",
        change(
            _set("formation", {"matrix": [[1, 0, 0, 0], [2, 1, 1.3, 2.356], [3, 1, 1.3, 2.356]]})
        ),
        "formation.matrix: formation matrix: nRIDs 2 and 3 share a slot, [-0.919, 0.919] m "
        "from the root's",
    ),
    (
        "matrix slots closer than the bodies",
        change(_set("formation", {"matrix": [[1, 0, 0, 0], [2, 1, 1.3, 2.356], [3, 2, 0.3, 0.0]]})),
        "formation.matrix: the slots of robots 2 and 3 are 0.3 m apart; their bodies need 0.4 m "
        "(robot.width)",
    ),
    (
        "spacing closer than the bodies",
        change(_set("formation", {"shape": "column", "spacing": 0.35})),
        "formation.spacing: the slots of robots 1 and 2 are 0.35 m apart; their bodies need "
        "0.4 m (robot.width)",
    ),
    (
        "matrix nRIDs do not match robots",
        change(_set("formation", {"matrix": [[1, 0, 0, 0], [2, 1, 1.3, 2.356]]})),
        "formation.matrix: nRIDs [1, 2] do not match the robots' nRIDs [1, 2, 3]",
    ),
    (
        "duplicate nRID",
        change(_set("robots[2].nrid", 2)),
        "robots[2].nrid: duplicate nRID 2 (also robots[1])",
    ),
    (
        "nRID below 1",
        change(_set("robots[0].nrid", 0)),
        "robots[0].nrid: expected a positive integer, got 0",
    ),
    (
        "pose of 2 numbers",
        change(_set("robots[2].pose", [1.0, 2.0])),
        "robots[2].pose: expected 3 numbers [x, y, theta] [m, m, rad], got [1.0, 2.0]",
    ),
    (
        "robot key typo",
        change(_set("robots[1]", {"nrid": 2, "poze": [0, 1, 0]})),
        "robots[1].poze: unknown key (did you mean 'pose'?); valid keys: nrid, pose",
    ),
    (
        "empty robots",
        change(_set("robots", [])),
        "robots: expected a non-empty list of {nrid, pose}, got []",
    ),
    (
        "robots and random_robots",
        change(_set("random_robots", {"count": 3, "area": [0, 0, 5, 5]})),
        "robots: give either robots or random_robots, not both",
    ),
    (
        "no robots at all",
        change(_del("robots")),
        "robots: missing; give robots [{nrid, pose}, ...] or random_robots",
    ),
    (
        "robot inside an obstacle",
        change(_set("robots[1].pose", [5.0, 4.0, 0.0])),
        "robots[1].pose: robot 2 at [5, 4] is inside obstacles[0] (rect)",
    ),
    (
        "robot body touching an obstacle",
        change(_set("robots[2].pose", [6.0, -3.4, 0.0])),
        "robots[2].pose: robot 3 at [6, -3.4] is 0.1 m from obstacles[2] (circle), "
        "closer than the body radius 0.2 m",
    ),
    (
        "robots overlap",
        change(_set("robots[2].pose", [0.3, 0.0, 0.0])),
        "robots[2].pose: robot 3 at [0.3, 0] overlaps robot 1 "
        "(centres 0.3 m apart, bodies need 0.4 m)",
    ),
    (
        "goal of 3 numbers",
        change(_set("goal", [1, 2, 3])),
        "goal: expected two numbers [x, y] [m], got [1, 2, 3]",
    ),
    (
        "route point not numbers",
        change(_set("route", [[5, 0], ["a", 1]])),
        "route[1]: expected two numbers [x, y] [m], got ['a', 1]",
    ),
    (
        "goal inside an obstacle",
        change(_set("goal", [9.0, 5.5])),
        "goal: [9, 5.5] is inside obstacles[1] (polygon)",
    ),
    (
        "zero goal tolerance",
        change(_set("goal_tolerance", 0)),
        "goal_tolerance: expected a positive number [m], got 0",
    ),
    (
        "negative rect size",
        change(_set("obstacles[0].size", [4, -1])),
        "obstacles[0].size: expected two positive numbers [m], got [4, -1]",
    ),
    (
        "unknown obstacle type",
        change(_set("obstacles[0].type", "box")),
        "obstacles[0].type: unknown obstacle type 'box'; "
        "expected one of rect, polygon, circle, wall",
    ),
    (
        "obstacle key typo",
        change(
            _set("obstacles[2]", {"type": "circle", "center": [6, -4], "radius": 1, "radus": 2})
        ),
        "obstacles[2].radus: unknown key (did you mean 'radius'?); "
        "valid keys: type, center, radius",
    ),
    (
        "missing circle radius",
        change(_set("obstacles[2]", {"type": "circle", "center": [6, -4]})),
        "obstacles[2].radius: missing (required)",
    ),
    (
        "zero radius",
        change(_set("obstacles[2].radius", 0)),
        "obstacles[2].radius: expected a positive number [m], got 0",
    ),
    (
        "polygon of 2 points",
        change(_set("obstacles[1].points", [[0, 0], [1, 1]])),
        "obstacles[1].points: expected at least 3 points [x, y], got 2",
    ),
    (
        "self-intersecting polygon",
        change(_set("obstacles[1].points", [[8, 8], [10, 10], [10, 8], [8, 10]])),
        "obstacles[1].points: not a valid polygon: Self-intersection[9 9]",
    ),
    (
        "bad polygon point",
        change(_set("obstacles[1].points[2]", [9])),
        "obstacles[1].points[2]: expected two numbers [x, y] [m], got [9]",
    ),
    (
        "zero-length wall",
        change(_set("obstacles[3].to", [0.0, 6.0])),
        "obstacles[3].to: wall has zero length (from == to == [0.0, 6.0])",
    ),
    (
        "non-positive wall thickness",
        change(_set("obstacles[3].thickness", -0.2)),
        "obstacles[3].thickness: expected a positive number [m], got -0.2",
    ),
    (
        "fault before start",
        change(_set("faults[0].at", -1)),
        "faults[0].at: expected a time in [0, duration = 60] [s], got -1",
    ),
    (
        "fault after the end",
        change(_set("faults[0].at", 61)),
        "faults[0].at: expected a time in [0, duration = 60] [s], got 61",
    ),
    (
        "fault on an unknown robot",
        change(_set("faults[0].robot", 9)),
        "faults[0].robot: no robot with nRID 9; robots are [1, 2, 3]",
    ),
    (
        "unknown fault action",
        change(_set("faults[0].action", "reboot")),
        "faults[0].action: unknown action 'reboot'; expected one of kill, stop, resume, restart",
    ),
    (
        "random robots cannot fit",
        change(
            lambda d: (
                d.pop("robots"),
                d.update(random_robots={"count": 5, "area": [0, 0, 1, 1]}),
                d.pop("faults"),
            )
        ),
        "random_robots: could not place 5 robots 1 m apart and clear of obstacles "
        "in area [0.0, 0.0, 1.0, 1.0] (5000 attempts); enlarge the area",
    ),
    (
        "random robots empty area",
        change(
            lambda d: (d.pop("robots"), d.update(random_robots={"count": 3, "area": [0, 0, 0, 5]}))
        ),
        "random_robots.area: expected x_min < x_max and y_min < y_max, got [0, 0, 0, 5]",
    ),
    (
        "random robots closer than bodies",
        change(
            lambda d: (
                d.pop("robots"),
                d.update(random_robots={"count": 3, "area": [0, 0, 5, 5], "min_separation": 0.1}),
            )
        ),
        "random_robots.min_separation: expected a number >= robot.width (0.4) [m], got 0.1",
    ),
    # raw files
    (
        "YAML syntax error",
        "name: x\ngoal: [1, 2\nduration: 3\n",
        "line 3, column 9: invalid YAML: expected ',' or ']', but got ':'",
    ),
    (
        "duplicate YAML key",
        "duration: 3\ngoal: [1, 2]\ngoal: [3, 4]\n",
        "line 3, column 1: invalid YAML: duplicate key 'goal'",
    ),
    ("empty file", "# nothing here\n", "empty file; expected a mapping of scenario fields"),
    (
        "top level is a list",
        "- 1\n- 2\n",
        "expected a mapping of scenario fields at the top level, got a list",
    ),
]


@pytest.mark.parametrize(
    ("data", "message"), [c[1:] for c in BAD_CASES], ids=[c[0] for c in BAD_CASES]
)
def test_bad_scenario_is_rejected_with_one_exact_line(
    tmp_path: Path, data: Any, message: str
) -> None:
    path = write(tmp_path, data)
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    assert str(info.value) == f"bad.yaml: {message}"
    assert "\n" not in str(info.value)


def test_bad_cases_are_distinct_and_many() -> None:
    assert len({c[2] for c in BAD_CASES}) == len(BAD_CASES) >= 25


def test_base_case_is_valid(tmp_path: Path) -> None:
    s = load_scenario(str(write(tmp_path, base(), "good.yaml")))
    assert s.name == "bad-case"
    assert s.path == str((tmp_path / "good.yaml").resolve())
    assert len(s.polygons) == 3 and s.circles == ((6.0, -4.0, 0.5),)
    assert s.faults == (Fault(10.0, 2, "kill"),)
    assert s.mission.robot.lidar.beams == 180
    assert s.mission.formation == library_shape("triangle", [1, 2, 3], 1.3)


def test_file_not_found(tmp_path: Path) -> None:
    path = tmp_path / "missing.yaml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    assert str(info.value) == f"missing.yaml: file not found: {path}"


def test_unknown_builtin_name_lists_the_builtins() -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario("no-such-scenario")
    assert str(info.value) == (
        "no-such-scenario: no built-in scenario of that name (built-ins: "
        + ", ".join(EXPECTED_BUILTINS)
        + "); to load a file, give its path"
    )


def test_error_carries_its_parts_and_pickles() -> None:
    e = ScenarioError("x.yaml", "goal", "expected two numbers [x, y] [m], got 3")
    assert (e.file, e.field, e.reason) == (
        "x.yaml",
        "goal",
        "expected two numbers [x, y] [m], got 3",
    )
    assert isinstance(e, ValueError)
    assert str(pickle.loads(pickle.dumps(e))) == str(e)


@pytest.mark.parametrize("name", EXPECTED_BUILTINS)
def test_every_builtin_loads(name: str) -> None:
    s = load_scenario(name)
    assert s.name == name
    assert s.description and "\n" not in s.description
    assert s.mission.nrids == (1, 2, 3, 4, 5)
    assert s.mission.shape == "triangle" and s.mission.spacing_m == 1.3
    assert s.mission.formation == library_shape("triangle", 5, 1.3)
    assert s.duration_s > 0 and s.mission.dt_s == 0.1


def test_list_scenarios_lists_every_builtin_with_its_description() -> None:
    listed = list_scenarios()
    assert [n for n, _ in listed] == BUILTINS == EXPECTED_BUILTINS
    for name, desc in listed:
        assert desc == load_scenario(name).description
        assert desc and "\n" not in desc and len(desc) <= 120


def test_builtin_can_also_be_loaded_by_path() -> None:
    by_path = load_scenario(str(SCENARIO_DIR / "corridor.yaml"))
    assert by_path == load_scenario("corridor")


def test_loader_never_mutates_its_input() -> None:
    data = base()
    data["random_robots"] = {"count": 3, "area": [-5, 10, 5, 20]}
    del data["robots"]
    snapshot = copy.deepcopy(data)
    scenario_from_dict(data, file_name="x.yaml", seed=3)
    assert data == snapshot


def test_defaults_follow_the_design_example(tmp_path: Path) -> None:
    minimal = {
        "duration": 30,
        "formation": {"shape": "column", "spacing": 1.0},
        "robots": [{"nrid": 1, "pose": [0, 0, 0]}],
        "goal": [5, 0],
    }
    s = load_scenario(str(write(tmp_path, minimal, "minimal.yaml")))
    m = s.mission
    assert s.name == "minimal" and s.description == "" and s.seed is None
    assert (m.dt_s, m.swarm_id, m.goal_tolerance_m, m.route) == (0.1, "default", 0.3, ())
    r = m.robot
    assert (r.wheel_radius_m, r.half_axle_m, r.encoder_lines) == (0.05, 0.15, 1024)
    assert (r.width_m, r.safety_m, r.v_max, r.w_max) == (0.4, 0.3, 0.7, 1.0)
    assert (r.lidar.beams, r.lidar.range_m, r.lidar.fov_rad, r.lidar.noise_m) == (
        360,
        8.0,
        2 * math.pi,
        0.0,
    )
    assert r.sensing_m == 8.0
    assert s.polygons == () and s.circles == () and s.faults == ()


def test_yaml_1_2_exponent_numbers_and_wrapped_headings(tmp_path: Path) -> None:
    text = (
        "duration: 1e3\nformation: {shape: column, spacing: 1.0}\n"
        "robots: [{nrid: 1, pose: [0, 0, 4.71238898]}]\ngoal: [5, 0]\n"
    )
    s = load_scenario(str(write(tmp_path, text, "exp.yaml")))
    assert s.duration_s == 1000.0
    assert s.mission.starts[0].theta == pytest.approx(-math.pi / 2)


def test_explicit_matrix_is_accepted(tmp_path: Path) -> None:
    d = base()
    d["formation"] = {"matrix": MATRIX_OK}
    s = load_scenario(str(write(tmp_path, d, "matrix.yaml")))
    assert s.mission.shape is None and s.mission.spacing_m == 1.3
    assert s.mission.formation.desired(2) == (1.3, 2.356)


def test_seed_override_must_be_a_non_negative_integer() -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario("formation-init", seed=-1)
    assert str(info.value) == (
        "formation-init.yaml: seed: expected an integer >= 0 or null (override), got -1"
    )


def _random_poses(s: Scenario) -> list[tuple[float, float, float]]:
    return [(r.x, r.y, r.theta) for r in s.mission.starts]


def test_random_robots_are_deterministic_per_seed_and_change_with_it() -> None:
    a, b = load_scenario("formation-init", seed=1), load_scenario("formation-init", seed=1)
    c = load_scenario("formation-init", seed=2)
    assert _random_poses(a) == _random_poses(b)
    assert _random_poses(a) != _random_poses(c)
    assert a.seed == 1 and c.seed == 2
    assert load_scenario("formation-init").seed == 7  # the file's seed


@pytest.mark.parametrize("seed", range(20))
def test_random_robots_keep_apart_inside_their_area(seed: int) -> None:
    s = load_scenario("formation-init", seed=seed)
    starts = s.mission.starts
    assert [r.nrid for r in starts] == [1, 2, 3, 4, 5]
    for i, r in enumerate(starts):
        assert -5 <= r.x <= 5 and -5 <= r.y <= 5
        assert -math.pi < r.theta <= math.pi
        for q in starts[:i]:
            assert math.hypot(r.x - q.x, r.y - q.y) >= 1.0


def test_random_robots_avoid_obstacles() -> None:
    d = base()
    del d["robots"]
    d["faults"] = []
    d["random_robots"] = {"count": 4, "area": [-3, -3, 3, 3], "min_separation": 0.5}
    d["obstacles"] = [{"type": "rect", "center": [0, 0], "size": [5.0, 5.0]}]
    for seed in range(5):
        s = scenario_from_dict(d, file_name="r.yaml", seed=seed)
        union = s.obstacle_union()
        for r in s.mission.starts:
            assert union.distance(Point(r.x, r.y)) >= 0.2 - 1e-9


def test_random_robots_without_seed_record_the_drawn_seed() -> None:
    d = base()
    del d["robots"]
    d["random_robots"] = {"count": 3, "area": [-5, 10, 5, 20]}
    s = scenario_from_dict(d, file_name="r.yaml")
    assert isinstance(s.seed, int)
    again = scenario_from_dict(d, file_name="r.yaml", seed=s.seed)
    assert _random_poses(again) == _random_poses(s)


def test_scenario_is_immutable() -> None:
    s = load_scenario("corridor")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.name = "other"  # type: ignore[misc]


def test_obstacle_union_covers_every_obstacle() -> None:
    s = load_scenario("paper-fig16")
    union = s.obstacle_union()
    assert union is s.obstacle_union()  # computed once
    expected = sum(p.area for p in s.polygons) + sum(math.pi * r * r for _, _, r in s.circles)
    assert union.area == pytest.approx(expected, rel=2e-3)


@pytest.mark.parametrize("name", EXPECTED_BUILTINS)
def test_scenario_to_dict_loads_back_to_the_same_world(tmp_path: Path, name: str) -> None:
    s = load_scenario(name)
    again = load_scenario(str(write(tmp_path, scenario_to_dict(s), f"{name}.yaml")))
    assert again.mission.starts == s.mission.starts
    assert again.mission.formation == s.mission.formation
    assert again.mission.route == s.mission.route and again.mission.goal == s.mission.goal
    assert again.mission.robot == s.mission.robot
    assert again.circles == s.circles and again.faults == s.faults
    assert len(again.polygons) == len(s.polygons)
    for p, q in zip(again.polygons, s.polygons, strict=True):
        assert p.equals_exact(q, 1e-9)
