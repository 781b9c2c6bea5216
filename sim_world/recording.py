"""The run's rerun recording (`run.rrd`): what the world sees, tick by tick, for the viewer.

Only the world process imports rerun, and only through this module: rerun-sdk is the optional
`viz` extra, and `open_recording` returns None (after saying so once) when it is missing.

Entities (see `ENTITIES`), all 2D positions in metres:

- `world/obstacles/*`, `world/goal`, `world/route`: static, logged once.
- `world/robots` (points with labels, one instance per robot), `world/robots/heading`
  (arrows): every tick.
- `world/trails/<nrid>`: every `trail_every` ticks, the segment driven since the previous one
  (a bounded log per step); the default blueprint shows each trail entity over the whole time
  range up to the cursor, so the viewer draws the whole path without ever re-logging it.
- `world/lidar/<nrid>`: the formation leader's lidar hits (every robot's with `all_scans`),
  every `scan_every` ticks.
- `world/targets`: each follower's slot (virtual-follower target, eq. 13) from ground truth,
  `world/targets/links`: a line from each follower to its slot.
- `world/passage/waypoint` and `world/passage/d_max`: the passage the leader measured. The
  formation state carries the waypoint and D_max only, not the two end points, so the segment
  drawn is D_max long, centred on the waypoint and perpendicular to the leader's heading when
  the waypoint was published; it is an illustration of the measured width, not the measured
  segment itself.
- `plots/error/<nrid>`, `plots/rho`, `plots/sigma`: scalar time series (ρ only while finite).
- `log`: σ/mode decisions, leader changes, faults, collisions and other events.

Timelines: `tick` (sequence) and `sim_time` (seconds); rerun's own `log_time` is off.

Cost: per-tick values are buffered and sent as columns (`send_columns`) every `SEND_EVERY`
ticks (every `SEND_LIVE_EVERY` with a live viewer), styles are logged only when they change,
and the file is written in large batches. `close` sends what is buffered, flushes and closes
the file. The world does not run this class itself: `sim_world.recording_worker` runs it in a
helper process fed one frame per tick, off the world's critical path, and the recording is
closed properly even when the world is killed. `benchmarks/bench_recording.py` measures the
cost per tick.

Rerun's 2D view has y pointing down. A static `Transform3D(scale=[1, -1, 1])` on `world` flips
everything below it, so the map appears the right way up (y up) while the logged values stay
true world coordinates (what `rerun.chunk` reads back is the world frame).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np

from sim_world.physics import WorldSim
from sim_world.report import slot_targets
from sim_world.scenario import Scenario
from swarm.messages import EventMsg, FormationMsg

log = logging.getLogger("swarm.recording")

APP_ID = "swarm"
RRD_NAME = "run.rrd"
BATCH_S = 2.0  # [s] wall clock: the file is written at least this often (a chunk costs ~3 KB)
BATCH_LIVE_S = 0.2  # [s] ... and this often while a live viewer watches
BATCH_BYTES = 8 << 20  # ... or when this much is pending
TRAIL_EVERY = 5  # [ticks] one trail segment per this many ticks
SCAN_EVERY = 1  # [ticks] lidar hits logged every this many ticks
SEND_LIVE_EVERY = 5  # [ticks] ... and this often while a live viewer watches
PASSAGE_STEP_M = 0.05  # [m] the passage is re-logged when it moves or widens by this much
SEND_EVERY = 50  # [ticks] per-tick values are buffered and sent as columns this often
SIGMA_NAMES = {-1: "blocked", 0: "keep", 1: "isomorphic", 2: "heterogeneous", 3: "scatter"}
PALETTE = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
]
DEAD_RGB = (90, 90, 90)
OBSTACLE_RGB = (160, 160, 170)


def robot_color(i: int) -> tuple[int, int, int]:
    """Colour of the i-th robot of the scenario (same palette in the viewer and the plots)."""
    return PALETTE[i % len(PALETTE)]


def scanned_robots(
    nrids: Sequence[int], leader: int | None, live: set[int], all_scans: bool
) -> set[int]:
    """The robots whose lidar hits the recording shows: the formation leader's, or every live
    robot's with `all_scans`."""
    if all_scans:
        return {n for n in nrids if n in live}
    return {leader} if leader in nrids else set()


def rerun_available() -> bool:
    """True when rerun-sdk can be imported (the `viz` extra is installed)."""
    try:
        import rerun  # noqa: F401
    except ImportError:
        return False
    return True


