"""Build step for the compiled parts of shapedb-server (metadata is in pyproject.toml).

``service.index._scan`` is the exact voxel-index scan (service/index/_scan.c).
With it, ``_fastmatch.c``: the compiled path of msgpack descriptor queries
(service/fastmatch.py). Both are compiled without floating-point contraction:
the distances must be bit-identical to the numpy reference
(service/index/distance.py), and T_inv to the SDK's invert_transform.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "service.index._scan",
            sources=["service/index/_scan.c", "service/index/_fastmatch.c"],
            depends=["service/index/_scan.h"],
            extra_compile_args=["-O3", "-ffp-contract=off", "-fno-math-errno", "-Wall", "-Wextra",
                                "-Wno-missing-field-initializers"],
        )
    ]
)
