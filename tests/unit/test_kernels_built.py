"""The compiled kernels (setup.py) are optional: where a C compiler exists, they must have been
built, or the world, the followers and the leader silently run at numpy's speed."""

from __future__ import annotations

import shutil
import sysconfig

import pytest

import agents.avoidance
import sim_world.lidar
import swarm.perception
from sim_world.lidar import LidarScene

USERS = {
    "sim_world._lidar_kernel": sim_world.lidar,
    "agents._avoidance_kernel": agents.avoidance,
    "swarm._perception_kernel": swarm.perception,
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


def test_the_scene_casts_with_the_kernel_by_default():
    if sim_world.lidar._KERNEL is None:
        pytest.skip("sim_world._lidar_kernel not built")
    assert LidarScene([], []).compiled
