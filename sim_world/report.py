"""Scoring a run from ground truth, and the run folder (DESIGN.md §8).

The world feeds every tick here; `finish` writes `report.json`, the event log and the
trajectory arrays. Success is judged from ground truth, never from what robots claim.
"""

from __future__ import annotations

import functools
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from sim_world.physics import WorldSim
from sim_world.scenario import Scenario
from swarm.formation import FormationMatrix
from swarm.messages import EventMsg, FormationMsg

SLOT_TOLERANCE_M = 0.2  # [m] DESIGN.md §8: every live follower ends within this of its slot
_FAULT_TEXT = re.compile(r"^(kill|stop|resume|restart) robot (\d+)")


def slot_targets(
    matrix: FormationMatrix, leader_pose: np.ndarray, nrids: list[int]
) -> dict[int, np.ndarray]:
    """World position of each robot's slot given the formation leader's true pose (eq. 13)."""
    chosen, xy = _slot_positions(matrix, leader_pose, nrids)
    return {n: np.array(p) for n, p in zip(chosen, xy, strict=True)}


def _slot_positions(
    matrix: FormationMatrix, leader_pose: np.ndarray, nrids: list[int]
) -> tuple[tuple[int, ...], list[tuple[float, float]]]:
    """`slot_targets` as (the followers of `nrids` in the matrix, their slots' (x, y)).

    Eq. 1 in floats, the slots' offsets from the root looked up once per matrix: the world
    asks every tick, for the report and the recording, with a matrix that rarely changes."""
    chosen, offsets = _slot_offsets(matrix, tuple(nrids))
    x, y, theta = (float(v) for v in leader_pose[:3])
    c, s = math.cos(theta), math.sin(theta)
    return chosen, [(x + ox * c - oy * s, y + ox * s + oy * c) for ox, oy in offsets]


@functools.lru_cache(maxsize=64)
def _slot_offsets(
    matrix: FormationMatrix, nrids: tuple[int, ...]
) -> tuple[tuple[int, ...], tuple[tuple[float, float], ...]]:
    """The followers of `nrids` in `matrix`, and their slots' offsets from its root's."""
    root = matrix.root
    members = set(matrix.nrids)
    chosen = tuple(n for n in nrids if n in members and n != root)
    offsets = [matrix.slot(n) - matrix.slot(root) for n in chosen]
    return chosen, tuple((float(o[0]), float(o[1])) for o in offsets)


