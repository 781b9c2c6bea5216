"""Scenario files: load, validate and build a world and a mission from YAML (DESIGN.md §7).

A scenario is a YAML mapping. Every field of DESIGN.md §7 is supported with the names shown
there; this module adds a few optional fields and defaults:

========================  ======================================================================
field                     meaning (default)
========================  ======================================================================
``name``                  scenario name (the file's stem)
``description``           one line of text shown by ``swarm scenarios`` ("")
``seed``                  integer >= 0 for anything random in the scenario (null); the
                          ``seed=`` argument of `load_scenario` overrides it. With
                          ``random_robots`` and no seed, a seed is drawn and recorded in
                          `Scenario.seed` so the run can be replayed
``dt``                    world step [s] (0.1)
``duration``              simulated time [s] before the run is declared failed (required)
``swarm_id``              Zenoh key chunk of the swarm ("default")
``robot``                 shared robot geometry and limits, defaults of `swarm.params.RobotParams`:
                          wheel_radius 0.05, half_axle 0.15, encoder_lines 1024, width 0.4,
                          safety 0.3, v_max 0.7, w_max 1.0, ``sensing_range`` (the lidar range)
``robot.lidar``           beams 360 (1..10000), range 8.0 [m], fov 2π [rad] in (0, 2π],
                          noise 0.0 [m]
``formation``             ``{shape, spacing}`` (a library shape of `swarm.formation.SHAPES`,
                          spacing [m]) or ``{matrix: [[nRID, leader, l_d, phi_d], ...]}``
``robots``                ``[{nrid, pose: [x, y, theta]}, ...]``
``random_robots``         instead of ``robots``: ``{count, area: [x_min, y_min, x_max, y_max],
                          min_separation}``. Robots 1..count get centres drawn uniformly in
                          ``area`` with ``numpy.random.default_rng(seed)``, rejection-sampled so
                          that centres are at least ``min_separation`` apart (default d_r',
                          at least ``robot.width``) and bodies clear every obstacle; headings
                          uniform in (-π, π]
``goal``                  ``[x, y]`` (required)
``route``                 waypoints ``[[x, y], ...]`` before the goal ([])
``goal_tolerance``        [m] (0.3)
``obstacles``             ``rect {center, size, angle (0.0)}``, ``polygon {points}``,
                          ``circle {center, radius}``, ``wall {from, to, thickness}`` ([])
``faults``                ``[{at, robot, action: kill | stop | resume | restart}, ...]`` ([])
========================  ======================================================================

Robot bodies are circles of radius width/2. Validation is complete before anything starts;
the first problem raises `ScenarioError`, whose text is one line naming the file, the field and
the reason:

    corridor.yaml: obstacles[3].size: expected two positive numbers [m], got [4, -1]

The parsed YAML is never modified.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from shapely import affinity
from shapely.geometry import LineString, Point, Polygon, box
from shapely.geometry.base import BaseGeometry
from shapely.validation import explain_validity

from sim_world.lidar import robust_union
from swarm.formation import SHAPES, FormationError, FormationMatrix, closest_slots, library_shape
from swarm.kinematics import wrap_angle
from swarm.params import LidarSpec, Mission, RobotParams, RobotStart

SCENARIO_DIR = Path(__file__).parent / "scenarios"
FAULT_ACTIONS = ("kill", "stop", "resume", "restart")
OBSTACLE_TYPES = ("rect", "polygon", "circle", "wall")
MAX_BEAMS = 10000
MAX_RANDOM_ROBOTS = 1000
RANDOM_ATTEMPTS_PER_ROBOT = 1000
CIRCLE_QUAD_SEGS = 16  # circles in `obstacle_union` are 64-gons (radius error < 0.13 %)
TWO_PI = 2.0 * math.pi

_TOP_KEYS = (
    "name",
    "description",
    "seed",
    "dt",
    "duration",
    "swarm_id",
    "robot",
    "formation",
    "robots",
    "random_robots",
    "goal",
    "route",
    "goal_tolerance",
    "obstacles",
    "faults",
)
_ROBOT_KEYS = (
    "wheel_radius",
    "half_axle",
    "encoder_lines",
    "width",
    "safety",
    "v_max",
    "w_max",
    "lidar",
    "sensing_range",
)
_LIDAR_KEYS = ("beams", "range", "fov", "noise")
_OBSTACLE_KEYS = {
    "rect": ("type", "center", "size", "angle"),
    "polygon": ("type", "points"),
    "circle": ("type", "center", "radius"),
    "wall": ("type", "from", "to", "thickness"),
}
_SWARM_ID_BAD = re.compile(r"[/*$?#\s]")


class ScenarioError(ValueError):
    """A bad scenario: one line, ``<file name>: <field path>: <reason>``."""

    def __init__(self, file: str, field: str, reason: str) -> None:
        self.file = file
        self.field = field
        self.reason = reason
        text = f"{file}: {field}: {reason}" if field else f"{file}: {reason}"
        super().__init__(" ".join(text.splitlines()))

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.file, self.field, self.reason))


@dataclass(frozen=True)
class Fault:
    """A fault the launcher injects at simulation time `at_s` [s] into robot `robot`."""

    at_s: float
    robot: int
    action: str  # kill | stop | resume | restart (a new process with the same nRID)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: the world's obstacles, the mission and the fault schedule."""

    name: str
    description: str
    path: str  # absolute path of the file ("" when built from a dict)
    duration_s: float
    mission: Mission
    polygons: tuple[Polygon, ...]  # rects, polygons and walls
    circles: tuple[tuple[float, float, float], ...]  # exact circles (cx, cy, r) [m]
    faults: tuple[Fault, ...]
    seed: int | None

    @property
    def dt_s(self) -> float:
        return self.mission.dt_s

    @property
    def robot(self) -> RobotParams:
        return self.mission.robot

    def obstacle_union(self) -> BaseGeometry:
        """Union of all obstacles (circles as 64-gons), for plotting and clearance."""
        cached = self.__dict__.get("_union_cache")
        if cached is None:
            parts: list[BaseGeometry] = list(self.polygons)
            parts += [
                Point(cx, cy).buffer(r, quad_segs=CIRCLE_QUAD_SEGS) for cx, cy, r in self.circles
            ]
            cached = robust_union(parts)
            object.__setattr__(self, "_union_cache", cached)
        return cached


