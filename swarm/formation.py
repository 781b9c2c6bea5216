"""Formation matrices, slots and the formation library (paper eq. 19-24; DESIGN.md §4).

A formation matrix F_d is 4 x n: column j is [nRID_j, leader nRID, l_d, phi_d]. The root (the
formation leader) has leader 0 and l_d = phi_d = 0. Slots are positions in the formation frame
(root at the origin, x forward) obtained by composing the columns down the tree.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from swarm.kinematics import wrap_angle

SHAPES = ("column", "line", "wedge", "triangle")
WEDGE_HALF_ANGLE = math.pi / 4  # [rad] alpha of the wedge (DESIGN.md §4)
SLOT_GAP_MIN_M = 1e-6  # [m] two slots closer than this are one place (a matrix is rejected)


class FormationError(ValueError):
    """An invalid formation matrix or library request; the message names the bad column."""


@dataclass(frozen=True)
class FormationMatrix:
    """A validated, immutable formation matrix (eq. 19-20).

    Build it with `FormationMatrix.from_columns` or `library_shape`; the constructor validates
    and never half-applies: an invalid matrix raises `FormationError`.

    >>> m = FormationMatrix.from_columns([[1, 0, 0, 0], [2, 1, 1.0, math.pi]])
    >>> m.slot(2).round(9).tolist()
    [-1.0, 0.0]
    """

    nrids: tuple[int, ...]
    leaders: tuple[int, ...]
    distances: tuple[float, ...]  # l_d [m]
    bearings: tuple[float, ...]  # phi_d [rad], relative to the leader's heading
    _slots: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    # Of the slots, computed once: the leader's strategy asks for both every tick (eq. 31-32).
    _min_gap: float = field(init=False, repr=False, compare=False)  # [m] inf below two
    _spread: float = field(init=False, repr=False, compare=False)  # W_c [m]
    # `offset` and `chain` as answered so far: a follower asks both every tick, of a matrix
    # that changes a few times a mission (the matrix is immutable, so are the answers).
    _memo: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = len(self.nrids)
        if not (len(self.leaders) == len(self.distances) == len(self.bearings) == n):
            raise FormationError("formation matrix: rows must all have the same length")
        if n == 0:
            raise FormationError("formation matrix: needs at least one column")
        for j in range(n):
            values = (self.nrids[j], self.leaders[j], self.distances[j], self.bearings[j])
            for v in values:  # a loop, not all() of a generator: ~2x cheaper for 4 values
                if not (isinstance(v, (int, float)) and math.isfinite(v)):
                    raise FormationError(f"formation matrix column {j}: non-finite value {values}")
            if self.nrids[j] < 1:
                raise FormationError(
                    f"formation matrix column {j}: nRID must be >= 1, got {self.nrids[j]}"
                )
        seen: dict[int, int] = {}
        for j, nrid in enumerate(self.nrids):
            if nrid in seen:
                raise FormationError(
                    f"formation matrix column {j}: duplicate nRID {nrid} (also column {seen[nrid]})"
                )
            seen[nrid] = j
        roots = [j for j in range(n) if self.leaders[j] == 0]
        if len(roots) != 1:
            raise FormationError(
                f"formation matrix: expected exactly one root column (leader 0), got {len(roots)}"
            )
        for j in range(n):
            if self.leaders[j] == 0:
                if self.distances[j] != 0 or self.bearings[j] != 0:
                    raise FormationError(
                        f"formation matrix column {j}: the root must be [nRID, 0, 0, 0]"
                    )
                continue
            if self.leaders[j] == self.nrids[j]:
                raise FormationError(
                    f"formation matrix column {j}: nRID {self.nrids[j]} follows itself"
                )
            if self.leaders[j] not in seen:
                raise FormationError(
                    f"formation matrix column {j}: leader {self.leaders[j]} of nRID "
                    f"{self.nrids[j]} names no column"
                )
            if not self.distances[j] > 0:
                raise FormationError(
                    f"formation matrix column {j}: l_d must be > 0 for a follower, "
                    f"got {self.distances[j]}"
                )
        # Composition down the tree also detects cycles: a column never reached from the root.
        # In plain floats (the same roundings as numpy's elementwise ones): the leader builds
        # a few matrices a tick (scaled, relabelled) and numpy's fixed cost per small array
        # was most of each construction.
        xy: list[tuple[float, float] | None] = [None] * n
        xy[roots[0]] = (0.0, 0.0)
        done = {roots[0]}
        frontier = [roots[0]]
        children: dict[int, list[int]] = {}
        for j in range(n):
            if self.leaders[j] != 0:
                children.setdefault(seen[self.leaders[j]], []).append(j)
        while frontier:
            p = frontier.pop()
            px, py = xy[p]  # type: ignore[misc]
            for c in children.get(p, []):
                d, a = float(self.distances[c]), float(self.bearings[c])
                xy[c] = (px + d * math.cos(a), py + d * math.sin(a))
                done.add(c)
                frontier.append(c)
        slots = np.array([(math.nan, math.nan) if q is None else q for q in xy], dtype=float)
        if len(done) != n:
            bad = min(j for j in range(n) if j not in done)
            raise FormationError(
                f"formation matrix column {bad}: nRID {self.nrids[bad]} is on a leader cycle "
                "(the leader relation must be a tree rooted at the formation leader)"
            )
        a, b, gap = _closest_pair(slots)
        if n > 1 and gap < SLOT_GAP_MIN_M:
            # Two robots sent to one place: no shrink keeps them apart (eq. 31's s_min is
            # d_r' over the smallest slot distance), and they would only push each other.
            raise FormationError(
                f"formation matrix: nRIDs {self.nrids[a]} and {self.nrids[b]} share a slot, "
                f"[{slots[a, 0]:.3g}, {slots[a, 1]:.3g}] m from the root's"
            )
        object.__setattr__(self, "_slots", slots)
        object.__setattr__(self, "_min_gap", gap)
        ys = [q[1] for q in xy if q is not None]  # all of them: the tree is whole
        object.__setattr__(self, "_spread", float(max(ys) - min(ys)))
        object.__setattr__(self, "_memo", {})
        slots.setflags(write=False)

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def from_columns(cls, columns: Iterable[Sequence[float]]) -> FormationMatrix:
        """Build from columns [nRID, leader, l_d, phi_d] (the YAML/wire layout)."""
        cols = [list(c) for c in columns]
        for j, c in enumerate(cols):
            if len(c) != 4:
                raise FormationError(
                    f"formation matrix column {j}: expected 4 numbers [nRID, leader, l_d, phi_d], "
                    f"got {len(c)}"
                )
            for v in c:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise FormationError(
                        f"formation matrix column {j}: expected numbers, got {v!r}"
                    )
            for k in (0, 1):
                if not (math.isfinite(c[k]) and float(c[k]).is_integer()):
                    raise FormationError(
                        f"formation matrix column {j}: nRID and leader must be integers, got {c[k]}"
                    )
        return cls(
            nrids=tuple(int(c[0]) for c in cols),
            leaders=tuple(int(c[1]) for c in cols),
            distances=tuple(float(c[2]) for c in cols),
            bearings=tuple(float(c[3]) for c in cols),
        )

    @classmethod
    def from_slots(
        cls, slots: dict[int, Sequence[float]], leaders: dict[int, int]
    ) -> FormationMatrix:
        """Matrix whose composed slots equal `slots` for the given leader relation.

        `leaders[root] == 0`; every other robot's (l_d, phi_d) is its slot's offset from its
        leader's slot, in polar form.
        """
        cols = []
        for nrid in sorted(slots):
            lead = leaders[nrid]
            if lead == 0:
                cols.append([nrid, 0, 0.0, 0.0])
                continue
            d = np.asarray(slots[nrid], float) - np.asarray(slots[lead], float)
            cols.append([nrid, lead, float(math.hypot(d[0], d[1])), float(math.atan2(d[1], d[0]))])
        return cls.from_columns(cols)

    def columns(self) -> list[list[float]]:
        """Columns as plain lists [nRID, leader, l_d, phi_d] (the YAML/wire layout)."""
        return [
            [self.nrids[j], self.leaders[j], self.distances[j], self.bearings[j]]
            for j in range(self.n)
        ]

    # -- queries --------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.nrids)

    @property
    def root(self) -> int:
        """nRID of the formation leader (the column whose leader is 0)."""
        return self.nrids[self.leaders.index(0)]

    def index(self, nrid: int) -> int:
        try:
            return self.nrids.index(nrid)
        except ValueError:
            raise FormationError(f"formation matrix: no column for nRID {nrid}") from None

    def leader_of(self, nrid: int) -> int:
        return self.leaders[self.index(nrid)]

    def desired(self, nrid: int) -> tuple[float, float]:
        """(l_d [m], phi_d [rad]) of `nrid` from its designated leader."""
        j = self.index(nrid)
        return self.distances[j], self.bearings[j]

    def slots(self) -> NDArray[np.float64]:
        """Slot positions (n, 2) [m] in the formation frame, in column order (read-only)."""
        return self._slots

    def slot(self, nrid: int) -> NDArray[np.float64]:
        return self._slots[self.index(nrid)]

    def slot_map(self) -> dict[int, NDArray[np.float64]]:
        return {nrid: self._slots[j] for j, nrid in enumerate(self.nrids)}

    def offset(self, nrid: int, reference: int) -> tuple[float, float]:
        """Offset (l [m], phi [rad]) of `nrid`'s slot from `reference`'s slot (re-rooting).

        The formation frame is the root's heading frame; every robot in formation holds the
        root's heading (eq. 13: theta_FV = theta_L), so this is also the bearing relative to
        `reference`'s heading.
        """
        key = ("offset", nrid, reference)
        got = self._memo.get(key)
        if got is None:
            d = self.slot(nrid) - self.slot(reference)
            got = float(math.hypot(d[0], d[1])), float(wrap_angle(math.atan2(d[1], d[0])))
            self._memo[key] = got
        return got

    def chain(self, nrid: int) -> list[int]:
        """Designated leader chain of `nrid` up to the root, nearest first (excludes nrid)."""
        key = ("chain", nrid)
        got = self._memo.get(key)
        if got is None:
            out = []
            cur = self.leader_of(nrid)
            while cur != 0:
                out.append(cur)
                cur = self.leader_of(cur)
            got = self._memo[key] = tuple(out)
        return list(got)

    def scaled(self, s: float) -> FormationMatrix:
        """Isomorphic formation: every l_d scaled by s > 0, bearings kept (σ = 1)."""
        if not (math.isfinite(s) and s > 0):
            raise FormationError(f"formation scale must be a positive number, got {s}")
        return FormationMatrix(
            self.nrids, self.leaders, tuple(d * s for d in self.distances), self.bearings
        )

    def relabelled(self, mapping: dict[int, int]) -> FormationMatrix:
        """Same geometry with nRIDs renamed by `mapping` (old -> new, a permutation)."""
        return FormationMatrix(
            tuple(mapping.get(i, i) for i in self.nrids),
            tuple(0 if lead == 0 else mapping.get(lead, lead) for lead in self.leaders),
            self.distances,
            self.bearings,
        )


# -- widths (DESIGN.md §4 "Widths", eq. 31-32) -----------------------------------------------


def theoretical_width(width_m: float, safety_m: float) -> float:
    """d_r' = d_r + 2 l_s [m]: a robot's width with the safety expansion on both sides."""
    return width_m + 2.0 * safety_m


def lateral_spread(matrix: FormationMatrix) -> float:
    """W_c [m]: spread of the slots' lateral (y) offsets in the formation frame."""
    return matrix._spread


