"""Build step for the compiled parts of shapedb-server (metadata is in pyproject.toml).

``service.index._scan`` is the exact voxel-index scan (service/index/_scan.c).
It is compiled without floating-point contraction: its distances must be
bit-identical to the numpy reference (service/index/distance.py).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "service.index._scan",
            sources=["service/index/_scan.c"],
            extra_compile_args=["-O3", "-ffp-contract=off", "-fno-math-errno", "-Wall", "-Wextra",
                                "-Wno-missing-field-initializers"],
        )
    ]
)