# -- YAML --------------------------------------------------------------------------------------


class _Loader(yaml.SafeLoader):
    """Safe loader that rejects duplicate keys and reads 1e3 as a number (as YAML 1.2 does)."""


def _construct_mapping(loader: _Loader, node: yaml.MappingNode) -> dict[Any, Any]:
    loader.flatten_mapping(node)
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            duplicate = key in seen
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, f"unhashable key {key!r}", key_node.start_mark
            ) from None
        if duplicate:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen.add(key)
    return loader.construct_mapping(node, deep=True)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _parse_yaml(text: str, file: str) -> Any:
    try:
        return yaml.load(text, Loader=_Loader)  # a SafeLoader subclass
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = e.problem or e.context or "syntax error"
        raise ScenarioError(file, where, f"invalid YAML: {problem}") from None
    except yaml.YAMLError as e:
        raise ScenarioError(file, "", f"invalid YAML: {e}") from None
    except RecursionError:
        raise ScenarioError(file, "", "invalid YAML: nested too deeply") from None
    except Exception as e:  # PyYAML's constructors on bad explicit tags (!!int 0x, !!bool maybe)
        raise ScenarioError(
            file, "", f"invalid YAML: cannot read a value ({type(e).__name__}: {e})"
        ) from None


# -- value checks ------------------------------------------------------------------------------


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_seq(value: Any) -> bool:
    return isinstance(value, (list, tuple))