def open_recording(
    scenario: Scenario,
    out_dir: Path,
    *,
    all_scans: bool = False,
    viewer_url: str | None = None,
) -> RunRecording | None:
    """The run's recording in `out_dir/run.rrd`, or None when rerun is missing or fails."""
    if not rerun_available():
        log.warning("rerun-sdk is not installed: recording is off (pip install .[viz])")
        return None
    try:
        return RunRecording(scenario, out_dir, all_scans=all_scans, viewer_url=viewer_url)
    except Exception:
        log.exception("could not open the recording: recording is off")
        return None


class RunRecording:
    """Logs one run into a rerun recording; `tick` per world step, `close` on every exit path."""

    def __init__(
        self,
        scenario: Scenario,
        out_dir: Path,
        *,
        all_scans: bool = False,
        viewer_url: str | None = None,
        trail_every: int = TRAIL_EVERY,
        scan_every: int = SCAN_EVERY,
        send_every: int = SEND_EVERY,
    ) -> None:
        import rerun as rr

        self._rr = rr
        self.scenario = scenario
        self.path = Path(out_dir) / RRD_NAME
        self.all_scans = all_scans
        self.trail_every = max(1, int(trail_every))
        self.scan_every = max(1, int(scan_every))
        self.nrids = list(scenario.mission.nrids)
        self.index = {n: i for i, n in enumerate(self.nrids)}
        self.angles = scenario.mission.robot.lidar.angles()
        self.range_m = scenario.mission.robot.lidar.range_m
        self.radius_m = scenario.mission.robot.body_radius_m
        self._colors = np.array([robot_color(i) for i in range(len(self.nrids))], dtype=np.uint8)
        self._trail_last: np.ndarray | None = None
        self._scanned: set[int] = set()
        self._event_cursor = 0
        self._last_mode: tuple | None = None
        self._last_leader: tuple[int, int] | None = None
        self._last_passage: tuple | None = None
        self._closed = False
        self._failed = False
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        self._style: dict[str, object] = {}
        self.send_every = max(1, int(SEND_LIVE_EVERY if viewer_url else send_every))
        # few large chunks: a smaller file and a cheaper flush than the default 8 ms batches
        batcher = rr.ChunkBatcherConfig(
            flush_tick=timedelta(seconds=BATCH_LIVE_S if viewer_url else BATCH_S),
            flush_num_bytes=BATCH_BYTES,
        )
        self.rec = rr.RecordingStream(APP_ID, batcher_config=batcher)
        sinks: list[Any] = [rr.FileSink(str(self.path))]
        if viewer_url:
            sinks.append(rr.GrpcSink(viewer_url))
        self.rec.set_sinks(*sinks, default_blueprint=self.blueprint())
        self._cols = _Columns(rr, self.rec)
        self.rec.set_log_time_enabled(False)  # the tick and sim_time timelines are the clocks
        self.rec.send_recording_name(scenario.name)
        self._log_static()

    # -- layout --------------------------------------------------------------------------------
    def blueprint(self) -> Any:
        """Default layout: the 2D world on the left; time series over the text log on the right."""
        rrb = self._rr.blueprint
        whole = [
            rrb.VisibleTimeRange(
                timeline,
                start=rrb.TimeRangeBoundary.infinite(),
                end=rrb.TimeRangeBoundary.cursor_relative(),
            )
            for timeline in ("tick", "sim_time")
        ]
        trails = {f"world/trails/{n}": rrb.VisibleTimeRanges(whole) for n in self.nrids}
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial2DView(origin="/", contents="world/**", name="world", overrides=trails),
                rrb.Vertical(
                    rrb.TimeSeriesView(origin="plots/error", name="formation error [m]"),
                    rrb.TimeSeriesView(
                        origin="plots", contents=["plots/rho", "plots/sigma"], name="ρ and σ"
                    ),
                    rrb.TextLogView(origin="log", name="decisions and faults"),
                    row_shares=[2, 1, 2],
                ),
                column_shares=[3, 2],
            ),
            collapse_panels=True,
        )

    def _log_static(self) -> None:
        rr, rec, sc = self._rr, self.rec, self.scenario
        rec.log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        outlines = [np.asarray(p.exterior.coords, dtype=np.float32) for p in sc.polygons]
        if outlines:
            rec.log(
                "world/obstacles/polygons",
                rr.LineStrips2D(outlines, colors=OBSTACLE_RGB, radii=0.05, draw_order=1.0),
                static=True,
            )
        if sc.circles:
            c = np.asarray(sc.circles, dtype=np.float32)
            rec.log(
                "world/obstacles/circles",
                rr.Points2D(c[:, :2], radii=c[:, 2], colors=OBSTACLE_RGB, draw_order=1.0),
                static=True,
            )
        gx, gy = sc.mission.goal
        rec.log(
            "world/goal",
            rr.Points2D(
                [[gx, gy]],
                radii=max(sc.mission.goal_tolerance_m, 0.15),
                colors=(0, 170, 0),
                labels=["goal"],
                draw_order=2.0,
            ),
            static=True,
        )
        for n, i in self.index.items():
            rec.log(
                f"plots/error/{n}",
                rr.SeriesLines(colors=self._colors[i], names=f"robot {n}"),
                static=True,
            )
        rec.log("plots/sigma", rr.SeriesLines(colors=(60, 60, 60), names="σ"), static=True)
        rec.log("plots/rho", rr.SeriesLines(colors=(255, 200, 0), names="ρ"), static=True)
        # styles that never change, logged once; the per-tick logs carry only the values
        rec.log(
            "world/robots",
            rr.Points2D.from_fields(radii=self.radius_m, show_labels=True, draw_order=10.0),
            static=True,
        )
        rec.log(
            "world/robots/heading",
            rr.Arrows2D.from_fields(radii=0.03, draw_order=11.0),
            static=True,
        )
        rec.log("world/targets", rr.Points2D.from_fields(radii=0.08, draw_order=8.0), static=True)
        rec.log(
            "world/targets/links",
            rr.LineStrips2D.from_fields(radii=0.015, draw_order=7.0),
            static=True,
        )
        for n, i in self.index.items():
            rec.log(
                f"world/trails/{n}",
                rr.LineStrips2D.from_fields(colors=self._colors[i], radii=0.025, draw_order=5.0),
                static=True,
            )
            rec.log(
                f"world/lidar/{n}",
                rr.Points2D.from_fields(radii=0.04, colors=(230, 40, 40), draw_order=4.0),
                static=True,
            )
        starts = sc.mission.starts
        lead = starts[0] if starts else None
        route = list(sc.mission.route)
        if lead is not None:
            strip = [[lead.x, lead.y], *route, [gx, gy]]
            rec.log(
                "world/route",
                rr.LineStrips2D([strip], colors=(0, 170, 0, 90), radii=0.02, draw_order=1.5),
                static=True,
            )

    # -- per tick ------------------------------------------------------------------------------
    def tick(
        self,
        sim: WorldSim,
        formation: FormationMsg | None,
        live: set[int],
        scans: np.ndarray,
        events: Sequence[EventMsg] = (),
    ) -> None:
        """Log one world step (after `sim.step()`); `events` is the world's whole event list.

        A failure here is logged once and turns the recording off: it never stops the run.
        """
        if self._closed or self._failed:
            return
        try:
            self._tick(sim, formation, live, scans, events)
        except Exception:
            self._failed = True
            log.exception("recording failed at tick %d: recording is off", sim.tick)

    def _tick(
        self,
        sim: WorldSim,
        formation: FormationMsg | None,
        live: set[int],
        scans: np.ndarray,
        events: Sequence[EventMsg],
    ) -> None:
        rr, rec = self._rr, self.rec
        rec.set_time("tick", sequence=int(sim.tick))
        rec.set_time("sim_time", duration=float(sim.t))
        poses = sim.poses
        leader = formation.leader if formation is not None else None
        alive = tuple(bool(a) for a in sim.alive)
        if self._changed("robots", (leader, alive)):
            labels = [f"{n} L" if n == leader else str(n) for n in self.nrids]
            colors = np.where(sim.alive[:, None], self._colors, np.array(DEAD_RGB, np.uint8))
            rec.log("world/robots", rr.Points2D.from_fields(colors=colors, labels=labels))
            rec.log("world/robots/heading", rr.Arrows2D.from_fields(colors=colors))
        cols = self._cols
        cols.now(int(sim.tick), float(sim.t))
        cols.add("world/robots", "Points2D", positions=poses[:, :2])
        heading = np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=1) * (
            2.0 * self.radius_m
        )
        cols.add("world/robots/heading", "Arrows2D", origins=poses[:, :2], vectors=heading)
        self._log_trails(sim)
        if sim.tick % self.scan_every == 0:
            self._log_scans(poses, scans, leader, live)
        self._log_formation(sim, formation, live)
        self._log_events(events)
        if sim.tick % self.send_every == 0:
            cols.send()

    def _changed(self, what: str, key: object) -> bool:
        """True (and remembered) when `key` differs from the last one seen for `what`."""
        if self._style.get(what, self) == key:
            return False
        self._style[what] = key
        return True

    def _log_trails(self, sim: WorldSim) -> None:
        if self._trail_last is None:
            self._trail_last = sim.poses[:, :2].copy()
            self._trail_buf: list[np.ndarray] = []
            return
        self._trail_buf.append(sim.poses[:, :2].copy())
        if sim.tick % self.trail_every != 0:
            return
        seg = np.stack([self._trail_last, *self._trail_buf], axis=0)  # (k, N, 2)
        for n, i in self.index.items():
            self._cols.add(f"world/trails/{n}", "LineStrips2D", strips=[seg[:, i, :]])
        self._trail_last = self._trail_buf[-1]
        self._trail_buf = []

    def _log_scans(
        self, poses: np.ndarray, scans: np.ndarray, leader: int | None, live: set[int]
    ) -> None:
        rr, rec = self._rr, self.rec
        who = scanned_robots(self.nrids, leader, live, self.all_scans)
        for n in self._scanned - who:
            rec.log(f"world/lidar/{n}", rr.Clear(recursive=False))
        for n in who:
            i = self.index[n]
            r = np.asarray(scans[i], dtype=float)
            hit = r < self.range_m - 1e-6
            a = poses[i, 2] + self.angles[hit]
            pts = np.stack([poses[i, 0] + r[hit] * np.cos(a), poses[i, 1] + r[hit] * np.sin(a)], 1)
            self._cols.add(f"world/lidar/{n}", "Points2D", positions=pts)
        self._scanned = who

    def _log_formation(self, sim: WorldSim, formation: FormationMsg | None, live: set[int]) -> None:
        rr, rec, cols = self._rr, self.rec, self._cols
        cols.add("plots/sigma", "Scalars", scalars=[formation.sigma if formation else 0])
        if formation is None or formation.leader not in self.index:
            return
        if math.isfinite(formation.rho):
            cols.add("plots/rho", "Scalars", scalars=[formation.rho])
        lead_pose = sim.poses[self.index[formation.leader]]
        targets = slot_targets(formation.matrix, lead_pose, sorted(live))
        if targets:
            order = sorted(targets)
            tgt = np.array([targets[n] for n in order])
            cur = np.array([sim.poses[self.index[n], :2] for n in order])
            for n, t_xy, p_xy in zip(order, tgt, cur, strict=True):
                cols.add(f"plots/error/{n}", "Scalars", scalars=[float(np.hypot(*(p_xy - t_xy)))])
            if self._changed("targets", tuple(order)):
                rgb = self._colors[[self.index[n] for n in order]]
                rec.log("world/targets", rr.Points2D.from_fields(colors=rgb))
                rec.log("world/targets/links", rr.LineStrips2D.from_fields(colors=rgb))
            cols.add("world/targets", "Points2D", positions=tgt)
            cols.add("world/targets/links", "LineStrips2D", strips=list(np.stack([cur, tgt], 1)))
        self._log_decisions(sim, formation)
        self._log_passage(formation, lead_pose)

    def _log_decisions(self, sim: WorldSim, f: FormationMsg) -> None:
        rr, rec = self._rr, self.rec
        mode = (f.sigma, f.shape, round(f.scale, 3), f.epoch)
        if mode != self._last_mode:
            self._last_mode = mode
            rho = "open" if not math.isfinite(f.rho) else f"{f.rho:.2f}"
            d_max = "open" if not math.isfinite(f.d_max) else f"{f.d_max:.2f} m"
            text = (
                f"σ={f.sigma} ({SIGMA_NAMES.get(f.sigma, '?')}) ρ={rho} D_max={d_max} "
                f"shape {f.shape} scale {f.scale:.2f} epoch {f.epoch}: {f.reason}"
            )
            rec.log("log", rr.TextLog(text, level="WARN" if f.sigma < 0 else "INFO"))
        lead = (f.leader, f.epoch)
        if lead != self._last_leader:
            if self._last_leader is None or self._last_leader[0] != f.leader:
                rec.log("log", rr.TextLog(f"leader is robot {f.leader} (epoch {f.epoch})"))
            self._last_leader = lead

    def _log_passage(self, f: FormationMsg, lead_pose: np.ndarray) -> None:
        rr, rec = self._rr, self.rec
        key = (
            None if f.waypoint is None else tuple(round(v / PASSAGE_STEP_M) for v in f.waypoint),
            round(f.d_max / PASSAGE_STEP_M) if math.isfinite(f.d_max) else None,
        )
        if key == self._last_passage:
            return  # the passage moved less than PASSAGE_STEP_M: nothing new to draw
        self._last_passage = key
        if f.waypoint is None:
            rec.log("world/passage", rr.Clear(recursive=True))
            return
        wx, wy = f.waypoint
        rec.log(
            "world/passage/waypoint",
            rr.Points2D(
                [[wx, wy]], radii=0.12, colors=(255, 200, 0), labels=["waypoint"], draw_order=9.0
            ),
        )
        if not math.isfinite(f.d_max):
            rec.log("world/passage/d_max", rr.Clear(recursive=False))
            return
        th = float(lead_pose[2])
        half = 0.5 * f.d_max * np.array([-math.sin(th), math.cos(th)])
        c = np.array([wx, wy])
        rec.log(
            "world/passage/d_max",
            rr.LineStrips2D(
                [[c - half, c + half]],
                colors=(255, 200, 0),
                radii=0.04,
                labels=[f"D_max {f.d_max:.2f} m"],
                draw_order=9.0,
            ),
        )

    def _log_events(self, events: Sequence[EventMsg]) -> None:
        rr, rec = self._rr, self.rec
        new = list(events[self._event_cursor :])
        self._event_cursor += len(new)
        for ev in new:
            level = "WARN" if ev.kind in ("fault", "collision", "robot_lost") else "INFO"
            rec.log("log", rr.TextLog(f"[{ev.source}] {ev.kind}: {ev.text}", level=level))

    # -- end -------------------------------------------------------------------------------------
    def close(self, outcome: str | None = None, events: Sequence[EventMsg] = ()) -> None:
        """Log the last events and the outcome, flush and close the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        rr, rec = self._rr, self.rec
        try:
            self._cols.send()
            self._log_events(events)
            if outcome is not None:
                rec.log("log", rr.TextLog(f"run ended: {outcome}", level="INFO"))
            rec.flush(timeout_sec=10.0)
        except Exception:
            log.exception("recording: final flush failed")
        finally:
            try:
                rec.disconnect()
            except Exception:
                log.exception("recording: close failed")


class _Columns:
    """Per-tick values buffered per entity and sent with `send_columns` (one call per entity).

    One `log` call costs about 0.1 ms; a column of ten ticks costs about the same as one.
    """

    def __init__(self, rr: Any, rec: Any) -> None:
        self._rr, self._rec = rr, rec
        self._tick, self._t = 0, 0.0
        self._buf: dict[str, tuple[str, list[int], list[float], dict[str, list]]] = {}

    def now(self, tick: int, t: float) -> None:
        self._tick, self._t = tick, t

    def add(self, entity: str, archetype: str, **fields: Any) -> None:
        """One row of `archetype` fields (each a batch of instances) for `entity` at now."""
        _, ticks, times, data = self._buf.setdefault(entity, (archetype, [], [], {}))
        ticks.append(self._tick)
        times.append(self._t)
        for name, value in fields.items():
            data.setdefault(name, []).append(value)

    def send(self) -> None:
        """Send every buffered row, one `send_columns` per entity, and empty the buffers."""
        rr = self._rr
        for entity, (kind, ticks, times, data) in self._buf.items():
            if not ticks:
                continue
            lengths = [len(row) for row in next(iter(data.values()))]
            flat = {name: _flatten(kind, rows) for name, rows in data.items()}
            self._rec.send_columns(
                entity,
                indexes=[
                    rr.TimeColumn("tick", sequence=ticks),
                    rr.TimeColumn("sim_time", duration=times),
                ],
                columns=getattr(rr, kind).columns(**flat).partition(lengths),
            )
            ticks.clear()
            times.clear()
            data.clear()


def _flatten(kind: str, rows: list) -> Any:
    """Concatenate per-row batches: strips stay a list, scalars 1-D, positions (n, 2)."""
    if kind == "LineStrips2D":
        return [np.asarray(strip, dtype=np.float32) for row in rows for strip in row]
    if kind == "Scalars":
        return np.concatenate([np.asarray(r, dtype=float).reshape(-1) for r in rows])
    return np.concatenate([np.asarray(r, dtype=np.float32).reshape(-1, 2) for r in rows])


ENTITIES = (
    "world/obstacles/polygons",
    "world/obstacles/circles",
    "world/goal",
    "world/route",
    "world/robots",
    "world/robots/heading",
    "world/trails/<nrid>",
    "world/lidar/<nrid>",
    "world/targets",
    "world/targets/links",
    "world/passage/waypoint",
    "world/passage/d_max",
    "plots/error/<nrid>",
    "plots/rho",
    "plots/sigma",
    "log",
)
