"""The summary `swarm up` prints at the end of a run."""

from __future__ import annotations

import io
from pathlib import Path

from rich.console import Console

from launcher.up import print_summary, sigma_sequence


def test_a_mode_rescaled_without_changing_sigma_shows_once():
    modes = [{"sigma": s} for s in (0, 1, 1, 1, 2, 0, 3, 3, 0)]
    assert sigma_sequence(modes) == "0 → 1 → 2 → 0 → 3 → 0"
    assert sigma_sequence([]) == "-"


def test_the_summary_prints_the_sequence_and_the_run_folder(tmp_path):
    report = {
        "scenario": "corridor",
        "success": True,
        "outcome": "goal reached",
        "sim_time": 71.7,
        "wall_time": 4.0,
        "collisions": {"robot_obstacle": 0, "robot_robot": 0},
        "min_clearance": 0.3,
        "min_separation": 1.1,
        "modes": [{"sigma": 0}, {"sigma": 1}, {"sigma": 1}, {"sigma": 0}],
        "leaders": [{"nrid": 1, "t": 0.0}],
        "formation_error": {"final_max": 0.01},
    }
    out = io.StringIO()
    print_summary(Console(file=out, width=100), report, Path(tmp_path))
    text = out.getvalue()
    assert "0 → 1 → 0" in text and "1 → 1" not in text
    assert f"run folder: {tmp_path}" in text
