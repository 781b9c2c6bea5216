"""The world's simulation core: robot state arrays, exact integration, contacts, encoders, lidar.

Mutable numpy state, no I/O, no Zenoh, no clocks. One `WorldSim.step` integrates eq. 2
exactly (an arc per robot) from the commanded wheel speeds; a move that would make a body
penetrate an obstacle or another body stops at contact; encoders count the wheel rotation
actually executed; every robot then gets a lidar scan from its new pose. A step in which
no body can reach anything (the common case) moves in one call of sim_world/_physics_kernel.c
where the install built it, the same doubles as the numpy search that runs otherwise.
"""

from __future__ import annotations

import base64
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from sim_world.lidar import LidarScene
from swarm.kinematics import body_from_wheels, unicycle_step, wheel_travel_to_ticks
from swarm.params import RobotParams

try:  # the step's common case compiled (sim_world/_physics_kernel.c), where it was built
    from sim_world import _physics_kernel as _KERNEL  # noqa: N812 (a module held as a constant)
except ImportError:  # no C compiler at install time: the numpy step, same doubles
    _KERNEL = None

CONTACT_TOL_M = 1e-6  # a body this close to an obstacle or another body is touching it
_ADVANCE_ITERS = 4  # conservative-advancement passes (each provably collision-free)
_SAMPLES = 8  # samples of the rest of the arc, to find the first blocked stretch
_BISECT_ITERS = 32  # bisection passes: fraction resolved to 2**-32 of the step
_PAIR_ROUNDS = 8  # robot-robot refinement rounds before the stop-in-place fallback
STATE_SCHEMA = 1


@dataclass
class StepResult:
    """What one world step produced, robots in `WorldSim.nrids` order."""

    tick: int
    t: float  # [s] simulation time after the step
    encoder_ticks: NDArray[np.int64]  # (N, 2) ticks (left, right) during the step
    encoder_counts: NDArray[np.int64]  # (N, 2) ticks since the start, this step's included
    scans: NDArray[np.float64]  # (N, beams) lidar ranges [m] from the new poses
    # ("robot_obstacle", nrid, 0) or ("robot_robot", nrid_a, nrid_b), a < b: contacts that
    # began in this step (a contact that persists over ticks is one episode)
    new_collisions: list[tuple[str, int, int]] = field(default_factory=list)