class _Checker:
    """Raises `ScenarioError` for `file`; every method names the field path it checks."""

    def __init__(self, file: str) -> None:
        self.file = file

    def fail(self, field: str, reason: str) -> ScenarioError:
        return ScenarioError(self.file, field, reason)

    def mapping(
        self,
        value: Any,
        path: str,
        allowed: Sequence[str],
        required: Sequence[str] = (),
        what: str = "a mapping",
    ) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(path, f"expected {what}, got {_show(value)}")
        for key in value:
            if key not in allowed:
                where = f"{path}.{key}" if path else str(key)
                close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise self.fail(where, f"unknown key{hint}; valid keys: {', '.join(allowed)}")
        for key in required:
            if key not in value:
                where = f"{path}.{key}" if path else key
                raise self.fail(where, "missing (required)")
        return value

    def number(
        self, value: Any, path: str, unit: str, *, minimum: float | None = None, strict: bool = True
    ) -> float:
        """A finite number; with `minimum`, > minimum (strict) or >= minimum."""
        if minimum is None:
            desc = "a number"
        elif minimum == 0:
            desc = "a positive number" if strict else "a number >= 0"
        else:
            desc = f"a number {'>' if strict else '>='} {minimum:g}"
        unit_s = f" [{unit}]" if unit else ""
        if not _is_number(value):
            raise self.fail(path, f"expected {desc}{unit_s}, got {_show(value)}")
        if not math.isfinite(value):
            raise self.fail(path, f"expected a finite number{unit_s}, got {_show(value)}")
        if minimum is not None and (value <= minimum if strict else value < minimum):
            raise self.fail(path, f"expected {desc}{unit_s}, got {_show(value)}")
        return float(value)

    def integer(self, value: Any, path: str, lo: int, hi: int | None = None) -> int:
        if hi is None:
            desc = "a positive integer" if lo == 1 else f"an integer >= {lo}"
        else:
            desc = f"an integer in [{lo}, {hi}]"
        ok = isinstance(value, int) and not isinstance(value, bool)
        if not ok or value < lo or (hi is not None and value > hi):
            raise self.fail(path, f"expected {desc}, got {_show(value)}")
        return int(value)

    def numbers(self, value: Any, path: str, count: int, desc: str, *, positive: bool = False):
        """A list of `count` finite numbers (positive ones if `positive`)."""
        ok = (
            _is_seq(value)
            and len(value) == count
            and all(_is_number(v) and math.isfinite(v) for v in value)
            and (not positive or all(v > 0 for v in value))
        )
        if not ok:
            raise self.fail(path, f"expected {desc}, got {_show(value)}")
        return tuple(float(v) for v in value)

    def point(self, value: Any, path: str) -> tuple[float, float]:
        x, y = self.numbers(value, path, 2, "two numbers [x, y] [m]")
        return x, y

    def text(self, value: Any, path: str, *, one_line: bool = True, empty: bool = False) -> str:
        if not isinstance(value, str):
            raise self.fail(path, f"expected text, got {_show(value)}")
        value = value.strip()
        if not empty and not value:
            raise self.fail(path, "expected non-empty text, got ''")
        if one_line and "\n" in value:
            raise self.fail(path, f"expected one line of text, got {len(value.splitlines())} lines")
        return value

    def items(self, value: Any, path: str, what: str, *, empty: bool = True) -> list[Any]:
        if not _is_seq(value) or (not empty and not value):
            kind = "a non-empty list" if not empty else "a list"
            raise self.fail(path, f"expected {kind} of {what}, got {_show(value)}")
        return list(value)

    def seed(self, value: Any, path: str, source: str = "") -> int | None:
        if value is None:
            return None
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise self.fail(path, f"expected an integer >= 0 or null{source}, got {_show(value)}")
        return int(value)


# -- parsing -----------------------------------------------------------------------------------


