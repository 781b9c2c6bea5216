"""The compiled kernels (setup.py) are optional: where a C compiler exists, they must have been
built, or the world, the followers and the leader silently run at numpy's speed."""

from __future__ import annotations

import importlib.util
import shutil
import sysconfig

import pytest

import agents.avoidance
import sim_world.lidar
import sim_world.physics
import swarm.messages
import swarm.perception
from sim_world.lidar import LidarScene
from sim_world.world import KERNELS, missing_kernels

USERS = {
    "sim_world._lidar_kernel": sim_world.lidar,
    "sim_world._physics_kernel": sim_world.physics,
    "agents._avoidance_kernel": agents.avoidance,
    "swarm._perception_kernel": swarm.perception,
    "swarm._wire_kernel": swarm.messages,
}


def _compiler() -> str | None:
    cc = (sysconfig.get_config_var("CC") or "").split()
    return shutil.which(cc[0]) if cc else None


@pytest.mark.parametrize("module", sorted(USERS))
def test_each_kernel_is_built_where_a_compiler_is(module):
    if _compiler() is None:
        pytest.skip("no C compiler here: the numpy code is the one in use")
    kernel = USERS[module]._KERNEL
    assert kernel is not None, f"{module} was not built: pip install -e . shows why"
    assert kernel.__name__ == module


def test_the_world_names_the_kernels_it_misses(monkeypatch):
    """What the world's log warns of: every kernel in USERS, and only the unbuilt ones."""
    assert set(KERNELS) == set(USERS)
    assert missing_kernels() == [m for m in KERNELS if USERS[m]._KERNEL is None]
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name: None if name in KERNELS else real(name)
    )
    assert missing_kernels() == list(KERNELS)


def test_the_world_and_swarm_up_say_which_kernels_are_missing(monkeypatch):
    import launcher.up as up
    import sim_world.world as world

    assert up.kernels_note is world.kernels_note  # one message, for the log and the console
    monkeypatch.setattr(world, "missing_kernels", lambda: [])
    assert world.kernels_note() is None
    monkeypatch.setattr(world, "missing_kernels", lambda: ["swarm._perception_kernel"])
    note = world.kernels_note()
    assert note is not None and "swarm._perception_kernel" in note and "reinstall" in note


def test_the_scene_casts_with_the_kernel_by_default():
    if sim_world.lidar._KERNEL is None:
        pytest.skip("sim_world._lidar_kernel not built")
    assert LidarScene([], []).compiled