def formation_width(matrix: FormationMatrix, robot_width_m: float) -> float:
    """D_Fmax = W_c + d_r' [m], with robot_width_m = d_r' (the theoretical width)."""
    return lateral_spread(matrix) + robot_width_m


@functools.lru_cache(maxsize=64)
def _lower_triangle(n: int) -> NDArray[np.bool_]:
    """(n, n) mask of the diagonal and below, read-only (shared)."""
    mask = np.tri(n, dtype=bool)
    mask.setflags(write=False)
    return mask


def _closest_pair(slots: NDArray[np.float64]) -> tuple[int, int, float]:
    """(row, row, distance [m]) of the two closest of `slots` (n, 2); (-1, -1, inf) below two."""
    n = len(slots)
    if n < 2:
        return -1, -1, math.inf
    d = np.hypot(slots[:, None, 0] - slots[None, :, 0], slots[:, None, 1] - slots[None, :, 1])
    d[_lower_triangle(n)] = np.inf
    a, b = divmod(int(np.argmin(d)), n)
    return a, b, float(d[a, b])


def min_slot_distance(matrix: FormationMatrix) -> float:
    """Smallest distance between two slots [m] (inf for a single robot)."""
    return matrix._min_gap


def closest_slots(matrix: FormationMatrix) -> tuple[int, int, float]:
    """(nRID, nRID, distance [m]) of the two closest slots; needs two robots or more."""
    if matrix.n < 2:
        raise ValueError("closest_slots: needs at least two robots")
    a, b, d = _closest_pair(matrix.slots())
    return matrix.nrids[a], matrix.nrids[b], d


