"""Passable width ahead of the leader from its 2D lidar scan (paper eq. 25-30; DESIGN.md §4).

Pipeline of `measure_passage`, and the decisions it makes:

1. **Hits.** `scan_points` turns ranges into world points. A beam that hits nothing (range
   non-finite, non-positive, or >= range_m - 1e-6) is dropped: it is open space.
2. **Not obstacles.** Hits within `ignore_radius_m` of any `ignore_xy` point are dropped: the
   other robots' known positions, so that the leader never takes its followers for obstacles.
   (A robot right against a wall leaves a hole in that wall; if the hole is wider than d_r' it
   shows up as a false gap. Keep `ignore_radius_m` at about a body radius plus noise.)
3. **Path frame.** Points are expressed in the path frame: origin at the robot, x along
   `heading_rad` (the direction to the next waypoint, not necessarily the robot's heading).
4. **Window.** Only hits with 0 < x < look_ahead_m and |y| < band_m are kept. The default band
   is formation_width_m (D_Fmax): obstacles farther aside than the whole formation do not
   constrain it.
5. **Clusters.** Successive hits (in beam order) closer than gap_m = robot_width_m (d_r') join:
   no robot passes between two hits closer than its theoretical width. The join ignores beams
   in between that were dropped (a no-hit beam between two close hits is a hole no robot fits
   through). On a full-circle lidar the last and first hits are successive too.
6. **Passages.** Clusters are ordered by bearing in the path frame (the mean bearing of their
   points; right to left). Each pair of neighbours is a candidate passage: its width is the
   shortest distance between the two clusters, taken between their polylines (hits joined in
   beam order) rather than between one point of each as eq. 30 does, and its waypoint is the
   midpoint of that shortest segment. A gap whose segment runs within OCCLUDED_GAP_RAD of the
   line of sight to its midpoint is out of sight (no beam looks into it: one surface seen
   end-on, or a near obstacle in front of a far one) and is no candidate.
7. **Bottleneck.** The path line is y = 0, 0 < x < look_ahead_m. The bottleneck is the narrowest
   candidate whose segment crosses the path line and is at least d_r' wide: the path must go
   through it. Otherwise, if a cluster straddles the path line (an obstacle dead ahead), or the
   only gaps the path crosses are narrower than d_r', the chosen passage is the widest candidate
   (the formation detours via its waypoint). Candidates then also include the *side opening*
   beside a dead-ahead cluster that has no neighbour on that side (or one across a gap out
   of sight): the free lateral room between the cluster's outermost point and the band edge
   (a lower bound: we do not look farther aside), kept only if the straight line from the
   robot to its waypoint crosses no cluster and passes no hit farther than d_r' from the
   robot within d_r'/2. If no cluster is on the path line and none straddles it (clusters on
   one side only, or none), the way is open: d_max = inf, waypoint None. A widest candidate
   is a *detour* (`detour`): the leader may keep the opening it took before instead, while
   that one makes the same decision (agents.brain).
8. **Blocked.** Obstacles on the path and no candidate at least d_r' wide: d_max is the widest
   candidate (0.0 when there is none), and the formation must stop. Unless a gap out of
   sight (step 6) is at least d_r' wide: it may be the way, and the scan is undecided
   (step 10) instead, with far_end None.
9. **Scattered (eq. 32-33).** At least two clusters, every cluster's extent <= d_r', and each
   cluster's gap to its nearest other cluster < D_Fmax (eq. 32's D_i, measured as nearest
   neighbour so that posts at different ranges are not paired across the field), the way not
   open and not blocked.
10. **Undecided.** A small cluster whose obstacle reaches past range_m - d_r' may be a post or
   the near end of a wall coming into view (both look alike there): it is left out of step 9.
   If the clusters left could be a field (all small, or none) and such unknown ones
   constrain the path, the scan decides nothing (`undecided`; far_end is then the farthest
   unknown point): the strategy holds its mode until they are d_r' closer. So does a scan
   whose only way may be a gap out of sight (step 8).
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import LineString

from swarm.kinematics import Pose2D, pairwise_distances, robot_to_world, world_to_robot
from swarm.params import LidarSpec, beam_unit_rows

try:  # the scan's front compiled (swarm/_perception_kernel.c), when the install could build it
    from swarm import _perception_kernel as _KERNEL  # noqa: N812 (a module held as a constant)
except ImportError:  # no C compiler at install time: numpy, the same report
    _KERNEL = None

NO_HIT_EPS_M = 1e-6  # [m] a range within this of range_m counts as "hit nothing"
EXTENT_DIRECT_MAX = 48  # up to this many points, all pairs are cheaper than a convex hull
OPEN_SIDE = -1  # cluster index of the open side of a side opening (Passage.clusters)
OCCLUDED_GAP_RAD = math.radians(15.0)  # a gap this close to the line of sight is out of sight
NOISE_SIGMAS = 3.0  # a hit is known to this many sigmas of the lidar's Gaussian noise


def _frozen(a: ArrayLike) -> NDArray[np.float64]:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


def _read_only(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """`a` itself made read-only: for an array no one else holds (`_frozen` copies)."""
    a.setflags(write=False)
    return a


def _mean_rows(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """`a.mean(axis=0)` bit for bit (the same sum, divided by the same count), without the
    Python layers of ndarray.mean: the leader takes one or two of these per cluster."""
    return np.add.reduce(a, axis=0) / len(a)


@dataclass(frozen=True, eq=False)
class Cluster:
    """One obstacle seen by the lidar: hit points (k, 2) [m] in the world frame, beam order.

    `whole`: every hit of the obstacle when `points` is only its part inside a window (its
    extent is the whole obstacle's); None when `points` is all of it."""

    points: NDArray[np.float64]
    centroid: NDArray[np.float64]  # (2,) [m]
    whole: NDArray[np.float64] | None = None

    @functools.cached_property
    def extent_m(self) -> float:
        """Largest distance between two of the obstacle's points [m]; computed when first
        asked: most clusters (walls) are judged without it."""
        return _extent(self.points if self.whole is None else self.whole)

    def extent_at_most(self, limit_m: float) -> bool:
        """`extent_m <= limit_m`, without the hull when the first and the last point already
        lie farther apart (a wall's two ends, in beam order). The margin keeps the answer
        the hull's where the two distances round differently."""
        pts = self.points if self.whole is None else self.whole
        if len(pts) >= 2 and math.dist(pts[0], pts[-1]) > limit_m * (1 + 1e-12) + 1e-12:
            return False
        return self.extent_m <= limit_m

    @classmethod
    def of(cls, points: ArrayLike) -> Cluster:
        """Cluster of `points` with its extent and centroid.

        >>> Cluster.of([[0, 0], [3, 4], [0, 4]]).extent_m
        5.0
        """
        p = _frozen(np.reshape(points, (-1, 2)))
        return cls(points=p, centroid=_frozen(p.mean(axis=0)))


@dataclass(frozen=True, eq=False)
class Passage:
    """A gap between two clusters (eq. 30): width [m], shortest segment a-b, its midpoint."""

    width_m: float
    a: NDArray[np.float64]  # (2,) world [m], end on clusters[0]
    b: NDArray[np.float64]  # (2,) world [m], end on clusters[1] (band edge for OPEN_SIDE)
    waypoint: NDArray[np.float64]  # (2,) world [m], midpoint of a-b
    clusters: tuple[int, int]  # indices into PassageReport.clusters; OPEN_SIDE for an opening


@dataclass(frozen=True, eq=False)
class PassageReport:
    """What the leader sees ahead: the bottleneck and the obstacle clusters (eq. 25-33)."""

    d_max: float  # width of the bottleneck the path must pass [m]; inf when the way is open
    waypoint: NDArray[np.float64] | None  # bottleneck midpoint (world), None when open
    passage: Passage | None  # the bottleneck
    passages: tuple[Passage, ...]  # all candidate passages considered
    clusters: tuple[Cluster, ...]  # obstacle clusters in the look-ahead window, by bearing
    scattered: bool  # eq. 32-33
    blocked: bool  # obstacles ahead and no passage at least d_r' wide
    far_end: NDArray[np.float64] | None = None  # farthest constraining obstacle point of a
    # scattered field (world), where its zone ends; of the unknown ones when undecided; None
    # otherwise
    undecided: bool = False  # whether a field hinges on small hits at the range's fringe
    detour: bool = False  # the bottleneck is the widest candidate (step 7), not a gap the
    # path crosses: another candidate in sight may be taken instead (agents.brain)

    @property
    def open(self) -> bool:
        """True when nothing ahead constrains the path (d_max = inf)."""
        return math.isinf(self.d_max) and not self.blocked


def scan_points(
    pose: Pose2D, ranges: ArrayLike, spec: LidarSpec
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """World hit points (k, 2) [m] and their beam indices (k,) from a scan (eq. 1, 25-27).

    Beams that hit nothing (non-finite, <= 0, or >= range_m - 1e-6) are dropped.

    >>> spec = LidarSpec(beams=4, range_m=8.0)
    >>> pts, idx = scan_points(Pose2D(1.0, 0.0, 0.0), [8.0, 8.0, 2.0, math.inf], spec)
    >>> pts.round(9).tolist(), idx.tolist()
    ([[3.0, 0.0]], [2])
    """
    r = np.asarray(ranges, dtype=float).reshape(-1)
    if r.shape[0] != spec.beams:
        raise ValueError(f"scan: expected {spec.beams} ranges (LidarSpec.beams), got {r.shape[0]}")
    with np.errstate(invalid="ignore"):
        hit = np.isfinite(r) & (r > 0.0) & (r < spec.range_m - NO_HIT_EPS_M)
    idx = np.flatnonzero(hit)
    local = r[idx, None] * spec.unit_vectors()[idx]
    return robot_to_world(pose, local).reshape(-1, 2), idx.astype(np.int64)


def cluster_hits(
    points: ArrayLike,
    beam_index: ArrayLike,
    gap_m: float,
    beams: int,
    full_circle: bool,
) -> list[Cluster]:
    """Consecutive-beam clustering (eq. 28-29): successive hits closer than gap_m [m] join.

    Hits are taken in beam order (beam_index modulo `beams`); on a full circle the last and
    the first hit are successive as well (wrap-around merge).

    >>> pts = [[1, 0], [1, 0.1], [1, 3], [1, -0.05]]
    >>> [len(c.points) for c in cluster_hits(pts, [0, 1, 5, 9], 0.5, 10, True)]
    [3, 1]
    >>> [len(c.points) for c in cluster_hits(pts, [0, 1, 5, 9], 0.5, 10, False)]
    [2, 1, 1]
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    bi = np.asarray(beam_index, dtype=np.int64).reshape(-1)
    if len(bi) != len(p):
        raise ValueError(f"cluster_hits: {len(p)} points but {len(bi)} beam indices")
    return [Cluster.of(p[g]) for g in _groups(p, bi, gap_m, beams, full_circle)]


def _groups(
    p: NDArray[np.float64], bi: NDArray[np.int64], gap_m: float, beams: int, full_circle: bool
) -> list[NDArray[np.int64]]:
    """Row indices of `p` per cluster, each in beam order (see `cluster_hits`)."""
    if len(p) == 0:
        return []
    order = np.argsort(np.mod(bi, beams), kind="stable")
    q = p[order]
    step = np.hypot(*np.diff(q, axis=0).T)
    groups = np.split(np.arange(len(q)), np.flatnonzero(step >= gap_m) + 1)
    if full_circle and len(groups) > 1 and math.dist(q[-1], q[0]) < gap_m:
        groups = [np.concatenate([groups[-1], groups[0]]), *groups[1:-1]]
    return [order[g] for g in groups]


def _extent(points: NDArray[np.float64], compiled: bool = True) -> float:
    """Largest distance between two points [m], over their convex hull (few vertices); the
    pairs' distances in C where the install built swarm/_perception_kernel.c and `compiled`."""
    if len(points) < 2:
        return 0.0
    if len(points) > EXTENT_DIRECT_MAX:
        points = shapely.get_coordinates(shapely.convex_hull(shapely.multipoints(points)))
        if len(points) < 2:
            return 0.0
    if compiled and _KERNEL is not None:
        return _KERNEL.extent(np.ascontiguousarray(points, dtype=float))
    return float(pairwise_distances(points, points).max())


@functools.lru_cache(maxsize=8)
def _path_line(look_ahead_m: float) -> LineString:
    return LineString([(0.0, 0.0), (look_ahead_m, 0.0)])


def _geometry(local: NDArray[np.float64]) -> shapely.Geometry:
    return shapely.points(local[0]) if len(local) == 1 else shapely.linestrings(local)


def _crossing_x(a: NDArray[np.float64], b: NDArray[np.float64]) -> float | None:
    """x where segment a-b (path frame) crosses y = 0, or None if it does not."""
    if a[1] * b[1] > 0 or a[1] == b[1]:
        return None
    return float(a[0] + (b[0] - a[0]) * a[1] / (a[1] - b[1]))


_Front = tuple[
    NDArray[np.float64],  # the ranges, as float64
    NDArray[np.float64],  # (k, 2) world hit points, robots' hits left out
    NDArray[np.int64],  # (k,) their beams
    NDArray[np.int64],  # beams that hit known robots: what is behind them is unseen
    NDArray[np.float64],  # (k, 2) the points in the path frame
    NDArray[np.bool_],  # (k,) whether each lies in the look-ahead window
    list[NDArray[np.int64]],  # rows of each cluster (eq. 28-29), in beam order
]


def _scan_front(
    pose: Pose2D,
    ranges: ArrayLike,
    spec: LidarSpec,
    heading_rad: float,
    look_ahead_m: float,
    band: float,
    others: NDArray[np.float64],
    ignore_radius_m: float,
    gap_m: float,
    full_circle: bool,
    compiled: bool,
) -> _Front:
    """What `measure_passage` starts from: in one call of swarm/_perception_kernel.c where it
    was built and `compiled`, else in numpy; the same arrays bit for bit."""
    if not (compiled and _KERNEL is not None):
        pts, idx = scan_points(pose, ranges, spec)
        hidden = np.empty(0, dtype=int)
        if len(pts) and len(others):
            far = (pairwise_distances(pts, others) > ignore_radius_m).all(axis=1)
            hidden = idx[~far]
            pts, idx = pts[far], idx[far]
        frame = Pose2D(pose.x, pose.y, heading_rad)
        local = world_to_robot(frame, pts).reshape(-1, 2)
        inside = (local[:, 0] > 0) & (local[:, 0] < look_ahead_m) & (np.abs(local[:, 1]) < band)
        groups = _groups(pts, idx, gap_m, spec.beams, full_circle)
        return np.asarray(ranges, dtype=float), pts, idx, hidden, local, inside, groups
    r = np.ascontiguousarray(np.asarray(ranges, dtype=float).reshape(-1))
    if r.shape[0] != spec.beams:
        raise ValueError(f"scan: expected {spec.beams} ranges (LidarSpec.beams), got {r.shape[0]}")
    unit_x, unit_y = beam_unit_rows(spec.beams, spec.fov_rad)
    n = spec.beams
    pts, local = np.empty((n, 2)), np.empty((n, 2))
    idx, hidden, cuts = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64)
    inside = np.empty(n, dtype=bool)
    k, n_hidden, n_cuts = _KERNEL.scan_front(
        r, unit_x, unit_y, np.ascontiguousarray(others), spec.range_m - NO_HIT_EPS_M,
        pose.x, pose.y, math.cos(pose.theta), math.sin(pose.theta), ignore_radius_m,
        math.cos(heading_rad), math.sin(heading_rad), look_ahead_m, band, gap_m,
        pts, idx, hidden, local, inside, cuts,
    )  # fmt: skip
    pts, idx, local, inside = pts[:k], idx[:k], local[:k], inside[:k]
    groups: list[NDArray[np.int64]] = []
    if k:  # a scan's hits come in beam order: its clusters are runs between the cuts
        rows = np.arange(k)
        bounds = [0, *cuts[:n_cuts].tolist(), k]
        groups = [rows[a:b] for a, b in itertools.pairwise(bounds)]
        if full_circle and len(groups) > 1 and math.dist(pts[-1], pts[0]) < gap_m:
            groups = [np.concatenate([groups[-1], groups[0]]), *groups[1:-1]]
    return r, pts, idx, hidden[:n_hidden], local, inside, groups


def measure_passage(
    pose: Pose2D,
    ranges: ArrayLike,
    spec: LidarSpec,
    *,
    heading_rad: float,
    look_ahead_m: float,
    robot_width_m: float,
    formation_width_m: float,
    band_m: float | None = None,
    ignore_xy: ArrayLike | None = None,
    ignore_radius_m: float = 0.0,
    compiled: bool = True,
) -> PassageReport:
    """The bottleneck the path along `heading_rad` must pass, and the clusters ahead (eq. 25-33).

    robot_width_m is d_r' and formation_width_m is D_Fmax; see the module docstring for the
    rules. `compiled`: the scan's front (hits, robots set aside, window, cluster breaks) in C
    where the install built swarm/_perception_kernel.c, else numpy: the same report either way.
    Two walls 3 m apart along the heading:

    >>> spec = LidarSpec(beams=360, range_m=8.0)
    >>> ang = spec.angles()
    >>> with np.errstate(divide="ignore"):
    ...     r = np.where(np.abs(np.sin(ang)) > 1e-9, 1.5 / np.abs(np.sin(ang)), np.inf)
    >>> rep = measure_passage(Pose2D(0, 0, 0), np.minimum(r, 8.0), spec, heading_rad=0.0,
    ...                       look_ahead_m=6.0, robot_width_m=1.0, formation_width_m=4.7)
    >>> round(rep.d_max, 2), round(float(rep.waypoint[1]), 2), rep.blocked
    (3.0, 0.0, False)
    """
    band = formation_width_m if band_m is None else band_m
    full_circle = spec.fov_rad >= 2 * math.pi - 1e-9
    others = np.zeros((0, 2))
    if ignore_xy is not None and ignore_radius_m > 0:
        others = np.asarray(ignore_xy, dtype=float).reshape(-1, 2)
    r, pts, idx, hidden, local, inside, groups = _scan_front(
        pose, ranges, spec, heading_rad, look_ahead_m, band, others, ignore_radius_m,
        robot_width_m, full_circle, compiled,
    )  # fmt: skip
    # Cluster the whole scan, then keep each obstacle's part in the window: an obstacle's size
    # is its whole size (a long wall whose end pokes into the window is not a small post).
    raw: list[tuple[Cluster, NDArray[np.float64], NDArray[np.int64]]] = []
    fringe_m = spec.range_m - robot_width_m
    at_fringe: list[bool] = []  # per raw cluster: its obstacle reaches past fringe_m
    for g in groups:
        mask = inside[g]
        if not mask.any():
            continue
        beams = idx[g]
        reaches = float(r[beams].max()) > fringe_m
        if mask.all():  # the whole obstacle in the window: one run, no breaks to look for
            whole, bounds = None, [0, len(mask)]
        else:
            whole = _read_only(pts[g])
            edges = np.flatnonzero(mask[1:] != mask[:-1]) + 1
            bounds = [0, *edges.tolist(), len(mask)]
        for lo, hi in itertools.pairwise(bounds):
            if mask[lo]:  # a run of the obstacle's points inside the window
                rows = g[lo:hi]
                part = _read_only(pts[rows])  # indexing copied it: its own array already
                cluster = Cluster(part, _read_only(_mean_rows(part)), whole)
                raw.append((cluster, local[rows], beams))
                at_fringe.append(reaches)

    # Order by bearing in the path frame (x > 0 in the window: bearings in (-pi/2, pi/2)).
    bearing = [float(_mean_rows(np.arctan2(q[:, 1], q[:, 0]))) for _, q, _ in raw]
    order = sorted(range(len(bearing)), key=bearing.__getitem__)  # stable, as argsort's
    clusters = tuple(raw[i][0] for i in order)
    locals_ = [raw[i][1] for i in order]
    cluster_beams = [raw[i][2] for i in order]
    fringe = [at_fringe[i] for i in order]
    geoms = [_geometry(q) for q in locals_]
    c, s = math.cos(heading_rad), math.sin(heading_rad)

    def world(p: ArrayLike) -> NDArray[np.float64]:
        x, y = float(p[0]), float(p[1])
        return _frozen([pose.x + x * c - y * s, pose.y + x * s + y * c])

    def passage(a: ArrayLike, b: ArrayLike, ij: tuple[int, int]) -> Passage:
        (ax, ay), (bx, by) = (float(a[0]), float(a[1])), (float(b[0]), float(b[1]))
        mid = ((ax + bx) / 2, (ay + by) / 2)  # in floats, as numpy's (a + b) / 2
        return Passage(math.dist((ax, ay), (bx, by)), world(a), world(b), world(mid), ij)

    neighbours: list[Passage] = []
    crossing: list[Passage] = []
    occluded_gap: set[int] = set()  # i: the gap between clusters i and i + 1 lies out of sight
    shapes = np.array(geoms, dtype=object)
    if len(geoms) > 1:  # every neighbour pair's shortest segment in one call
        ends = shapely.get_coordinates(shapely.shortest_line(shapes[:-1], shapes[1:]))
        for i, (a_l, b_l) in enumerate(ends.reshape(-1, 2, 2)):
            p = passage(a_l, b_l, (i, i + 1))
            neighbours.append(p)
            if _along_sight(a_l, b_l):
                occluded_gap.add(i)
                continue
            x = _crossing_x(a_l, b_l)
            if x is not None and 0 < x < look_ahead_m:
                crossing.append(p)

    path_line = _path_line(float(look_ahead_m))
    straddling = np.flatnonzero(shapely.intersects(shapes, path_line)).tolist()
    passable = [p for p in crossing if p.width_m >= robot_width_m]
    on_path = bool(crossing or straddling)

    candidates = [p for i, p in enumerate(neighbours) if i not in occluded_gap]
    bottleneck: Passage | None = None
    detour = False
    if passable:
        bottleneck = min(passable, key=lambda p: p.width_m)
    elif on_path:
        candidates += _side_openings(
            locals_, geoms, straddling, band, robot_width_m, passage, local, occluded_gap
        )
        if candidates:
            bottleneck = max(candidates, key=lambda p: p.width_m)
            detour = True
    # A gap seen end-on (out of sight) wide enough for a robot may be the way through: with
    # no other way, the scan decides nothing (the strategy holds its mode, and the leader goes
    # on until it sees the gap) instead of stopping for good where it cannot see it.
    a_way = any(p.width_m >= robot_width_m for p in candidates)
    unseen_way = not a_way and any(neighbours[i].width_m >= robot_width_m for i in occluded_gap)
    blocked = on_path and not a_way and not unseen_way

    if not on_path:
        d_max, waypoint, bottleneck = math.inf, None, None
    elif blocked or bottleneck is None:
        d_max, waypoint = (0.0 if bottleneck is None else bottleneck.width_m), None
    else:
        d_max, waypoint = bottleneck.width_m, bottleneck.waypoint

    # Eq. 32-33 judge the obstacles that constrain the formation: those on either side of a
    # gap narrower than D_Fmax, and any dead ahead. A long wall beside the path whose gap to
    # the field is wider than the formation does not make a post field "not scattered".
    constraining = sorted(
        {i for p in neighbours if p.width_m < formation_width_m for i in p.clusters}
        | set(straddling)
    )
    # A cluster next to a robot may be a fragment of something larger hidden behind it: its
    # size is unknown, so it never counts as a small obstacle.
    occluded = [False] * len(cluster_beams)
    if len(hidden):
        hidden_near = np.zeros(spec.beams, dtype=bool)
        hidden_near[np.mod(hidden[:, None] + np.array([-1, 0, 1]), spec.beams)] = True
        occluded = [bool(hidden_near[b].any()) for b in cluster_beams]
    # A small obstacle reaching into the range's last d_r' may be a post, or the near end of
    # a wall coming into view: its size is not known yet. Eq. 32-33 judge the others; if
    # those could be a field (or there are none) and the unknown ones could tip it, the scan
    # decides nothing (the strategy holds its mode), d_r' closer it will.
    field_like = (
        on_path
        and not blocked
        and all(not occluded[i] and clusters[i].extent_at_most(robot_width_m) for i in constraining)
    )  # (an extent only when asked: the first large obstacle settles it)
    unknown = [i for i in constraining if fringe[i]] if field_like else []
    known = [i for i in constraining if not fringe[i]] if field_like else []
    scattered = len(known) >= 2 and bool(
        np.all(_nearest_gaps([geoms[i] for i in known]) < formation_width_m)
    )
    undecided = (not scattered and bool(unknown)) or (on_path and unseen_way)
    far_end = None
    if scattered or (undecided and unknown):
        # The field ends at its farthest constraining obstacle: the zone the formation is in
        # (undecided: the farthest of the unknown ones, as far as the way may be narrow).
        far = np.concatenate([locals_[i] for i in (known if scattered else unknown)])
        far_end = world(far[int(np.argmax(far[:, 0]))])
    return PassageReport(
        d_max=d_max,
        waypoint=waypoint,
        passage=bottleneck,
        passages=tuple(candidates),
        clusters=clusters,
        scattered=scattered,
        blocked=blocked,
        far_end=far_end,
        undecided=undecided,
        detour=detour and not blocked and bottleneck is not None,
    )


def _multipoint(points: NDArray[np.float64]) -> shapely.Geometry:
    return shapely.MultiPoint(points) if len(points) else shapely.GeometryCollection()


def _nearest_gaps(geoms: list[shapely.Geometry]) -> NDArray[np.float64]:
    """Distance [m] from each cluster to its nearest other cluster (eq. 32's D_i)."""
    g = np.asarray(geoms, dtype=object)
    d = shapely.distance(g[:, None], g[None, :]).astype(float)
    np.fill_diagonal(d, np.inf)
    return d.min(axis=1)


def _along_sight(a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
    """Whether the gap a-b (path frame, robot at the origin) runs within OCCLUDED_GAP_RAD of the
    line of sight to its midpoint: no beam looks into it, so it is no passage this scan can
    show. One surface seen nearly end-on breaks into such gaps, and so does a near obstacle
    in front of a far one (the room beside the near one is its side opening)."""
    sx, sy = float(b[0] - a[0]), float(b[1] - a[1])
    mx, my = float(a[0] + b[0]) / 2, float(a[1] + b[1]) / 2
    ls, lm = math.hypot(sx, sy), math.hypot(mx, my)
    if ls < 1e-9 or lm < 1e-9:
        return False
    return abs(sx * my - sy * mx) / (ls * lm) < math.sin(OCCLUDED_GAP_RAD)


def _side_openings(
    locals_: list[NDArray[np.float64]],
    geoms: list[shapely.Geometry],
    straddling: list[int],
    band: float,
    robot_width_m: float,
    passage: Callable[[ArrayLike, ArrayLike, tuple[int, int]], Passage],
    all_hits: NDArray[np.float64],
    occluded_gap: set[int],
) -> list[Passage]:
    """Openings beside the outermost dead-ahead clusters, bounded by the band edge; only those
    in sight: no hit of the whole scan (inside the window or not) near the way there. A
    neighbour across a gap out of sight (`_along_sight`) does not close that side."""
    out: list[Passage] = []
    if not straddling:
        return out
    n = len(geoms)
    # Hits this close to the robot are its local avoidance's: any line from it passes near
    # them (a dead body just ahead, a wall beside it), and only crossing one closes the way.
    away = all_hits[np.hypot(all_hits[:, 0], all_hits[:, 1]) > robot_width_m]
    for i, side in ((straddling[0], -1.0), (straddling[-1], 1.0)):
        if (side < 0 and i != 0 and i - 1 not in occluded_gap) or (
            side > 0 and i != n - 1 and i not in occluded_gap
        ):
            continue  # a neighbour on that side: the neighbour passage covers it
        q = locals_[i]
        k = int(np.argmin(q[:, 1])) if side < 0 else int(np.argmax(q[:, 1]))
        a = q[k]
        b = np.array([a[0], side * band])
        if abs(b[1] - a[1]) < robot_width_m:
            continue
        sight = LineString([(0.0, 0.0), tuple((a + b) / 2)])
        if any(g.intersects(sight) for g in geoms) or sight.distance(_multipoint(away)) < (
            robot_width_m / 2
        ):
            continue
        out.append(passage(a, b, (i, OPEN_SIDE)))
    return out