def _parse_robot(c: _Checker, raw: Any) -> RobotParams:
    if raw is None:
        return RobotParams()
    m = c.mapping(raw, "robot", _ROBOT_KEYS)
    d = RobotParams()
    p = "robot."
    kwargs: dict[str, Any] = {
        "wheel_radius_m": c.number(
            m.get("wheel_radius", d.wheel_radius_m), p + "wheel_radius", "m", minimum=0
        ),
        "half_axle_m": c.number(m.get("half_axle", d.half_axle_m), p + "half_axle", "m", minimum=0),
        "encoder_lines": c.integer(m.get("encoder_lines", d.encoder_lines), p + "encoder_lines", 1),
        "width_m": c.number(m.get("width", d.width_m), p + "width", "m", minimum=0),
        "safety_m": c.number(
            m.get("safety", d.safety_m), p + "safety", "m", minimum=0, strict=False
        ),
        "v_max": c.number(m.get("v_max", d.v_max), p + "v_max", "m/s", minimum=0),
        "w_max": c.number(m.get("w_max", d.w_max), p + "w_max", "rad/s", minimum=0),
    }
    lidar = d.lidar
    if m.get("lidar") is not None:
        lm = c.mapping(m["lidar"], "robot.lidar", _LIDAR_KEYS)
        q = "robot.lidar."
        fov = lm.get("fov", lidar.fov_rad)
        if not (_is_number(fov) and math.isfinite(fov) and 0 < fov <= TWO_PI + 1e-6):
            raise c.fail(q + "fov", f"expected a number in (0, 2π] [rad], got {_show(fov)}")
        lidar = LidarSpec(
            beams=c.integer(lm.get("beams", lidar.beams), q + "beams", 1, MAX_BEAMS),
            range_m=c.number(lm.get("range", lidar.range_m), q + "range", "m", minimum=0),
            fov_rad=min(float(fov), TWO_PI),
            noise_m=c.number(
                lm.get("noise", lidar.noise_m), q + "noise", "m", minimum=0, strict=False
            ),
        )
    sensing = None
    if m.get("sensing_range") is not None:
        sensing = c.number(m["sensing_range"], p + "sensing_range", "m", minimum=0)
    return RobotParams(**kwargs, lidar=lidar, sensing_range_m=sensing)


def _parse_formation(c: _Checker, raw: Any) -> tuple[str | None, float | None, list[list[float]]]:
    """(shape, spacing, []) for a library shape or (None, None, columns) for a matrix."""
    m = c.mapping(
        raw,
        "formation",
        ("shape", "spacing", "matrix"),
        what="a mapping {shape, spacing} or {matrix}",
    )
    has_shape, has_matrix = "shape" in m, "matrix" in m
    if has_shape and has_matrix:
        raise c.fail("formation", "give either shape (with spacing) or matrix, not both")
    if not has_shape and not has_matrix:
        raise c.fail("formation", "expected shape (with spacing) or matrix, got neither")
    if has_shape:
        shape = m["shape"]
        if not isinstance(shape, str) or shape not in SHAPES:
            raise c.fail(
                "formation.shape",
                f"unknown shape {_show(shape)}; expected one of {', '.join(SHAPES)}",
            )
        if "spacing" not in m:
            raise c.fail("formation.spacing", "missing (required with shape) [m]")
        return shape, c.number(m["spacing"], "formation.spacing", "m", minimum=0), []
    if "spacing" in m:
        raise c.fail("formation.spacing", "only with shape; a matrix gives its own distances")
    rows = c.items(
        m["matrix"], "formation.matrix", "columns [nRID, leader, l_d, phi_d]", empty=False
    )
    columns = []
    for j, col in enumerate(rows):
        columns.append(
            list(
                c.numbers(col, f"formation.matrix[{j}]", 4, "4 numbers [nRID, leader, l_d, phi_d]")
            )
        )
    return None, None, columns


def _parse_robots(c: _Checker, raw: Any) -> list[RobotStart]:
    rows = c.items(raw, "robots", "{nrid, pose}", empty=False)
    starts: list[RobotStart] = []
    seen: dict[int, int] = {}
    for i, row in enumerate(rows):
        p = f"robots[{i}]"
        m = c.mapping(row, p, ("nrid", "pose"), ("nrid", "pose"), what="a mapping {nrid, pose}")
        nrid = c.integer(m["nrid"], p + ".nrid", 1)
        if nrid in seen:
            raise c.fail(p + ".nrid", f"duplicate nRID {nrid} (also robots[{seen[nrid]}])")
        seen[nrid] = i
        x, y, th = c.numbers(m["pose"], p + ".pose", 3, "3 numbers [x, y, theta] [m, m, rad]")
        theta = th if -math.pi < th <= math.pi else float(wrap_angle(th))
        starts.append(RobotStart(nrid, x, y, theta))
    return starts


@dataclass(frozen=True)
class _RandomSpec:
    count: int
    area: tuple[float, float, float, float]
    min_separation: float


