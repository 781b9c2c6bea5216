"""The one compiled part: the lidar's narrow phase (sim_world/_lidar_kernel.c).

Optional: where no C compiler is found the install goes on without it and the world casts
with numpy, to the same ranges (docs/decisions.md, "The lidar's narrow phase in C").
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "sim_world._lidar_kernel",
            sources=["sim_world/_lidar_kernel.c"],
            # No fused multiply-adds: every range bit for bit the numpy code's.
            extra_compile_args=["-O2", "-ffp-contract=off"],
            optional=True,
        )
    ]
)
