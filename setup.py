"""The compiled parts: the lidar's narrow phase and the scene's signed distance
(sim_world/_lidar_kernel.c), the world step's free move (sim_world/_physics_kernel.c), the
avoidance's clearance (agents/_avoidance_kernel.c), the front of the leader's passage
measurement (swarm/_perception_kernel.c) and the codec of the per-tick messages
(swarm/_wire_kernel.c).

Optional: where no C compiler is found the install goes on without them and the same code
runs in numpy or Python, to the same results (docs/decisions.md, "Three hot kernels in C",
"A fourth kernel", "The world's free step in C").
"""

from setuptools import Extension, setup

# No fused multiply-adds: every result bit for bit the numpy code's.
FLAGS = ["-O2", "-ffp-contract=off"]
SHARED = ["swarm/_kernel_buffers.h"]  # the buffer checks every kernel includes

setup(
    ext_modules=[
        Extension(
            "sim_world._lidar_kernel",
            sources=["sim_world/_lidar_kernel.c"],
            extra_compile_args=FLAGS,
            depends=SHARED,
            optional=True,
        ),
        Extension(
            "sim_world._physics_kernel",
            sources=["sim_world/_physics_kernel.c"],
            extra_compile_args=FLAGS,
            depends=SHARED,
            optional=True,
        ),
        Extension(
            "agents._avoidance_kernel",
            sources=["agents/_avoidance_kernel.c"],
            extra_compile_args=FLAGS,
            depends=SHARED,
            optional=True,
        ),
        Extension(
            "swarm._perception_kernel",
            sources=["swarm/_perception_kernel.c"],
            extra_compile_args=FLAGS,
            depends=SHARED,
            optional=True,
        ),
        Extension(
            "swarm._wire_kernel",
            sources=["swarm/_wire_kernel.c"],
            extra_compile_args=FLAGS,
            optional=True,
        ),
    ]
)