class RunRecorder:
    """Accumulates what the report needs, tick by tick."""

    def __init__(self, scenario: Scenario, out_dir: Path) -> None:
        self.scenario = scenario
        self.out_dir = out_dir
        self.index = {n: i for i, n in enumerate(scenario.mission.nrids)}
        self.modes: list[dict[str, Any]] = []
        self.leaders: list[dict[str, Any]] = []
        self.err_max: dict[int, float] = {}
        self.err_final: dict[int, float] = {}
        self.times: list[float] = []
        self.poses: list[np.ndarray] = []
        self.alive_hist: list[np.ndarray] = []
        self.errors: list[np.ndarray] = []
        self.sigmas: list[int] = []
        self.rhos: list[float] = []
        self._last_mode: tuple | None = None
        self._last_leader: tuple | None = None
        self._blocked_reason: str | None = None
        self.ticks = 0
        self.last_formation: FormationMsg | None = None

    # -- checkpoint (`swarm world --resume`) -----------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """What the report needs so far, as JSON (the per-tick arrays go to `save_arrays`)."""
        return {
            "modes": self.modes,
            "leaders": self.leaders,
            "err_max": {str(k): v for k, v in self.err_max.items()},
            "err_final": {str(k): v for k, v in self.err_final.items()},
            "last_mode": list(self._last_mode) if self._last_mode else None,
            "last_leader": list(self._last_leader) if self._last_leader else None,
            "blocked_reason": self._blocked_reason,
        }

    def load_state(self, state: dict[str, Any]) -> None:
        self.modes = list(state["modes"])
        self.leaders = list(state["leaders"])
        self.err_max = {int(k): float(v) for k, v in state["err_max"].items()}
        self.err_final = {int(k): float(v) for k, v in state["err_final"].items()}
        self._last_mode = tuple(state["last_mode"]) if state["last_mode"] else None
        self._last_leader = tuple(state["last_leader"]) if state["last_leader"] else None
        self._blocked_reason = state["blocked_reason"]

    def _history(self) -> dict[str, np.ndarray]:
        """The per-tick history as arrays (trajectory.npz)."""
        return {
            "t": np.asarray(self.times),
            "poses": np.asarray(self.poses),
            "alive": np.asarray(self.alive_hist),
            "error": np.asarray(self.errors),
            "sigma": np.asarray(self.sigmas),
            "rho": np.asarray(self.rhos, dtype=float),
        }

    @property
    def row_width(self) -> int:
        """Floats per tick in `history_rows`: t, poses (3 N), alive (N), error (N), σ, ρ."""
        return 3 + 5 * len(self.index)

    def history_rows(self, start: int) -> np.ndarray:
        """The per-tick history from tick row `start` on, one float64 row per tick (the
        checkpoint appends them to a file as the run goes: `sim_world.world.HistoryLog`)."""
        k = len(self.times) - start
        if k <= 0:
            return np.empty((0, self.row_width))
        n = len(self.index)
        rows = np.empty((k, self.row_width))
        rows[:, 0] = self.times[start:]
        rows[:, 1 : 1 + 3 * n] = np.concatenate(self.poses[start:]).reshape(k, 3 * n)
        rows[:, 1 + 3 * n : 1 + 4 * n] = self.alive_hist[start:]
        rows[:, 1 + 4 * n : 1 + 5 * n] = self.errors[start:]
        rows[:, -2] = self.sigmas[start:]
        rows[:, -1] = self.rhos[start:]
        return rows

    def restore_history(self, rows: np.ndarray) -> None:
        """The inverse of `history_rows(0)`."""
        n = len(self.index)
        self.times = [float(v) for v in rows[:, 0]]
        self.poses = list(rows[:, 1 : 1 + 3 * n].reshape(-1, n, 3))
        self.alive_hist = list(rows[:, 1 + 3 * n : 1 + 4 * n] > 0.5)
        self.errors = list(rows[:, 1 + 4 * n : 1 + 5 * n])
        self.sigmas = [int(v) for v in rows[:, -2]]
        self.rhos = [float(v) for v in rows[:, -1]]

    def tick(self, sim: WorldSim, formation: FormationMsg | None, live: set[int]) -> None:
        self.ticks = sim.tick
        err = np.full(len(self.index), np.nan)
        self.last_formation = formation
        if formation is not None:
            mode = (formation.sigma, formation.shape, round(formation.scale, 3), formation.epoch)
            if mode != self._last_mode:
                self._last_mode = mode
                self.modes.append(
                    {
                        "t": round(sim.t, 3),
                        "sigma": formation.sigma,
                        "rho": _num(formation.rho),
                        "d_max": _num(formation.d_max),
                        "shape": formation.shape,
                        "scale": round(formation.scale, 4),
                        "epoch": formation.epoch,
                        "leader": formation.leader,
                        "reason": formation.reason,
                    }
                )
            lead = (formation.leader, formation.epoch)
            if lead != self._last_leader:
                self._last_leader = lead
                self.leaders.append(
                    {"t": round(sim.t, 3), "nrid": formation.leader, "epoch": formation.epoch}
                )
            if formation.sigma == -1:
                self._blocked_reason = formation.reason
            if formation.leader in self.index:
                chosen, targets = _slot_positions(
                    formation.matrix, sim.poses[self.index[formation.leader]], sorted(live)
                )
                rows = [self.index[n] for n in chosen]
                poses = sim.poses.tolist()
                pairs = list(zip(rows, targets, strict=True))
                dx = [poses[row][0] - tx for row, (tx, _) in pairs]
                dy = [poses[row][1] - ty for row, (_, ty) in pairs]
                errors = np.hypot(dx, dy).tolist()  # every follower's error in one hypot
                for nrid, row, e in zip(chosen, rows, errors, strict=True):
                    err[row] = e
                    self.err_max[nrid] = max(self.err_max.get(nrid, 0.0), e)
                    self.err_final[nrid] = e
        self.times.append(sim.t)
        self.poses.append(sim.poses.copy())
        self.alive_hist.append(np.array([n in live for n in self.index]))
        self.errors.append(err)
        self.sigmas.append(formation.sigma if formation is not None else 0)
        self.rhos.append(float(formation.rho) if formation is not None else math.nan)  # may be inf

    def leader_at_goal(self, sim: WorldSim, formation: FormationMsg | None) -> bool:
        if formation is None or formation.leader not in self.index:
            return False
        gx, gy = self.scenario.mission.goal
        p = sim.poses[self.index[formation.leader]]
        return math.hypot(p[0] - gx, p[1] - gy) <= self.scenario.mission.goal_tolerance_m

    def followers_in_slots(self, sim: WorldSim, formation: FormationMsg, live: set[int]) -> bool:
        targets = slot_targets(
            formation.matrix, sim.poses[self.index[formation.leader]], sorted(live)
        )
        return all(
            float(np.hypot(*(sim.poses[self.index[n], :2] - tgt))) <= SLOT_TOLERANCE_M
            for n, tgt in targets.items()
        ) and all(n in targets or n == formation.leader for n in live)

    def mission_done(self, sim: WorldSim, formation: FormationMsg | None, live: set[int]) -> bool:
        return (
            formation is not None
            and self.leader_at_goal(sim, formation)
            and self.followers_in_slots(sim, formation, live)
        )

    def finish(
        self,
        *,
        sim: WorldSim,
        outcome: str,
        wall_time_s: float,
        events: list[EventMsg],
        rejected: dict[str, int],
        dead: set[int],
        formation: FormationMsg | None = None,
        stats: dict[str, Any] | None = None,
        publishers: dict[tuple[int, int], list] | None = None,
        resumed: list[dict[str, Any]] | None = None,
    ) -> dict[str, Any]:
        """Write report.json, events.jsonl and trajectory.npz; return the report."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        live = set(self.index) - dead
        reached = outcome == "goal reached"
        collisions = {k: int(v) for k, v in sim.collisions.items()}
        in_slots = reached  # the world only ends "goal reached" with every follower in its slot
        success = reached and in_slots and sum(collisions.values()) == 0
        faults = []
        for ev in events:
            m = _FAULT_TEXT.match(ev.text) if ev.kind == "fault" else None
            if m:
                faults.append({"t": round(ev.t, 3), "robot": int(m.group(2)), "action": m.group(1)})
        report: dict[str, Any] = {
            "scenario": self.scenario.name,
            "success": bool(success),
            "reached_goal": bool(reached),
            "outcome": outcome,
            "blocked": outcome.startswith("blocked"),
            "blocked_reason": self._blocked_reason if outcome.startswith("blocked") else None,
            "sim_time": round(sim.t, 3),
            "wall_time": round(wall_time_s, 3),
            "ticks": int(sim.tick),
            "collisions": collisions,
            "min_clearance": _num(sim.min_clearance_m),
            "min_separation": _num(sim.min_separation_m),
            "modes": self.modes,
            "leaders": self.leaders,
            "faults": faults,
            "final_formation": _formation_summary(self.last_formation),
            "resumed": list(resumed or []),
            "formation_error": {
                "final_max": max(self.err_final.values(), default=0.0),
                "per_robot": {
                    str(n): {"max": round(self.err_max[n], 4), "final": round(self.err_final[n], 4)}
                    for n in sorted(self.err_max)
                },
            },
            "robots": {
                str(n): {
                    "alive": n in live,
                    "final_pose": [round(float(v), 4) for v in sim.poses[i]],
                }
                for n, i in self.index.items()
            },
            "rejected_messages": dict(rejected),
            "timing": _timing(stats or {}),
            "formation_publishers": [
                {"leader": lead, "epoch": ep, "first_t": round(a, 3), "last_t": round(b, 3), "n": n}
                for (lead, ep), (a, b, n) in sorted((publishers or {}).items())
            ],
        }
        (self.out_dir / "report.json").write_text(json.dumps(report, indent=2) + "\n")
        with (self.out_dir / "events.jsonl").open("w") as fh:
            for ev in events:
                fh.write(
                    json.dumps({"t": ev.t, "source": ev.source, "kind": ev.kind, "text": ev.text})
                    + "\n"
                )
        if self.times:
            np.savez_compressed(
                self.out_dir / "trajectory.npz",
                **self._history(),
                nrids=np.asarray(list(self.index)),
            )
        return report


def _num(v: float) -> float | None:
    """JSON-safe number: None for inf/nan."""
    return round(float(v), 4) if math.isfinite(v) else None


def _timing(stats: dict[str, Any]) -> dict[str, Any]:
    """Tick round trip (sensors published -> last command in), realtime misses, and ticks the
    recording left out because its writer fell behind (`RecordingWorker`)."""
    rt = np.asarray(stats.get("round_trip_s", []), dtype=float) * 1e3
    out: dict[str, Any] = {
        "late_commands": int(stats.get("late_cmds", 0)),
        "missed_ticks": int(stats.get("missed_ticks", 0)),
        "recording_dropped_ticks": int(stats.get("recording_dropped_ticks", 0)),
    }
    if len(rt):
        out["tick_round_trip_ms"] = {
            "p50": round(float(np.percentile(rt, 50)), 3),
            "p99": round(float(np.percentile(rt, 99)), 3),
            "max": round(float(rt.max()), 3),
            "n": len(rt),
        }
    return out


def _formation_summary(f: FormationMsg | None) -> dict[str, Any] | None:
    """The formation state in force at the end: who leads, with which robots, in what shape."""
    if f is None:
        return None
    return {
        "leader": f.leader,
        "epoch": f.epoch,
        "sigma": f.sigma,
        "shape": f.shape,
        "scale": round(f.scale, 4),
        "nrids": sorted(f.matrix.nrids),
        "columns": f.matrix.columns(),
    }