def _parse_random(c: _Checker, raw: Any, robot: RobotParams) -> _RandomSpec:
    p = "random_robots"
    m = c.mapping(raw, p, ("count", "area", "min_separation"), ("count", "area"))
    count = c.integer(m["count"], p + ".count", 1, MAX_RANDOM_ROBOTS)
    area = c.numbers(m["area"], p + ".area", 4, "four numbers [x_min, y_min, x_max, y_max] [m]")
    if not (area[0] < area[2] and area[1] < area[3]):
        raise c.fail(
            p + ".area", f"expected x_min < x_max and y_min < y_max, got {list(m['area'])}"
        )
    sep = robot.theoretical_width_m
    if "min_separation" in m:
        sep = c.number(m["min_separation"], p + ".min_separation", "m", minimum=0)
        if sep < robot.width_m:
            raise c.fail(
                p + ".min_separation",
                f"expected a number >= robot.width ({robot.width_m:g}) [m], "
                f"got {_show(m['min_separation'])}",
            )
    return _RandomSpec(count, area, sep)


def _parse_obstacles(
    c: _Checker, raw: Any
) -> list[tuple[str, Polygon | tuple[float, float, float]]]:
    rows = c.items(raw, "obstacles", "obstacles {type, ...}")
    out: list[tuple[str, Polygon | tuple[float, float, float]]] = []
    for i, row in enumerate(rows):
        p = f"obstacles[{i}]"
        if not isinstance(row, Mapping):
            raise c.fail(p, f"expected a mapping {{type, ...}}, got {_show(row)}")
        if "type" not in row:
            raise c.fail(p + ".type", f"missing; expected one of {', '.join(OBSTACLE_TYPES)}")
        kind = row["type"]
        if not isinstance(kind, str) or kind not in OBSTACLE_TYPES:
            raise c.fail(
                p + ".type",
                f"unknown obstacle type {_show(kind)}; expected one of {', '.join(OBSTACLE_TYPES)}",
            )
        keys = _OBSTACLE_KEYS[kind]
        required = tuple(k for k in keys if k != "angle")
        m = c.mapping(row, p, keys, required)
        if kind == "rect":
            cx, cy = c.point(m["center"], p + ".center")
            w, h = c.numbers(m["size"], p + ".size", 2, "two positive numbers [m]", positive=True)
            angle = c.number(m.get("angle", 0.0), p + ".angle", "rad")
            shape = affinity.rotate(
                box(-w / 2, -h / 2, w / 2, h / 2), angle, origin=(0, 0), use_radians=True
            )
            out.append((kind, affinity.translate(shape, cx, cy)))
        elif kind == "circle":
            cx, cy = c.point(m["center"], p + ".center")
            r = c.number(m["radius"], p + ".radius", "m", minimum=0)
            out.append((kind, (cx, cy, r)))
        elif kind == "polygon":
            pts = c.items(m["points"], p + ".points", "points [x, y]")
            if len(pts) < 3:
                raise c.fail(p + ".points", f"expected at least 3 points [x, y], got {len(pts)}")
            xy = [c.point(q, f"{p}.points[{k}]") for k, q in enumerate(pts)]
            poly = Polygon(xy)
            if not poly.is_valid:
                raise c.fail(p + ".points", f"not a valid polygon: {explain_validity(poly)}")
            if poly.area <= 0:
                raise c.fail(p + ".points", "not a valid polygon: zero area")
            out.append((kind, poly))
        else:  # wall
            a = c.point(m["from"], p + ".from")
            b = c.point(m["to"], p + ".to")
            if a == b:
                raise c.fail(p + ".to", f"wall has zero length (from == to == {list(m['to'])})")
            t = c.number(m["thickness"], p + ".thickness", "m", minimum=0)
            out.append((kind, LineString([a, b]).buffer(t / 2, cap_style="flat")))
    return out


def _parse_faults(c: _Checker, raw: Any, duration: float, nrids: Sequence[int]) -> list[Fault]:
    rows = c.items(raw, "faults", "faults {at, robot, action}")
    out = []
    for i, row in enumerate(rows):
        p = f"faults[{i}]"
        m = c.mapping(
            row,
            p,
            ("at", "robot", "action"),
            ("at", "robot", "action"),
            what="a mapping {at, robot, action}",
        )
        at = m["at"]
        if not (_is_number(at) and math.isfinite(at) and 0 <= at <= duration):
            raise c.fail(
                p + ".at", f"expected a time in [0, duration = {duration:g}] [s], got {_show(at)}"
            )
        robot = c.integer(m["robot"], p + ".robot", 1)
        if robot not in nrids:
            raise c.fail(p + ".robot", f"no robot with nRID {robot}; robots are {sorted(nrids)}")
        action = m["action"]
        if not isinstance(action, str) or action not in FAULT_ACTIONS:
            raise c.fail(
                p + ".action",
                f"unknown action {_show(action)}; expected one of {', '.join(FAULT_ACTIONS)}",
            )
        out.append(Fault(float(at), robot, action))
    return out


