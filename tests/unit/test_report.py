"""Scoring from ground truth (sim_world.report)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_world.report import slot_targets
from swarm.formation import library_shape
from swarm.kinematics import Pose2D, robot_to_world


@settings(max_examples=100, deadline=None)
@given(
    shape=st.sampled_from(["triangle", "column", "line"]),
    n=st.integers(1, 8),
    x=st.floats(-50, 50),
    y=st.floats(-50, 50),
    theta=st.floats(-math.pi, math.pi),
    asked=st.lists(st.integers(1, 10), max_size=10),
)
def test_each_slot_is_the_leader_pose_applied_to_its_offset(shape, n, x, y, theta, asked):
    """Eq. 13 with the formation leader's true pose: the root itself, and robots outside the
    matrix, get no slot; every other robot asked for gets exactly its own transform."""
    matrix = library_shape(shape, list(range(1, n + 1)), 1.3)
    pose = Pose2D(x, y, theta)
    got = slot_targets(matrix, np.array([x, y, theta]), asked)
    wanted = {k for k in asked if k in matrix.nrids and k != matrix.root}
    assert set(got) == wanted
    for k in wanted:
        one = robot_to_world(pose, matrix.slot(k) - matrix.slot(matrix.root))
        np.testing.assert_array_equal(got[k], one)
