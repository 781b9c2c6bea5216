"""Vectorised 2D lidar ray casting against a static scene and the robots' round bodies.

The static scene is built once from shapely polygons (their boundary edges, exterior and
interiors, become segments) and exact circles (cx, cy, r). Robots' bodies are circles given
at every cast.

How a cast stays cheap: a uniform grid lists, for each cell, the static primitives that can
lie within the lidar range of a point in the cell; each caster refines its cell's list by
exact distance and, for polygon edges, keeps only the edges that face it (a ray from outside
a closed boundary enters through a front-facing edge first). Then, rather than testing every
beam against every candidate, each (caster, primitive) pair is tested only on the beams
inside the angular interval the primitive subtends from the caster, so the work grows with
what is near and visible, not with beams x candidates.

That narrow phase runs in C (sim_world/_lidar_kernel.c, one call per tick for every lidar)
where the install could compile it, and in numpy over flat arrays otherwise, with no per-ray
or per-robot Python loop; both give the same ranges bit for bit (tests/unit/test_lidar.py).
Numpy pays a few microseconds of fixed cost per call whatever the array's size, and a tick's
cast is ~150 calls on arrays of a few hundred entries: in C the world's step is ~3x faster
(`benchmarks/bench_world.py`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry.polygon import orient

from swarm.params import LidarSpec, beam_unit_rows

try:  # the narrow phase compiled (sim_world/_lidar_kernel.c), when the install could build it
    from sim_world import _lidar_kernel as _KERNEL  # noqa: N812 (a module held as a constant)
except ImportError:  # no C compiler at install time: the numpy narrow phase, same ranges
    _KERNEL = None

TWO_PI = 2.0 * math.pi
_U_EPS = 1e-12  # a ray through a vertex hits the edge (no gap between adjacent edges)
_BEAM_PAD = 1  # beams added on each side of an angular interval; the exact test decides
_TRIPLES_PER_CHUNK = 2_000_000  # bounds temporary memory: ~20 float64 arrays of this size
SIGN_MARGIN_M = 1e-9  # [m] per metre of the scene's extent: see LidarScene.signed_distance_m


@dataclass(frozen=True)
class _Grid:
    """Per-cell candidate primitive lists for one reach [m]; row `n_cells` is empty."""

    origin_xy: NDArray[np.float64]  # (2,) lower-left corner of cell (0, 0)
    shape: tuple[int, int]  # (nx, ny)
    table: NDArray[np.int32]  # (nx * ny + 1, K), -1 padded


def _segments_of(polygons: Sequence[shapely.Polygon]) -> NDArray[np.float64]:
    """Boundary edges (x0, y0, x1, y1) of the polygons, material on the left of each edge."""
    rows: list[NDArray[np.float64]] = []
    for k, poly in enumerate(polygons):
        if not isinstance(poly, shapely.Polygon) or poly.is_empty:
            raise ValueError(f"polygons[{k}]: expected a non-empty shapely Polygon, got {poly!r}")
        oriented = orient(poly, sign=1.0)  # exterior CCW, interiors CW
        for ring in (oriented.exterior, *oriented.interiors):
            xy = np.asarray(ring.coords, dtype=float)[:, :2]
            rows.append(_pairs(xy))
    if not rows:
        return np.zeros((0, 4))
    seg = np.vstack(rows)
    if not np.isfinite(seg).all():
        raise ValueError("polygons: expected finite coordinates [m], got NaN or inf")
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    return seg[length > 0.0]


def _segments_of_lines(lines: shapely.Geometry | None) -> NDArray[np.float64]:
    """The segments (x0, y0, x1, y1) of a (multi)line string, in GEOS's own coordinates."""
    if lines is None or lines.is_empty:
        return np.zeros((0, 4))
    rows = [_pairs(shapely.get_coordinates(part)) for part in shapely.get_parts(lines)]
    return np.ascontiguousarray(np.vstack(rows))


def _pairs(xy: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.hstack([xy[:-1], xy[1:]])


def _circles_of(circles: Sequence[tuple[float, float, float]]) -> NDArray[np.float64]:
    arr = np.asarray(circles, dtype=float).reshape(-1, 3) if len(circles) else np.zeros((0, 3))
    bad = ~np.isfinite(arr).all(axis=1) | (arr[:, 2] <= 0.0)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"circles[{k}]: expected (cx, cy, r) finite with r > 0 [m], got {arr[k].tolist()}"
        )
    return arr