def min_scale(matrix: FormationMatrix, robot_width_m: float) -> float:
    """s_min: smallest scale at which no two slots are closer than d_r' (robot_width_m)."""
    dmin = min_slot_distance(matrix)
    return 0.0 if math.isinf(dmin) else robot_width_m / dmin


def threshold_ratio(matrix: FormationMatrix, robot_width_m: float) -> float:
    """rho_t = (s_min W_c + d_r') / D_Fmax, capped at 1 (DESIGN.md §4)."""
    w_c = lateral_spread(matrix)
    d_fmax = w_c + robot_width_m
    return min(1.0, (min_scale(matrix, robot_width_m) * w_c + robot_width_m) / d_fmax)


# -- library (eq. 21-24) -------------------------------------------------------------------


def _library_columns(shape: str, n: int, spacing: float) -> list[list[float]]:
    """Columns for positions 1..n (position 1 is the root)."""
    cols: list[list[float]] = [[1, 0, 0.0, 0.0]]
    for j in range(2, n + 1):
        sign = 1.0 if j % 2 == 0 else -1.0
        if shape == "column":
            cols.append([j, j - 1, spacing, math.pi])
        elif shape == "line":
            cols.append([j, 1 if j <= 3 else j - 2, spacing, sign * math.pi / 2])
        elif shape == "wedge":
            cols.append([j, 1 if j <= 3 else j - 2, spacing, sign * (math.pi - WEDGE_HALF_ANGLE)])
        elif shape == "triangle":
            rank = j // 2  # pairs (2,3), (4,5), ... at l, 2l, ...
            cols.append([j, 1, rank * spacing, sign * 3 * math.pi / 4])
        else:
            raise FormationError(f"unknown formation shape {shape!r}; expected one of {SHAPES}")
    return cols


