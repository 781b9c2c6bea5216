"""The run's plots: trajectories over the map (paper Fig. 24) and formation error (Fig. 25).

Made from the run folder's `trajectory.npz` and `report.json` and the scenario, with
matplotlib's Agg canvas (no pyplot, no display, no global state). `write_plots` never raises:
the report is written before it and must never be lost to a plotting failure.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from sim_world.scenario import Scenario

log = logging.getLogger("swarm.plots")

TRAJECTORIES_PNG = "trajectories.png"
FORMATION_ERROR_PNG = "formation_error.png"
DPI = 100
TRAJECTORIES_SIZE_IN = (9.0, 7.0)  # -> 900 x 700 px
FORMATION_ERROR_SIZE_IN = (9.0, 4.5)  # -> 900 x 450 px
LEGEND_LINE_WIDTH = 4.0  # points
SIGMA_COLORS = {-1: "black", 0: "tab:green", 1: "tab:orange", 2: "tab:red", 3: "tab:purple"}


def _rgb(i: int) -> tuple[float, float, float]:
    from sim_world.recording import robot_color

    r, g, b = robot_color(i)
    return (r / 255, g / 255, b / 255)


def _figure(size_in: tuple[float, float]) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size_in, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _sigma_changes(report: dict[str, Any]) -> list[dict[str, Any]]:
    """Mode entries of the report where σ changed (the first entry counts as a change)."""
    out, last = [], None
    for m in report.get("modes", []):
        if m.get("sigma") != last:
            out.append(m)
            last = m.get("sigma")
    return out


def plot_trajectories(
    path: Path, scenario: Scenario, data: dict[str, np.ndarray], report: dict[str, Any]
) -> Path:
    """All robots' paths over the map with obstacles, start/end marks and σ-change markers."""
    from matplotlib.patches import Circle
    from matplotlib.patches import Polygon as MplPolygon

    fig = _figure(TRAJECTORIES_SIZE_IN)
    ax = fig.add_subplot(1, 1, 1)
    for poly in scenario.polygons:
        ax.add_patch(MplPolygon(np.asarray(poly.exterior.coords), closed=True, fc="0.6", ec="0.3"))
    for cx, cy, r in scenario.circles:
        ax.add_patch(Circle((cx, cy), r, fc="0.6", ec="0.3"))
    t, poses, nrids = data["t"], data["poses"], [int(n) for n in data["nrids"]]
    for i, n in enumerate(nrids):
        ax.plot(poses[:, i, 0], poses[:, i, 1], color=_rgb(i), lw=1.4, label=f"robot {n}")
        ax.plot(poses[0, i, 0], poses[0, i, 1], "o", color=_rgb(i), ms=4)
        ax.plot(poses[-1, i, 0], poses[-1, i, 1], "s", color=_rgb(i), ms=5)
    gx, gy = scenario.mission.goal
    ax.plot(gx, gy, "*", color="green", ms=14, label="goal")
    lead_at = {x["t"]: x["nrid"] for x in report.get("leaders", [])}
    index = {n: i for i, n in enumerate(nrids)}
    for m in _sigma_changes(report):
        k = int(np.clip(np.searchsorted(t, m["t"]), 0, len(t) - 1))
        leader = m.get("leader") or _leader_at(lead_at, m["t"]) or nrids[0]
        p = poses[k, index.get(leader, 0)]
        sigma = int(m["sigma"])
        ax.plot(p[0], p[1], "D", color=SIGMA_COLORS.get(sigma, "k"), ms=8, mec="k")
        ax.annotate(f"σ={sigma}", (p[0], p[1]), textcoords="offset points", xytext=(6, 6))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ok = "success" if report.get("success") else report.get("outcome", "failed")
    ax.set_title(f"{scenario.name}: trajectories ({ok})")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    fig.subplots_adjust(left=0.08, right=0.84, top=0.93, bottom=0.08)
    fig.savefig(path, dpi=DPI)
    return path


def _leader_at(lead_at: dict[float, int], t: float) -> int | None:
    best = None
    for t0, n in sorted(lead_at.items()):
        if t0 <= t:
            best = n
    return best


def plot_formation_error(
    path: Path, scenario: Scenario, data: dict[str, np.ndarray], report: dict[str, Any]
) -> Path:
    """Each follower's distance to its slot over time, σ changes as vertical lines."""
    fig = _figure(FORMATION_ERROR_SIZE_IN)
    ax = fig.add_subplot(1, 1, 1)
    t, err, nrids = data["t"], data["error"], [int(n) for n in data["nrids"]]
    for i, n in enumerate(nrids):
        e = err[:, i]
        if np.isfinite(e).any():
            ax.plot(t, e, color=_rgb(i), lw=1.2, label=f"robot {n}")
    for m in _sigma_changes(report):
        sigma = int(m["sigma"])
        ax.axvline(m["t"], color=SIGMA_COLORS.get(sigma, "k"), ls="--", lw=1)
        ax.annotate(
            f"σ={sigma}",
            (m["t"], 1.0),
            xycoords=("data", "axes fraction"),
            textcoords="offset points",
            xytext=(3, -12),
            fontsize="small",
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("formation error [m]")
    ax.set_title(f"{scenario.name}: distance of each follower to its slot")
    ax.grid(True, alpha=0.3)
    if t.size:
        ax.set_xlim(float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0)
    ax.set_ylim(bottom=0.0)
    if ax.get_legend_handles_labels()[0]:
        legend = ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
        # Converged followers' curves lie on one another; the legend's thick marks still tell
        # every follower's colour.
        for handle in legend.get_lines():
            handle.set_linewidth(LEGEND_LINE_WIDTH)
    fig.subplots_adjust(left=0.08, right=0.86, top=0.9, bottom=0.12)
    fig.savefig(path, dpi=DPI)
    return path


def write_plots(out_dir: Path, scenario: Scenario, report: dict[str, Any]) -> list[Path]:
    """Write both PNGs into `out_dir`; logs and returns what was written, never raises."""
    try:
        npz = Path(out_dir) / "trajectory.npz"
        if not npz.exists():
            log.warning("no %s: no plots", npz)
            return []
        with np.load(npz) as z:
            data = {k: z[k] for k in ("t", "poses", "error", "nrids")}
        if data["t"].size == 0 or not math.isfinite(float(data["t"][-1])):
            return []
    except Exception:
        log.exception("plots: could not read the trajectory")
        return []
    written = []
    for fn, name in (
        (plot_trajectories, TRAJECTORIES_PNG),
        (plot_formation_error, FORMATION_ERROR_PNG),
    ):
        try:
            written.append(fn(Path(out_dir) / name, scenario, data, report))
        except ImportError:
            log.warning("matplotlib is not installed: no %s (pip install .[viz])", name)
        except Exception:
            log.exception("plots: %s failed", name)
    return written