def _build_grid(
    lo_xy: NDArray[np.float64], hi_xy: NDArray[np.float64], reach_m: float, cell_m: float
) -> _Grid:
    """Cell lists: primitive p is listed in every cell whose square is within reach of its bbox."""
    n = len(lo_xy)
    if n == 0:
        return _Grid(np.zeros(2), (0, 0), np.full((1, 1), -1, dtype=np.int32))
    origin = lo_xy.min(axis=0) - reach_m - cell_m
    top = hi_xy.max(axis=0) + reach_m + cell_m
    nx, ny = (int(v) for v in np.ceil((top - origin) / cell_m))
    i0 = np.floor((lo_xy - reach_m - origin) / cell_m).astype(np.int64)
    i1 = np.floor((hi_xy + reach_m - origin) / cell_m).astype(np.int64)
    wi = i1[:, 0] - i0[:, 0] + 1
    counts = wi * (i1[:, 1] - i0[:, 1] + 1)
    prim = np.repeat(np.arange(n), counts)
    local = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    ci = i0[prim, 0] + local % wi[prim]
    cj = i0[prim, 1] + local // wi[prim]
    cell = ci * ny + cj
    order = np.argsort(cell, kind="stable")
    cell, prim = cell[order], prim[order]
    per_cell = np.bincount(cell, minlength=nx * ny)
    starts = np.cumsum(per_cell) - per_cell
    rank = np.arange(len(cell)) - starts[cell]
    table = np.full((nx * ny + 1, max(int(per_cell.max()), 1)), -1, dtype=np.int32)
    table[cell, rank] = prim
    return _Grid(origin, (nx, ny), table)


def _grid_candidates(grid: _Grid, points_xy: NDArray[np.float64], cell_m: float) -> NDArray:
    """(N, K) candidate primitive ids (-1 padded) for each point."""
    nx, ny = grid.shape
    ij = np.floor((points_xy - grid.origin_xy) / cell_m).astype(np.int64)
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
    row = np.where(inside, ij[:, 0] * ny + ij[:, 1], nx * ny)
    return grid.table[row]