class WorldSim:
    """State of every robot in the world, stepped by `step()`.

    Metrics (over every robot, live or dead, since the start):
    `min_clearance_m`: smallest distance [m] from a robot body's edge to a static obstacle
    (negative would mean penetration); `min_separation_m`: smallest CENTRE-to-centre distance
    [m] between two robots (bodies touch at 2 * body radius); `collisions`: contact episodes
    per kind. Both distances are +inf while there is nothing to measure.

    `compiled`: the world's C kernels (the free step's move, the scene's signed distance and
    lidar narrow phase) where the install built them (None), or never (False); the same
    doubles either way.
    """

    def __init__(
        self,
        params: RobotParams,
        nrids: Sequence[int],
        poses: ArrayLike,
        polygons: Sequence[shapely.Polygon],
        circles: Sequence[tuple[float, float, float]],
        dt_s: float,
        rng: np.random.Generator,
        compiled: bool | None = None,
    ) -> None:
        if compiled and _KERNEL is None:
            raise ValueError("compiled: sim_world._physics_kernel was not built by this install")
        # The free steps in C where it was built, unless told otherwise: the same doubles.
        self.compiled = _KERNEL is not None if compiled is None else bool(compiled)
        self.params = params
        self.nrids: tuple[int, ...] = tuple(int(n) for n in nrids)
        if len(set(self.nrids)) != len(self.nrids):
            raise ValueError(f"nrids: expected unique robot ids, got {list(self.nrids)}")
        self._index = {n: i for i, n in enumerate(self.nrids)}
        n = len(self.nrids)
        self.poses = np.array(poses, dtype=float)
        if self.poses.shape != (n, 3):
            raise ValueError(f"poses: expected shape ({n}, 3), got {self.poses.shape}")
        if not np.isfinite(self.poses).all():
            raise ValueError("poses: expected finite [x, y, theta] per robot, got NaN or inf")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s: expected a positive number [s], got {dt_s!r}")
        self.dt_s = float(dt_s)
        self.rng = rng
        self.scene = LidarScene(polygons, circles, compiled=compiled)
        self.body_radius_m = params.body_radius_m
        self.wheel = np.zeros((n, 2))  # [rad/s] last commanded (left, right), clamped
        self.remainder = np.zeros((n, 2))  # fractional encoder ticks carried per wheel
        self.encoder_count = np.zeros((n, 2), dtype=np.int64)  # the encoders' running counts
        self.alive = np.ones(n, dtype=bool)
        self.tick = 0
        self.t = 0.0
        self.collisions = {"robot_obstacle": 0, "robot_robot": 0}
        # bodies touching now (pairs: upper triangle); a start in contact is no new episode
        clearance = self._clearance(self.poses[:, :2])
        # (centres, their clearance) where the last step ended: the next one starts there
        self._last_clearance: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        centre = self._centre_distances(self.poses[:, :2])
        self._obstacle_contact = clearance <= CONTACT_TOL_M
        self._pair_contact = np.triu(centre <= 2 * self.body_radius_m + CONTACT_TOL_M, 1)
        self.min_clearance_m = float(clearance.min()) if n else math.inf
        self.min_separation_m = _min_upper(centre)

    # ---------------------------------------------------------------- commands
    def index_of(self, nrid: int) -> int:
        try:
            return self._index[int(nrid)]
        except KeyError:
            raise KeyError(f"no robot with nRID {nrid} in the world") from None

    def set_wheels(self, nrid: int, w_left: float, w_right: float) -> None:
        """Command wheel speeds [rad/s] of one robot, clamped to +-wheel_speed_max.

        A dead robot ignores commands (its wheels stay at zero).
        """
        i = self.index_of(nrid)
        w_left, w_right = float(w_left), float(w_right)
        if not (math.isfinite(w_left) and math.isfinite(w_right)):
            raise ValueError(
                f"wheels of nRID {nrid}: expected finite [rad/s], got {[w_left, w_right]}"
            )
        if self.alive[i]:
            lim = self.params.wheel_speed_max
            self.wheel[i] = (min(max(w_left, -lim), lim), min(max(w_right, -lim), lim))

    def set_all_wheels(self, w: ArrayLike) -> None:
        """Command all wheel speeds at once: (N, 2) [rad/s] in `nrids` order, clamped."""
        arr = np.asarray(w, dtype=float)
        if arr.shape != self.wheel.shape or not np.isfinite(arr).all():
            raise ValueError(
                f"wheels: expected finite ({len(self.nrids)}, 2) [rad/s], got shape {arr.shape}"
            )
        lim = self.params.wheel_speed_max
        self.wheel = np.where(self.alive[:, None], np.minimum(np.maximum(arr, -lim), lim), 0.0)

    def stop(self, nrid: int) -> None:
        """Zero the wheels of a robot (it keeps its body and may be commanded again)."""
        self.wheel[self.index_of(nrid)] = 0.0

    def mark_dead(self, nrid: int) -> None:
        """A lost robot: wheels zeroed for good; its body stays in the world."""
        i = self.index_of(nrid)
        self.wheel[i] = 0.0
        self.alive[i] = False

    # ---------------------------------------------------------------- geometry
    def _clearance_now(self) -> NDArray[np.float64]:
        """Clearance of the bodies where they are: the one the last step ended with, unless
        the poses changed since (the static-obstacle distance is the step's dearest query)."""
        xy = self.poses[:, :2]
        last = self._last_clearance
        if last is not None and np.array_equal(last[0], xy):
            return last[1]
        return self._clearance(xy)

    def _clearance(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Body-edge clearance [m] to the static obstacles for centres xy (K, 2)."""
        return self.scene.signed_distance_m(xy) - self.body_radius_m

    @staticmethod
    def _centre_distances(xy: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])

    def _pose_at(
        self, idx: NDArray[np.int64], frac: NDArray[np.float64], v: NDArray, om: NDArray
    ) -> NDArray[np.float64]:
        """Poses (K, 3) of robots idx after fraction frac of this step's arc (eq. 2, exact)."""
        p = self.poses[idx]
        x, y, th = unicycle_step(
            p[:, 0], p[:, 1], p[:, 2], v[idx] * frac, om[idx] * frac, self.dt_s
        )
        return np.column_stack([x, y, th])

    def _xy_at(
        self, idx: NDArray[np.int64], frac: NDArray[np.float64], v: NDArray, om: NDArray
    ) -> NDArray[np.float64]:
        """Centres (K, 2) on the same arcs as `_pose_at`, lean for the search loops."""
        p = self.poses[idx]
        dth = om[idx] * (frac * self.dt_s)
        chord = v[idx] * (frac * self.dt_s) * np.sinc(dth / (2.0 * np.pi))
        mid = p[:, 2] + dth / 2.0
        out = np.empty((len(idx), 2))
        out[:, 0] = p[:, 0] + chord * np.cos(mid)
        out[:, 1] = p[:, 1] + chord * np.sin(mid)
        return out

    def _static_fraction(
        self, v: NDArray, om: NDArray, c0: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Largest fraction of each arc keeping the body clear of static obstacles."""
        n = len(self.nrids)
        frac = np.ones(n)
        blocked = np.zeros(n, dtype=bool)
        arc_m = np.abs(v) * self.dt_s
        floor_m = np.minimum(c0, 0.0)  # a body that starts penetrating may not go deeper
        idx = np.flatnonzero((arc_m > 0.0) & (c0 <= arc_m))  # others cannot reach anything
        if len(idx) == 0:
            return frac, blocked
        # conservative advancement: the centre moves at most frac * arc, distance is 1-Lipschitz
        safe = np.zeros(len(idx))
        for _ in range(_ADVANCE_ITERS):
            c = self._clearance(self._xy_at(idx, safe, v, om))
            safe = np.minimum(1.0, safe + np.maximum(c - floor_m[idx], 0.0) / arc_m[idx])
        todo = safe < 1.0
        idx, safe = idx[todo], safe[todo]
        if len(idx) == 0:
            return frac, blocked
        # sample the rest of the arc; the first blocked sample brackets the contact
        j = np.arange(1, _SAMPLES + 1) / _SAMPLES
        f_s = safe[:, None] + (1.0 - safe[:, None]) * j[None, :]  # (K, S)
        rep = np.repeat(idx, _SAMPLES)
        c = self._clearance(self._xy_at(rep, f_s.reshape(-1), v, om))
        clear = (c >= floor_m[rep]).reshape(len(idx), _SAMPLES)
        hit_any = ~clear.all(axis=1)
        first = np.argmin(clear, axis=1)  # first False
        lo = np.where(first == 0, safe, f_s[np.arange(len(idx)), np.maximum(first - 1, 0)])
        hi = f_s[np.arange(len(idx)), first]
        idx, lo, hi = idx[hit_any], lo[hit_any], hi[hit_any]
        for _ in range(_BISECT_ITERS):
            mid = 0.5 * (lo + hi)
            ok = self._clearance(self._xy_at(idx, mid, v, om)) >= floor_m[idx]
            lo = np.where(ok, mid, lo)
            hi = np.where(ok, hi, mid)
        frac[idx] = lo
        blocked[idx] = True
        return frac, blocked

    def _pair_fraction(
        self, v: NDArray, om: NDArray, frac: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Shrink fractions so that no two bodies end closer than 2 r (or than they started)."""
        n = len(self.nrids)
        blocked = np.zeros((n, n), dtype=bool)
        if n < 2:
            return frac, blocked
        d0 = self._centre_distances(self.poses[:, :2])
        allowed = np.minimum(2.0 * self.body_radius_m, d0)
        if not (np.abs(v) > 0.0).any():
            return frac, blocked
        allr = np.arange(n)
        for rnd in range(_PAIR_ROUNDS + n + 1):
            xy = self._xy_at(allr, frac, v, om)
            conflict = (self._centre_distances(xy) < allowed) & _upper(n)
            a, b = np.nonzero(conflict)
            if len(a) == 0:
                break
            blocked[a, b] = True
            if rnd >= _PAIR_ROUNDS:  # fallback: conflicted robots stay where they were
                frac[a] = 0.0
                frac[b] = 0.0
                continue
            # largest common scale lam of both fractions keeping the pair apart
            lo, hi = np.zeros(len(a)), np.ones(len(a))
            for _ in range(_BISECT_ITERS):
                mid = 0.5 * (lo + hi)
                pa = self._xy_at(a, mid * frac[a], v, om)
                pb = self._xy_at(b, mid * frac[b], v, om)
                ok = np.hypot(pa[:, 0] - pb[:, 0], pa[:, 1] - pb[:, 1]) >= allowed[a, b]
                lo = np.where(ok, mid, lo)
                hi = np.where(ok, hi, mid)
            scale = np.ones(n)
            np.minimum.at(scale, a, lo)
            np.minimum.at(scale, b, lo)
            frac = frac * scale
        return frac, blocked

    # ---------------------------------------------------------------- stepping
    def scan(self) -> NDArray[np.float64]:
        """Lidar scans (N, beams) [m] of every robot from the current poses."""
        return self._scan(self._clearance_now())

    def _scan(self, clearance: NDArray[np.float64]) -> NDArray[np.float64]:
        """`scan`, given the bodies' clearance where they are."""
        n = len(self.nrids)
        return self.scene.cast(
            self.poses[:, :2],
            self.poses[:, 2],
            self.params.lidar,
            self.poses[:, :2],
            self.body_radius_m,
            np.arange(n),
            self.rng,
            maybe_inside=clearance <= -self.body_radius_m,
        )

    def _free_move(self, c0: NDArray[np.float64]) -> NDArray[np.int64] | None:
        """The step's move in C when it is free (no body can reach an obstacle or another
        body: every fraction 1): poses and remainders updated, the encoder ticks returned.
        None, nothing changed, when it may not be free or the kernel was not built."""
        if not self.compiled:
            return None
        p, n = self.params, len(self.nrids)
        poses, xy = np.empty((n, 3)), np.empty((n, 2))
        ticks, remainder = np.empty((n, 2), dtype=np.int64), np.empty((n, 2))
        free = _KERNEL.free_move(  # type: ignore[union-attr]
            np.ascontiguousarray(self.poses, dtype=float),
            np.ascontiguousarray(self.wheel, dtype=float),
            np.ascontiguousarray(self.alive, dtype=bool),
            np.ascontiguousarray(c0, dtype=float),
            np.ascontiguousarray(self.remainder, dtype=float),
            poses, ticks, remainder, xy,
            p.wheel_radius_m, p.half_axle_m, self.dt_s, self.body_radius_m,
            float(p.encoder_lines),
        )  # fmt: skip
        if not free:
            return None
        self.poses, self.remainder = poses, remainder
        return ticks

    def step(self) -> StepResult:
        """Advance the world by dt_s: move, stop at contact, count ticks and contacts, scan."""
        p = self.params
        n = len(self.nrids)
        c0 = self._clearance_now()
        ticks = self._free_move(c0)
        blocked_static: NDArray[np.bool_] | bool = False
        blocked_pair: NDArray[np.bool_] | bool = False
        if ticks is None:  # a body may reach something: every fraction searched
            wheel = np.where(self.alive[:, None], self.wheel, 0.0)
            v, om = body_from_wheels(wheel[:, 0], wheel[:, 1], p.wheel_radius_m, p.half_axle_m)
            v, om = np.asarray(v, dtype=float).reshape(n), np.asarray(om, dtype=float).reshape(n)
            frac, blocked_static = self._static_fraction(v, om, c0)
            frac, blocked_pair = self._pair_fraction(v, om, frac)
            self.poses = self._pose_at(np.arange(n), frac, v, om)
            ticks, self.remainder = wheel_travel_to_ticks(
                wheel * (frac[:, None] * self.dt_s), self.remainder, p.encoder_lines
            )
        self.encoder_count = self.encoder_count + ticks
        self.tick += 1
        self.t = self.tick * self.dt_s

        # contacts: an episode starts when a body that was not touching touches
        clearance = self._clearance(self.poses[:, :2])
        self._last_clearance = (self.poses[:, :2].copy(), clearance)
        centre = self._centre_distances(self.poses[:, :2])
        obstacle_now = blocked_static | (clearance <= CONTACT_TOL_M)
        touching = centre <= 2.0 * self.body_radius_m + CONTACT_TOL_M
        pair_now = (blocked_pair | touching) & _upper(n)
        # Most steps touch nothing: the episodes are looked for only where something touches.
        new_obs: list[int] = []
        if obstacle_now.any():
            new_obs = np.flatnonzero(obstacle_now & ~self._obstacle_contact).tolist()
        new_pairs: list[tuple[int, int]] = []
        if pair_now.any():
            a, b = np.nonzero(pair_now & ~self._pair_contact)
            new_pairs = list(zip(a.tolist(), b.tolist(), strict=True))
        self._obstacle_contact = obstacle_now
        self._pair_contact = pair_now
        events: list[tuple[str, int, int]] = [("robot_obstacle", self.nrids[i], 0) for i in new_obs]
        events += [("robot_robot", *sorted((self.nrids[a], self.nrids[b]))) for a, b in new_pairs]
        self.collisions["robot_obstacle"] += len(new_obs)
        self.collisions["robot_robot"] += len(new_pairs)
        if n:
            self.min_clearance_m = min(self.min_clearance_m, float(clearance.min()))
        self.min_separation_m = min(self.min_separation_m, _min_upper(centre))

        return StepResult(
            self.tick, self.t, ticks, self.encoder_count, self._scan(clearance), events
        )

    @property
    def metrics(self) -> dict[str, Any]:
        """Run-report metrics (DESIGN.md §8 names); distances [m], None when unmeasured."""
        return {
            "min_clearance": _finite_or_none(self.min_clearance_m),
            "min_separation": _finite_or_none(self.min_separation_m),
            "collisions": dict(self.collisions),
        }

    # ---------------------------------------------------------------- checkpoint
    def state_dict(self, packed: bool = False) -> dict[str, Any]:
        """Everything needed to resume bit-for-bit, as plain JSON-able types.

        The static scene and robot params are not included: they come from the scenario.
        `packed`: the float arrays as `pack_floats` strings instead of lists (the world's
        checkpoint, every tick: JSON spells each float out, ~1 µs apiece).
        """
        a, b = np.nonzero(self._pair_contact) if self._pair_contact.any() else ((), ())
        floats = pack_floats if packed else np.ndarray.tolist
        return {
            "schema": STATE_SCHEMA,
            "nrids": list(self.nrids),
            "dt_s": self.dt_s,
            "tick": self.tick,
            "t": self.t,
            "poses": floats(self.poses),
            "wheel": floats(self.wheel),
            "remainder": floats(self.remainder),
            "encoder_count": self.encoder_count.tolist(),
            "alive": self.alive.tolist(),
            "obstacle_contact": self._obstacle_contact.tolist(),
            "pair_contact": [[int(i), int(j)] for i, j in zip(a, b, strict=True)],
            "metrics": self.metrics,
            "rng": self.rng.bit_generator.state,
        }

    @classmethod
    def from_state_dict(
        cls,
        state: dict[str, Any],
        params: RobotParams,
        polygons: Sequence[shapely.Polygon],
        circles: Sequence[tuple[float, float, float]],
    ) -> WorldSim:
        """Rebuild a world from `state_dict()` output and the scenario's params and scene."""
        if state.get("schema") != STATE_SCHEMA:
            raise ValueError(
                f"checkpoint schema: expected {STATE_SCHEMA}, got {state.get('schema')!r}"
            )
        rng_state = state["rng"]
        bit_gen = getattr(np.random, rng_state["bit_generator"])()
        bit_gen.state = rng_state
        sim = cls(
            params,
            state["nrids"],
            unpack_floats(state["poses"]).reshape(-1, 3),
            polygons,
            circles,
            float(state["dt_s"]),
            np.random.Generator(bit_gen),
        )
        n = len(sim.nrids)
        sim.wheel = unpack_floats(state["wheel"]).reshape(n, 2)
        sim.remainder = unpack_floats(state["remainder"]).reshape(n, 2)
        counts = state.get("encoder_count", np.zeros((n, 2)))  # older checkpoints: from 0
        sim.encoder_count = np.array(counts, dtype=np.int64).reshape(n, 2)
        sim.alive = np.array(state["alive"], dtype=bool).reshape(n)
        sim.tick = int(state["tick"])
        sim.t = float(state["t"])
        sim._obstacle_contact = np.array(state["obstacle_contact"], dtype=bool).reshape(n)
        sim._pair_contact = np.zeros((n, n), dtype=bool)
        for i, j in state["pair_contact"]:
            sim._pair_contact[i, j] = True
        m = state["metrics"]
        sim.min_clearance_m = _none_to_inf(m["min_clearance"])
        sim.min_separation_m = _none_to_inf(m["min_separation"])
        sim.collisions = {k: int(v) for k, v in m["collisions"].items()}
        return sim


@functools.lru_cache(maxsize=8)
def _upper(n: int) -> NDArray[np.bool_]:
    """(n, n) mask of the pairs i < j (read-only, shared: built once per team size)."""
    mask = np.triu(np.ones((n, n), dtype=bool), 1)
    mask.flags.writeable = False
    return mask


def _min_upper(d: NDArray[np.float64]) -> float:
    n = len(d)
    if n < 2:
        return math.inf
    return float(d[_upper(n)].min())


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def pack_floats(a: NDArray[np.float64]) -> str:
    """A float64 array as base64 of its little-endian bytes: exact, and no float to spell out."""
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f8").tobytes()).decode("ascii")


def unpack_floats(v: Any) -> NDArray[np.float64]:
    """The inverse of `pack_floats` (flat); a list of numbers is taken as it is."""
    if isinstance(v, str):
        return np.frombuffer(base64.b64decode(v, validate=True), dtype="<f8").astype(float)
    return np.array(v, dtype=float)


def _none_to_inf(x: float | None) -> float:
    return math.inf if x is None else float(x)