def _clearance(
    obstacles: Sequence[tuple[str, Polygon | tuple[float, float, float]]],
    x: float,
    y: float,
    r: float,
) -> tuple[int, float] | None:
    """(index, clearance [m]) of the first obstacle closer than `r` to (x, y), else None."""
    pt = Point(x, y)
    for i, (_, geom) in enumerate(obstacles):
        if isinstance(geom, tuple):
            d = max(0.0, math.hypot(x - geom[0], y - geom[1]) - geom[2])
        else:
            d = geom.distance(pt)
        if d < r:
            return i, d
    return None


def _overlap_text(obstacles: Sequence[tuple[str, Any]], hit: tuple[int, float], r: float) -> str:
    i, d = hit
    name = f"obstacles[{i}] ({obstacles[i][0]})"
    if d == 0:
        return f"is inside {name}"
    return f"is {d:.3g} m from {name}, closer than the body radius {r:g} m"


def _place_random(
    c: _Checker, spec: _RandomSpec, obstacles: Sequence[tuple[str, Any]], r: float, seed: int
) -> list[RobotStart]:
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = spec.area
    starts: list[RobotStart] = []
    attempts = spec.count * RANDOM_ATTEMPTS_PER_ROBOT
    for _ in range(attempts):
        if len(starts) == spec.count:
            break
        x, y = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
        if any(math.hypot(x - s.x, y - s.y) < spec.min_separation for s in starts):
            continue
        if _clearance(obstacles, x, y, r) is not None:
            continue
        theta = math.pi - float(rng.uniform(0.0, TWO_PI))  # (-pi, pi]
        starts.append(RobotStart(len(starts) + 1, x, y, theta))
    if len(starts) < spec.count:
        raise c.fail(
            "random_robots",
            f"could not place {spec.count} robots {spec.min_separation:g} m apart and clear of "
            f"obstacles in area {list(spec.area)} ({attempts} attempts); enlarge the area",
        )
    return starts


def _or_empty(data: Mapping[str, Any], key: str) -> Any:
    """`data[key]`, with a missing key or null meaning an empty list."""
    value = data.get(key)
    return [] if value is None else value


