"""Robot geometry, sensor and mission parameters shared by the world and the robots.

These are what the world's queryable serves to a robot (DESIGN.md §1, §7): a robot on a LAN
needs nothing but its nRID, and gets the rest from here.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarm.formation import FormationMatrix, theoretical_width


@dataclass(frozen=True)
class LidarSpec:
    """A 2D lidar: `beams` rays over `fov_rad`, max range `range_m`, Gaussian noise `noise_m`."""

    beams: int = 360
    range_m: float = 8.0
    fov_rad: float = 2 * math.pi
    noise_m: float = 0.0

    def angles(self) -> NDArray[np.float64]:
        """Beam angles [rad] in the robot frame, beam 0 first (see `beam_angles`)."""
        return beam_angles(self.beams, self.fov_rad)

    def unit_vectors(self) -> NDArray[np.float64]:
        """(beams, 2) robot-frame unit vectors of the beams (cos, sin of `angles`), cached."""
        return beam_unit_vectors(self.beams, self.fov_rad)

    @property
    def beam_step_rad(self) -> float:
        """Angle [rad] between neighbouring beams (a single beam of a partial fan: its fov).

        >>> LidarSpec(beams=4).beam_step_rad == math.pi / 2
        True
        """
        if self.fov_rad >= 2 * math.pi - 1e-9:
            return 2 * math.pi / self.beams
        return self.fov_rad / max(self.beams - 1, 1)

    def nearest_beam(self, bearing_rad: float) -> tuple[int, float]:
        """Index of the beam nearest a robot-frame bearing, and its angular distance [rad].

        >>> LidarSpec(beams=4).nearest_beam(1.5)
        (3, 0.07079632679489656)
        """
        full = self.fov_rad >= 2 * math.pi - 1e-9
        bearing_rad = math.pi - ((math.pi - bearing_rad) % (2 * math.pi))  # to (-pi, pi]
        step = self.beam_step_rad
        if self.beams == 1:
            k = 0
        elif full:
            k = round(((bearing_rad + math.pi) % (2 * math.pi)) / step) % self.beams
        else:
            k = min(max(round((bearing_rad + self.fov_rad / 2) / step), 0), self.beams - 1)
        a = float(self.angles()[k])
        return k, abs((a - bearing_rad + math.pi) % (2 * math.pi) - math.pi)


@functools.lru_cache(maxsize=32)
def beam_angles(beams: int, fov_rad: float) -> NDArray[np.float64]:
    """Beam angles [rad] relative to the robot's heading, ascending (counter-clockwise).

    A full circle (fov >= 2 pi) starts at -pi and has no duplicate beam; a partial fan spans
    [-fov/2, +fov/2] inclusive.

    >>> beam_angles(4, 2 * math.pi).round(4).tolist()
    [-3.1416, -1.5708, 0.0, 1.5708]
    >>> beam_angles(3, math.pi).round(4).tolist()
    [-1.5708, 0.0, 1.5708]
    """
    if fov_rad >= 2 * math.pi - 1e-9:
        out = -math.pi + np.arange(beams) * (2 * math.pi / beams)
    elif beams == 1:
        out = np.zeros(1)
    else:
        out = np.linspace(-fov_rad / 2, fov_rad / 2, beams)
    out.setflags(write=False)  # cached and shared: read-only
    return out


@functools.lru_cache(maxsize=32)
def beam_unit_vectors(beams: int, fov_rad: float) -> NDArray[np.float64]:
    """(beams, 2) unit vectors along `beam_angles` (read-only, shared)."""
    ang = beam_angles(beams, fov_rad)
    out = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=32)
def beam_unit_rows(beams: int, fov_rad: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """cos and sin of `beam_angles`, each contiguous (the compiled kernels' layout), read-only."""
    rows = np.ascontiguousarray(beam_unit_vectors(beams, fov_rad).T)
    rows.setflags(write=False)
    return rows[0], rows[1]


@dataclass(frozen=True)
class RobotParams:
    """Geometry and limits of one robot (DESIGN.md §7 `robot:`); SI units."""

    wheel_radius_m: float = 0.05  # r
    half_axle_m: float = 0.15  # R
    encoder_lines: int = 1024  # Z, lines per wheel revolution
    width_m: float = 0.4  # d_r, actual width
    safety_m: float = 0.3  # l_s, safety expansion on each side
    v_max: float = 0.7  # [m/s] eq. 34
    w_max: float = 1.0  # [rad/s] eq. 34
    lidar: LidarSpec = LidarSpec()
    sensing_range_m: float | None = None  # default: lidar range

    @property
    def theoretical_width_m(self) -> float:
        """d_r' = d_r + 2 l_s."""
        return theoretical_width(self.width_m, self.safety_m)

    @property
    def body_radius_m(self) -> float:
        """Radius of the robot's round body [m] used for collisions and lidar: d_r / 2."""
        return self.width_m / 2.0

    @property
    def sensing_m(self) -> float:
        return self.lidar.range_m if self.sensing_range_m is None else self.sensing_range_m

    @property
    def wheel_speed_max(self) -> float:
        """Largest wheel angular speed [rad/s]: the one that gives v_max driving straight."""
        return self.v_max / self.wheel_radius_m


@dataclass(frozen=True)
class RobotStart:
    nrid: int
    x: float
    y: float
    theta: float


@dataclass(frozen=True)
class Mission:
    """What every robot must know to fly the mission (served by the world's queryable)."""

    name: str
    swarm_id: str
    dt_s: float
    robot: RobotParams
    formation: FormationMatrix  # nominal formation for all robots of the scenario
    shape: str | None  # library shape of `formation`, None for an explicit matrix
    spacing_m: float  # library spacing l (for explicit matrices: the smallest l_d)
    starts: tuple[RobotStart, ...]
    goal: tuple[float, float]
    route: tuple[tuple[float, float], ...] = ()
    goal_tolerance_m: float = 0.3

    def start_of(self, nrid: int) -> RobotStart:
        for s in self.starts:
            if s.nrid == nrid:
                return s
        raise KeyError(f"no robot with nRID {nrid} in mission {self.name!r}")

    @property
    def nrids(self) -> tuple[int, ...]:
        return tuple(s.nrid for s in self.starts)

    def waypoints(self) -> tuple[tuple[float, float], ...]:
        """Route then goal, in order."""
        return (*self.route, self.goal)
