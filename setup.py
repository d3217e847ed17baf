"""Build step for the compiled parts of shapedb-server (metadata is in pyproject.toml).

- ``service.index._scan``: the exact scans of the voxel and moment indexes
  (service/index/_scan.c). It exports them to the fast path as a capsule
  (service/index/_scan.h).
- ``service.fastpath._fastmatch``: the compiled path of msgpack descriptor
  queries (service/fastpath/_fastmatch.c, driven by service/fastpath/__init__.py),
  which calls the index's scans through that capsule.

Both are compiled without floating-point contraction: the distances must be
bit-identical to the numpy reference (service/index/distance.py), and T_inv to
the SDK's invert_transform.
"""

from setuptools import Extension, setup

FLAGS = ["-O3", "-ffp-contract=off", "-fno-math-errno", "-Wall", "-Wextra", "-Wno-missing-field-initializers"]

setup(
    ext_modules=[
        Extension("service.index._scan", sources=["service/index/_scan.c"], depends=["service/index/_scan.h"],
                  extra_compile_args=FLAGS),
        Extension("service.fastpath._fastmatch", sources=["service/fastpath/_fastmatch.c"],
                  depends=["service/index/_scan.h"], extra_compile_args=FLAGS),
    ]
)