def scenario_from_dict(
    data: Any, *, file_name: str = "<dict>", path: str = "", seed: int | None = None
) -> Scenario:
    """Validate a parsed scenario mapping and build the `Scenario` (never modifies `data`).

    `file_name` names the source in error messages; `seed` overrides the scenario's seed.
    """
    c = _Checker(file_name)
    if data is None:
        raise c.fail("", "empty file; expected a mapping of scenario fields")
    if not isinstance(data, Mapping):
        got = type(data).__name__
        raise c.fail("", f"expected a mapping of scenario fields at the top level, got a {got}")
    c.mapping(data, "", _TOP_KEYS, ("duration", "formation", "goal"))

    name = c.text(data.get("name", Path(file_name).stem), "name")
    description = c.text(data.get("description", ""), "description", empty=True)
    scenario_seed = c.seed(data.get("seed"), "seed")
    if seed is not None:
        scenario_seed = c.seed(seed, "seed", " (override)")
    dt = c.number(data.get("dt", 0.1), "dt", "s", minimum=0)
    duration = c.number(data["duration"], "duration", "s", minimum=0)
    if dt > duration:
        raise c.fail("dt", f"step {dt:g} s is longer than duration {duration:g} s")
    swarm_id = c.text(data.get("swarm_id", "default"), "swarm_id")
    if _SWARM_ID_BAD.search(swarm_id):
        raise c.fail(
            "swarm_id", f"expected a Zenoh key chunk without / * $ ? # or spaces, got {swarm_id!r}"
        )
    robot = _parse_robot(c, data.get("robot"))
    shape, spacing, columns = _parse_formation(c, data["formation"])

    has_fixed, has_random = "robots" in data, "random_robots" in data
    if has_fixed and has_random:
        raise c.fail("robots", "give either robots or random_robots, not both")
    if not has_fixed and not has_random:
        raise c.fail("robots", "missing; give robots [{nrid, pose}, ...] or random_robots")
    fixed: list[RobotStart] = []
    random_spec: _RandomSpec | None = None
    if has_fixed:
        fixed = _parse_robots(c, data["robots"])
        nrids = sorted(s.nrid for s in fixed)
    else:
        random_spec = _parse_random(c, data["random_robots"], robot)
        nrids = list(range(1, random_spec.count + 1))

    goal = c.point(data["goal"], "goal")
    route_rows = c.items(_or_empty(data, "route"), "route", "waypoints [x, y]")
    route = tuple(c.point(q, f"route[{k}]") for k, q in enumerate(route_rows))
    tolerance = c.number(data.get("goal_tolerance", 0.3), "goal_tolerance", "m", minimum=0)
    obstacles = _parse_obstacles(c, _or_empty(data, "obstacles"))
    faults = _parse_faults(c, _or_empty(data, "faults"), duration, nrids)

    # -- cross checks --------------------------------------------------------------------------
    if shape is not None and spacing is not None:
        formation = library_shape(shape, nrids, spacing)
        spacing_m = spacing
    else:
        try:
            formation = FormationMatrix.from_columns(columns)
        except FormationError as e:
            raise c.fail("formation.matrix", str(e)) from None
        if sorted(formation.nrids) != nrids:
            raise c.fail(
                "formation.matrix",
                f"nRIDs {sorted(formation.nrids)} do not match the robots' nRIDs {nrids}",
            )
        follower_ls = [d for d in formation.distances if d > 0]
        spacing_m = min(follower_ls) if follower_ls else robot.theoretical_width_m

    r = robot.body_radius_m
    if len(formation.nrids) > 1:
        a, b, gap = closest_slots(formation)
        if gap < 2 * r:  # the formation itself would press two bodies into each other
            raise c.fail(
                "formation.spacing" if shape is not None else "formation.matrix",
                f"the slots of robots {a} and {b} are {gap:.3g} m apart; their bodies need "
                f"{2 * r:g} m (robot.width)",
            )
    for i, s in enumerate(fixed):
        hit = _clearance(obstacles, s.x, s.y, r)
        where = f"robots[{i}].pose"
        if hit is not None:
            raise c.fail(
                where, f"robot {s.nrid} at [{s.x:g}, {s.y:g}] {_overlap_text(obstacles, hit, r)}"
            )
        for other in fixed[:i]:
            gap = math.hypot(s.x - other.x, s.y - other.y)
            if gap < 2 * r:
                raise c.fail(
                    where,
                    f"robot {s.nrid} at [{s.x:g}, {s.y:g}] overlaps robot {other.nrid} "
                    f"(centres {gap:.3g} m apart, bodies need {2 * r:g} m)",
                )
    for where, (x, y) in [("goal", goal), *((f"route[{k}]", q) for k, q in enumerate(route))]:
        hit = _clearance(obstacles, x, y, r)
        if hit is not None:
            raise c.fail(where, f"[{x:g}, {y:g}] {_overlap_text(obstacles, hit, r)}")
    if random_spec is not None:
        if scenario_seed is None:
            scenario_seed = int(np.random.SeedSequence().entropy % (2**32))
        starts = _place_random(c, random_spec, obstacles, r, scenario_seed)
    else:
        starts = sorted(fixed, key=lambda s: s.nrid)

    mission = Mission(
        name=name,
        swarm_id=swarm_id,
        dt_s=dt,
        robot=robot,
        formation=formation,
        shape=shape,
        spacing_m=spacing_m,
        starts=tuple(starts),
        goal=goal,
        route=route,
        goal_tolerance_m=tolerance,
    )
    return Scenario(
        name=name,
        description=description,
        path=path,
        duration_s=duration,
        mission=mission,
        polygons=tuple(g for _, g in obstacles if isinstance(g, Polygon)),
        circles=tuple(g for _, g in obstacles if isinstance(g, tuple)),
        faults=tuple(faults),
        seed=scenario_seed,
    )