def _beam_intervals(
    start_rad: NDArray[np.float64],
    width_rad: NDArray[np.float64],
    heading_rad: NDArray[np.float64],
    a0_rad: float,
    step_rad: float,
    beams: int,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Beam index ranges [lo, hi] covering an angular interval; two per interval (wrap)."""
    rel = np.mod(start_rad - heading_rad - a0_rad, TWO_PI)
    los, his = [], []
    for shift in (0.0, TWO_PI):
        lo = np.floor((rel - shift) / step_rad).astype(np.int64) - _BEAM_PAD
        hi = np.floor((rel + width_rad - shift) / step_rad).astype(np.int64) + _BEAM_PAD
        # np.minimum/np.maximum, not np.clip: its dtype checks cost more than the work here
        los.append(np.minimum(np.maximum(lo, 0), beams))
        his.append(np.minimum(np.maximum(hi, -1), beams - 1))
    return np.concatenate(los), np.concatenate(his)


def _expand(lo: NDArray[np.int64], hi: NDArray[np.int64]) -> tuple[NDArray, NDArray]:
    """All (interval id, beam index) pairs of the non-empty intervals [lo, hi]."""
    cnt = np.maximum(hi - lo + 1, 0)
    total = int(cnt.sum())
    qid = np.repeat(np.arange(len(lo)), cnt)
    offsets = np.cumsum(cnt) - cnt
    beam = np.arange(total) - np.repeat(offsets - lo, cnt)
    return qid, beam


def _chunks(cnt: NDArray[np.int64]) -> list[slice]:
    """Split intervals into consecutive groups of at most ~_TRIPLES_PER_CHUNK beam tests."""
    csum = np.cumsum(cnt)
    if len(csum) == 0 or csum[-1] <= _TRIPLES_PER_CHUNK:
        return [slice(0, len(cnt))]
    cuts = np.searchsorted(csum, np.arange(_TRIPLES_PER_CHUNK, csum[-1], _TRIPLES_PER_CHUNK))
    edges = np.unique(np.concatenate([[0], cuts + 1, [len(cnt)]]))
    return [slice(int(a), int(b)) for a, b in pairwise(edges)]


UNION_GRID_M = 1e-9  # [m] the snapping grid of `robust_union`'s fallback


def robust_union(geoms: Sequence[shapely.Geometry]) -> shapely.Geometry:
    """The union of `geoms`; where GEOS's exact overlay fails on valid input (walls meeting at
    a subnormal coordinate: "TopologyException: side location conflict"), the union of the
    geometries snapped to a 1 nm grid, instead of a world that cannot start. (Snapping only
    the result, `grid_size`, fails the same way.)"""
    try:
        return shapely.union_all(geoms)
    except shapely.errors.GEOSException:
        return shapely.union_all(shapely.set_precision(list(geoms), UNION_GRID_M))


class LidarScene:
    """Static obstacles for ray casting and clearance queries, built once.

    `polygons` are solid obstacles (rects, polygons, thick walls); `circles` are exact
    (cx, cy, r) discs [m]. `cell_m` is the grid cell used to cull geometry by range.
    """

    def __init__(
        self,
        polygons: Sequence[shapely.Polygon],
        circles: Sequence[tuple[float, float, float]],
        cell_m: float = 2.0,
        compiled: bool | None = None,
    ) -> None:
        if not (math.isfinite(cell_m) and cell_m > 0.0):
            raise ValueError(f"cell_m: expected a positive number [m], got {cell_m!r}")
        if compiled and _KERNEL is None:
            raise ValueError("compiled: sim_world._lidar_kernel was not built by this install")
        self.cell_m = float(cell_m)
        # The narrow phase in C where it was built, unless told otherwise: the same ranges.
        self.compiled = _KERNEL is not None if compiled is None else bool(compiled)
        self.segments = _segments_of(polygons)  # (S, 4) x0, y0, x1, y1
        self.circles = _circles_of(circles)  # (C, 3) cx, cy, r
        self._union = robust_union(list(polygons)) if len(polygons) else None
        self._boundary = None if self._union is None else self._union.boundary
        if self._union is not None:
            shapely.prepare(self._union)
            shapely.prepare(self._boundary)
        self._boundary_segments = _segments_of_lines(self._boundary)
        # below this distance [m] to the boundary the compiled inside test defers to GEOS
        extent_m = float(np.abs(self._boundary_segments).max(initial=0.0))
        self._sign_margin_m = SIGN_MARGIN_M * max(1.0, extent_m)
        s = self.segments
        self._seg_lo = np.minimum(s[:, 0:2], s[:, 2:4])
        self._seg_hi = np.maximum(s[:, 0:2], s[:, 2:4])
        c = self.circles
        self._circ_lo = c[:, 0:2] - c[:, 2:3]
        self._circ_hi = c[:, 0:2] + c[:, 2:3]
        self._grids: dict[float, tuple[_Grid, _Grid]] = {}

    # ---------------------------------------------------------------- clearance
    def inside(self, points_xy: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point (N, 2) lies inside (or on) a static obstacle."""
        p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        out = np.zeros(len(p), dtype=bool)
        if self._union is not None:
            out |= shapely.intersects_xy(self._union, p[:, 0], p[:, 1])
        if len(self.circles):
            c = self.circles
            d = np.hypot(p[:, None, 0] - c[None, :, 0], p[:, None, 1] - c[None, :, 1])
            out |= (d <= c[None, :, 2]).any(axis=1)
        return out

    def signed_distance_m(self, points_xy: ArrayLike) -> NDArray[np.float64]:
        """Signed distance [m] from each point (N, 2) to the nearest obstacle surface.

        Negative inside an obstacle; +inf when the scene is empty. Compiled, the distance is
        GEOS's own arithmetic over the union's boundary segments and the sign an even-odd
        crossing count, trusted only farther than `_sign_margin_m` from the boundary: nearer
        points are GEOS's to answer, so both paths give the same doubles.
        """
        if not self.compiled:
            return self._signed_distance_geos(points_xy)
        p = np.ascontiguousarray(np.asarray(points_xy, dtype=float).reshape(-1, 2))
        out = np.empty(len(p))
        unsure = np.empty(len(p), dtype=np.uint8)
        n_unsure = _KERNEL.signed_distance(  # type: ignore[union-attr]
            out, unsure, p, self._boundary_segments, self.circles, self._sign_margin_m
        )
        if n_unsure:
            near = unsure.view(bool)
            out[near] = self._signed_distance_geos(p[near])
        return out

    def _signed_distance_geos(self, points_xy: ArrayLike) -> NDArray[np.float64]:
        """`signed_distance_m` in GEOS and numpy."""
        p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        best = np.full(len(p), np.inf)
        if self._union is not None and len(p):
            pts = shapely.points(p)
            d = shapely.distance(self._boundary, pts)
            inside = shapely.intersects_xy(self._union, p[:, 0], p[:, 1])
            best = np.where(inside, -d, d)
        if len(self.circles) and len(p):
            c = self.circles
            d = np.hypot(p[:, None, 0] - c[None, :, 0], p[:, None, 1] - c[None, :, 1])
            best = np.minimum(best, (d - c[None, :, 2]).min(axis=1))
        return best

    # ---------------------------------------------------------------- casting
    def _grids_for(self, reach_m: float) -> tuple[_Grid, _Grid]:
        key = float(reach_m)
        if key not in self._grids:
            self._grids[key] = (
                _build_grid(self._seg_lo, self._seg_hi, key, self.cell_m),
                _build_grid(self._circ_lo, self._circ_hi, key, self.cell_m),
            )
        return self._grids[key]

    def cast(
        self,
        origins: ArrayLike,
        headings: ArrayLike,
        spec: LidarSpec,
        bodies_xy: ArrayLike,
        bodies_r: ArrayLike | float,
        self_index: ArrayLike,
        rng: np.random.Generator | None,
        *,
        maybe_inside: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """Ranges [m] (N, spec.beams) of lidars at `origins` (N, 2) with `headings` (N,) [rad].

        Beam b points at heading + spec.angles()[b]. Bodies are discs (M, 2) of radius
        `bodies_r` (scalar or (M,)); caster n ignores body self_index[n] (-1: none). A beam
        that hits nothing within spec.range_m reads spec.range_m. Gaussian noise of std
        spec.noise_m is added to hits only when `rng` is given, then clipped to [0, range_m].
        `maybe_inside` (N,) bool, when the caller knows it: True for at least every origin
        inside (or on) an obstacle. Only those origins get the exact inside test, so a superset
        changes the work, never the ranges.
        """
        o = np.ascontiguousarray(np.asarray(origins, dtype=float).reshape(-1, 2))
        h = np.ascontiguousarray(np.asarray(headings, dtype=float).reshape(-1))
        n_cast, beams, range_m = len(o), int(spec.beams), float(spec.range_m)
        if len(h) != n_cast:
            raise ValueError(f"headings: expected shape ({n_cast},), got {h.shape}")
        out = np.full(n_cast * beams, range_m)
        if n_cast == 0 or beams == 0:
            return out.reshape(n_cast, beams)
        angles = spec.angles()
        a0 = float(angles[0])
        step = float(angles[1] - angles[0]) if beams > 1 else TWO_PI
        seg_grid, circ_grid = self._grids_for(range_m)
        inside = np.zeros(n_cast, dtype=bool)
        if len(self.segments):
            if maybe_inside is None:
                inside = self.inside(o)
            else:
                # The hint narrows the exact test, it does not replace it: an origin a hair
                # outside a surface, hinted inside, would read edges facing away from it.
                hint = np.asarray(maybe_inside, dtype=bool).reshape(n_cast)
                if hint.any():
                    inside[hint] = self.inside(o[hint])
        bxy = np.ascontiguousarray(np.asarray(bodies_xy, dtype=float).reshape(-1, 2))
        br = np.asarray(bodies_r, dtype=float)
        br = np.full(len(bxy), float(br)) if br.ndim == 0 else br.reshape(len(bxy))
        me = np.asarray(self_index, dtype=np.int64).reshape(-1)
        if len(bxy) and len(me) != n_cast:
            raise ValueError(f"self_index: expected shape ({n_cast},), got {me.shape}")
        cos_h, sin_h = np.cos(h), np.sin(h)
        if self.compiled:
            cos_a, sin_a = beam_unit_rows(spec.beams, spec.fov_rad)
            if not len(bxy):
                me = np.full(n_cast, -1, dtype=np.int64)
            (sgx, sgy), (snx, sny) = seg_grid.origin_xy.tolist(), seg_grid.shape
            (cgx, cgy), (cnx, cny) = circ_grid.origin_xy.tolist(), circ_grid.shape
            _KERNEL.cast(  # type: ignore[union-attr]
                out, o, h, cos_h, sin_h, cos_a, sin_a, inside, self.segments, seg_grid.table,
                self.circles, circ_grid.table, bxy, np.ascontiguousarray(br),
                np.ascontiguousarray(me), n_cast, beams, range_m, a0, step, _U_EPS,
                _BEAM_PAD, self.cell_m, sgx, sgy, snx, sny, seg_grid.table.shape[1], cgx,
                cgy, cnx, cny, circ_grid.table.shape[1],
            )  # fmt: skip
        else:
            self._cast_numpy(
                o, h, cos_h, sin_h, spec, a0, step, seg_grid, circ_grid, inside, bxy, br, me, out
            )
        ranges = out.reshape(n_cast, beams)
        if rng is not None and spec.noise_m > 0.0:
            hit = ranges < range_m
            ranges[hit] += rng.normal(0.0, spec.noise_m, size=int(hit.sum()))
            np.maximum(ranges, 0.0, out=ranges)
            np.minimum(ranges, range_m, out=ranges)
        return ranges

    def _cast_numpy(
        self,
        o: NDArray[np.float64],
        h: NDArray[np.float64],
        cos_h: NDArray[np.float64],
        sin_h: NDArray[np.float64],
        spec: LidarSpec,
        a0: float,
        step: float,
        seg_grid: _Grid,
        circ_grid: _Grid,
        inside: NDArray[np.bool_],
        bxy: NDArray[np.float64],
        br: NDArray[np.float64],
        me: NDArray[np.int64],
        out: NDArray[np.float64],
    ) -> None:
        """The narrow phase in numpy, where the kernel is not built: every hit into `out`."""
        beams, range_m = int(spec.beams), float(spec.range_m)
        unit = spec.unit_vectors()  # cos, sin of the angles, computed once per spec
        ca, sa = unit[:, 0], unit[:, 1]
        ch, sh = cos_h[:, None], sin_h[:, None]
        dir_x = (ch * ca - sh * sa).reshape(-1)  # (N * B,) world-frame beam directions
        dir_y = (sh * ca + ch * sa).reshape(-1)
        if len(self.segments):
            self._cast_segments(o, h, seg_grid, range_m, a0, step, beams, dir_x, dir_y, out, inside)
        # static circles and robot bodies share the disc kernel
        disc_n, disc_c = [], []
        if len(self.circles):
            cand = _grid_candidates(circ_grid, o, self.cell_m)
            c = self.circles[np.maximum(cand, 0)]
            dist = np.hypot(c[..., 0] - o[:, None, 0], c[..., 1] - o[:, None, 1]) - c[..., 2]
            rows, cols = np.nonzero((cand >= 0) & (dist <= range_m))
            disc_n.append(rows)
            disc_c.append(c[rows, cols])
        if len(bxy):
            dist = np.hypot(bxy[None, :, 0] - o[:, None, 0], bxy[None, :, 1] - o[:, None, 1])
            near = (dist - br[None, :] <= range_m) & (np.arange(len(bxy))[None, :] != me[:, None])
            rows, cols = np.nonzero(near)
            disc_n.append(rows)
            disc_c.append(np.column_stack([bxy[cols], br[cols]]))
        if disc_n:
            self._cast_discs(
                np.concatenate(disc_n),
                np.concatenate(disc_c),
                o,
                h,
                a0,
                step,
                beams,
                dir_x,
                dir_y,
                out,
            )

    def _cast_segments(
        self,
        o: NDArray[np.float64],
        h: NDArray[np.float64],
        grid: _Grid,
        range_m: float,
        a0: float,
        step: float,
        beams: int,
        dir_x: NDArray[np.float64],
        dir_y: NDArray[np.float64],
        out: NDArray[np.float64],
        inside: NDArray[np.bool_],
    ) -> None:
        cand = _grid_candidates(grid, o, self.cell_m)  # (N, K)
        seg = self.segments[np.maximum(cand, 0)]  # (N, K, 4)
        wx = seg[..., 0] - o[:, None, 0]  # p0 - origin
        wy = seg[..., 1] - o[:, None, 1]
        ex = seg[..., 2] - seg[..., 0]
        ey = seg[..., 3] - seg[..., 1]
        cwe = wx * ey - wy * ex  # cross(w, e) < 0: the edge faces the origin
        u = np.minimum(np.maximum(-(wx * ex + wy * ey) / (ex * ex + ey * ey), 0.0), 1.0)
        dist = np.hypot(wx + u * ex, wy + u * ey)
        keep = (cand >= 0) & (dist <= range_m)
        # Edges facing away are hidden behind the facing ones, unless the origin is inside.
        keep &= (cwe < 0.0) | inside[:, None]
        rows, cols = np.nonzero(keep)
        if len(rows) == 0:
            return
        pw = np.column_stack([wx[rows, cols], wy[rows, cols], ex[rows, cols], ey[rows, cols]])
        pcwe = cwe[rows, cols]
        phi0 = np.arctan2(pw[:, 1], pw[:, 0])
        phi1 = np.arctan2(pw[:, 1] + pw[:, 3], pw[:, 0] + pw[:, 2])
        delta = np.mod(phi1 - phi0 + math.pi, TWO_PI) - math.pi
        start = np.where(delta >= 0.0, phi0, phi1)
        lo, hi = _beam_intervals(start, np.abs(delta), h[rows], a0, step, beams)
        pair = np.arange(2 * len(rows)) % max(len(rows), 1)  # each interval's pair, twice
        cnt = np.maximum(hi - lo + 1, 0)
        for sl in _chunks(cnt):
            qid, beam = _expand(lo[sl], hi[sl])
            p = pair[sl][qid]
            flat = rows[p] * beams + beam
            dx, dy = dir_x[flat], dir_y[flat]
            g = pw[p]
            # A ray (nearly) parallel to an edge divides by ~0: the inf or NaN it gives fails
            # the hit test below, which is the right answer, so numpy need not warn.
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                denom = dx * g[:, 3] - dy * g[:, 2]  # cross(d, e)
                t = pcwe[p] / denom
                uu = (g[:, 0] * dy - g[:, 1] * dx) / denom  # cross(w, d) / cross(d, e)
                hit = (t >= 0.0) & (uu >= -_U_EPS) & (uu <= 1.0 + _U_EPS)
            np.minimum.at(out, flat[hit], t[hit])

    @staticmethod
    def _cast_discs(
        rows: NDArray[np.int64],
        discs: NDArray[np.float64],
        o: NDArray[np.float64],
        h: NDArray[np.float64],
        a0: float,
        step: float,
        beams: int,
        dir_x: NDArray[np.float64],
        dir_y: NDArray[np.float64],
        out: NDArray[np.float64],
    ) -> None:
        wx = discs[:, 0] - o[rows, 0]
        wy = discs[:, 1] - o[rows, 1]
        r = discs[:, 2]
        d = np.hypot(wx, wy)
        inside = d <= r
        half = np.arcsin(np.minimum(r / np.maximum(d, 1e-300), 1.0))
        start = np.where(inside, h[rows] + a0, np.arctan2(wy, wx) - half)
        width = np.where(inside, TWO_PI, 2.0 * half)
        lo, hi = _beam_intervals(start, width, h[rows], a0, step, beams)
        pair = np.arange(2 * len(rows)) % max(len(rows), 1)  # each interval's pair, twice
        cnear = wx * wx + wy * wy - r * r
        cnt = np.maximum(hi - lo + 1, 0)
        for sl in _chunks(cnt):
            qid, beam = _expand(lo[sl], hi[sl])
            p = pair[sl][qid]
            flat = rows[p] * beams + beam
            tc = wx[p] * dir_x[flat] + wy[p] * dir_y[flat]  # projection of the centre
            disc = tc * tc - cnear[p]
            ok = disc >= 0.0
            sq = np.sqrt(np.where(ok, disc, 0.0))
            t = tc - sq
            t = np.where(t >= 0.0, t, tc + sq)  # origin inside the disc: the exit point
            ok &= t >= 0.0
            np.minimum.at(out, flat[ok], t[ok])
