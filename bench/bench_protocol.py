"""Invariance and re-tessellation figures of the geometry protocol, and its speed.

Prints, per shape and descriptor, the largest distance between a shape and
itself under 20 random poses (rotation, translation, uniform scale), the
distance between coarse and fine tessellations for both occupancy rules, and
the time to describe meshes of growing size against a baseline measured in
the same run (the surface mass properties alone, one vectorized pass).

Run: .venv/bin/python bench/bench_protocol.py (the SDK's active describe
backend; ``SHAPEDB_DESCRIBE=numpy`` for the numpy reference, which
docs/descriptors.md quotes).
"""

import os
import sys
import time

import numpy as np
import trimesh

from shapedb.geometry import describe, distance, surface_mass_properties

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from tests.conftest import reference_shapes, rotation_from_quaternion


def invariance(n_poses=20):
    rng = np.random.default_rng(0)
    rows = []
    for name, (v, f) in reference_shapes().items():
        row = [name]
        for kind, occ in [("moment", "surface"), ("voxel", "surface"), ("improved_voxel", "surface"),
                          ("voxel", "nodes"), ("improved_voxel", "nodes")]:
            ref = describe(v, f, kind=kind, occupancy=occ).canonical()
            worst = 0.0
            for _ in range(n_poses):
                R = rotation_from_quaternion(rng.normal(size=4))
                vv = (v @ R.T) * rng.uniform(0.05, 20) + rng.uniform(-50, 50, 3)
                worst = max(worst, distance(describe(vv, f, kind=kind, occupancy=occ), ref)[0])
            row.append(worst)
        rows.append(row)
    print(f"\n## Invariance: max distance to itself over {n_poses} random poses\n")
    print("| shape | moment | voxel | improved | voxel (nodes) | improved (nodes) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print("| " + r[0] + " | " + " | ".join(f"{x:.2g}" for x in r[1:]) + " |")


def retessellation():
    box = trimesh.creation.box((2.0, 1.0, 0.5))
    cyl = trimesh.creation.cylinder(0.4, 2.0, sections=24)
    plate = trimesh.creation.box((3.0, 2.0, 0.2))
    cases = [("box: 12 vs 192 faces", box, box.subdivide().subdivide()),
             ("cylinder: 24 sections vs subdivided x2", cyl, cyl.subdivide().subdivide()),
             ("cylinder: 16 vs 64 sections", trimesh.creation.cylinder(0.4, 2.0, sections=16),
              trimesh.creation.cylinder(0.4, 2.0, sections=64)),
             ("plate: 12 vs 48 faces", plate, plate.subdivide())]
    print("\n## Re-tessellation: distance between coarse and fine meshes of one solid\n")
    print("| case | voxel surface | voxel nodes | improved surface | improved nodes |")
    print("|---|---|---|---|---|")
    for name, a, b in cases:
        vals = []
        for kind in ("voxel", "improved_voxel"):
            for occ in ("surface", "nodes"):
                da = describe(a.vertices, a.faces, kind=kind, occupancy=occ)
                db = describe(b.vertices, b.faces, kind=kind, occupancy=occ)
                vals.append(distance(da, db.canonical())[0])
        print(f"| {name} | " + " | ".join(f"{x:.3g}" for x in vals) + " |")


def speed():
    print("\n## Describe time (improved voxel, grid 10) vs surface mass properties (baseline, same run)\n")
    print("| faces | describe ms | mass-properties ms (baseline) | ratio |")
    print("|---|---|---|---|")
    for sub in (2, 4, 5, 6):
        m = trimesh.creation.icosphere(sub)
        t0 = time.perf_counter()
        for _ in range(5):
            d = describe(m.vertices, m.faces)
        t1 = time.perf_counter()
        for _ in range(5):
            surface_mass_properties(m.vertices, m.faces)
        t2 = time.perf_counter()
        a, b = (t1 - t0) / 5 * 1e3, (t2 - t1) / 5 * 1e3
        print(f"| {len(m.faces)} | {a:.2f} | {b:.3f} | {a / b:.1f} |")
        del d


if __name__ == "__main__":
    invariance()
    retessellation()
    speed()