# -- files -------------------------------------------------------------------------------------


def _builtin_names() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def _resolve(name_or_path: str) -> Path:
    """A path (has a separator or a .yaml/.yml suffix) or the name of a built-in scenario."""
    text = str(name_or_path)
    looks_like_path = "/" in text or "\\" in text or text.endswith((".yaml", ".yml"))
    if not looks_like_path:
        p = SCENARIO_DIR / f"{text}.yaml"
        if p.is_file():
            return p
        raise ScenarioError(
            text,
            "",
            f"no built-in scenario of that name (built-ins: {', '.join(_builtin_names())}); "
            "to load a file, give its path",
        )
    p = Path(text)
    if not p.exists():
        raise ScenarioError(p.name, "", f"file not found: {p}")
    if not p.is_file():
        raise ScenarioError(p.name, "", f"not a file: {p}")
    return p


def load_scenario(name_or_path: str, *, seed: int | None = None) -> Scenario:
    """Load and validate a built-in scenario (by name) or a YAML file (by path).

    `seed` overrides the scenario's seed (random starts). Raises `ScenarioError`.

    >>> load_scenario("corridor").mission.shape
    'triangle'
    """
    p = _resolve(name_or_path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ScenarioError(p.name, "", "not UTF-8 text") from None
    except OSError as e:
        raise ScenarioError(p.name, "", f"cannot read: {e.strerror}") from None
    data = _parse_yaml(text, p.name)
    return scenario_from_dict(data, file_name=p.name, path=str(p.resolve()), seed=seed)


def list_scenarios() -> list[tuple[str, str]]:
    """(name, one-line description) of the built-in scenarios, sorted by name."""
    out = []
    for name in _builtin_names():
        p = SCENARIO_DIR / f"{name}.yaml"
        data = _parse_yaml(p.read_text(encoding="utf-8"), p.name)
        desc = data.get("description", "") if isinstance(data, Mapping) else ""
        out.append((name, " ".join(str(desc).split())))
    return out


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """The scenario as a plain mapping in the YAML schema (loads back to the same world).

    Random starts are written as concrete ``robots``; rects and walls as polygons.
    """
    m = s.mission
    rp = m.robot
    robot: dict[str, Any] = {
        "wheel_radius": rp.wheel_radius_m,
        "half_axle": rp.half_axle_m,
        "encoder_lines": rp.encoder_lines,
        "width": rp.width_m,
        "safety": rp.safety_m,
        "v_max": rp.v_max,
        "w_max": rp.w_max,
        "lidar": {
            "beams": rp.lidar.beams,
            "range": rp.lidar.range_m,
            "fov": rp.lidar.fov_rad,
            "noise": rp.lidar.noise_m,
        },
    }
    if rp.sensing_range_m is not None:
        robot["sensing_range"] = rp.sensing_range_m
    if m.shape is not None:
        formation: dict[str, Any] = {"shape": m.shape, "spacing": m.spacing_m}
    else:
        formation = {"matrix": [[float(v) for v in col] for col in m.formation.columns()]}
        for col in formation["matrix"]:
            col[0], col[1] = int(col[0]), int(col[1])
    obstacles: list[dict[str, Any]] = [
        {"type": "polygon", "points": [[float(x), float(y)] for x, y in poly.exterior.coords[:-1]]}
        for poly in s.polygons
    ]
    obstacles += [{"type": "circle", "center": [cx, cy], "radius": r} for cx, cy, r in s.circles]
    return {
        "name": s.name,
        "description": s.description,
        "seed": s.seed,
        "dt": m.dt_s,
        "duration": s.duration_s,
        "swarm_id": m.swarm_id,
        "robot": robot,
        "formation": formation,
        "robots": [{"nrid": st.nrid, "pose": [st.x, st.y, st.theta]} for st in m.starts],
        "goal": list(m.goal),
        "route": [list(q) for q in m.route],
        "goal_tolerance": m.goal_tolerance_m,
        "obstacles": obstacles,
        "faults": [{"at": f.at_s, "robot": f.robot, "action": f.action} for f in s.faults],
    }