def library_shape(shape: str, nrids: Sequence[int] | int, spacing: float) -> FormationMatrix:
    """Library formation `shape` for the robots `nrids` (or 1..n), spacing l [m] (eq. 21-24).

    Positions are filled in nRID order: the lowest nRID is the root.

    >>> m = library_shape("triangle", 5, 1.3)
    >>> round(lateral_spread(m), 3)
    3.677
    """
    if shape not in SHAPES:
        raise FormationError(f"unknown formation shape {shape!r}; expected one of {SHAPES}")
    if not (math.isfinite(spacing) and spacing > 0):
        raise FormationError(f"formation spacing must be a positive number [m], got {spacing}")
    ids = tuple(range(1, nrids + 1)) if isinstance(nrids, int) else tuple(sorted(nrids))
    if not ids:
        raise FormationError("a formation needs at least one robot")
    return _library_shape(shape, ids, float(spacing))


@functools.lru_cache(maxsize=256)
def _library_shape(shape: str, ids: tuple[int, ...], spacing: float) -> FormationMatrix:
    """`library_shape` for validated arguments; matrices are immutable, so they are shared:
    the leader asks for the same few shapes every tick."""
    m = FormationMatrix.from_columns(_library_columns(shape, len(ids), spacing))
    return m.relabelled({pos: nrid for pos, nrid in enumerate(ids, start=1)})
