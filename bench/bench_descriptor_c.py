"""Descriptor computation time, C client vs the Python SDK's numpy describe, on the same meshes.

Run: ``.venv/bin/python bench/bench_descriptor_c.py`` (builds clients/c if
needed). Meshes of 1k, 10k and 100k triangles are generated into a temporary
directory: a lopsided convex "fragment" (two admissible frames), an ellipsoid
hull (near-symmetric: four frames) and a torus (a degenerate pair, harmonic
frames). Both sides are timed in process CPU time (the machine may be shared),
min and median over repeated runs; the C side runs ``clients/c/build/shapedb_bench``.
The C descriptor of every mesh is decoded and compared with Python's (frame
count, occupancy bits, max |dT|). The Python side is the numpy backend
(``describe(..., backend="numpy")``); the SDK's compiled backend is this C
code itself (``bench/bench_sdk.py`` compares the two backends).
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import msgpack
import numpy as np
from scipy.spatial import ConvexHull

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "clients", "python"))

from shapedb.geometry import describe  # noqa: E402
from shapedb.wire import descriptor_from_wire  # noqa: E402

C_DIR = os.path.join(ROOT, "clients", "c")
C_BENCH = os.path.join(C_DIR, "build", "shapedb_bench")


def build_c():
    if not os.path.exists(C_BENCH):
        subprocess.run(["cmake", "-S", C_DIR, "-B", os.path.join(C_DIR, "build"), "-DCMAKE_BUILD_TYPE=Release"],
                       check=True, stdout=subprocess.DEVNULL)
    subprocess.run(["cmake", "--build", os.path.join(C_DIR, "build"), "--target", "shapedb_bench", "-j"],
                   check=True, stdout=subprocess.DEVNULL)


def hull(points):
    """Outward-oriented convex hull faces of points that all lie on the hull."""
    f = ConvexHull(points).simplices.copy()
    c = points.mean(axis=0)
    a, b, d = points[f[:, 0]], points[f[:, 1]], points[f[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, d - a), a - c) < 0
    f[flip] = f[flip][:, ::-1]
    return points, f


def fragment(n_faces, rng):
    """Points on a lopsided ovoid: 2n-4 hull faces."""
    n = n_faces // 2 + 2
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1)[:, None]
    p *= np.where(p > 0, [1.6, 1.1, 0.7], [1.0, 0.8, 0.6])
    return hull(p)


def ellipsoid(n_faces, rng):
    n = n_faces // 2 + 2
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1)[:, None]
    return hull(p * [1.5, 1.0, 0.6])


def torus(n_faces, _rng):
    """2 M N faces; M, N chosen for the count."""
    major, minor = {1000: (25, 20), 10000: (100, 50), 100000: (250, 200)}[n_faces]
    u = np.arange(major) * 2 * np.pi / major
    v = np.arange(minor) * 2 * np.pi / minor
    uu, vv = np.meshgrid(u, v, indexing="ij")
    r = 1.0 + 0.35 * np.cos(vv)
    pts = np.stack([r * np.cos(uu), r * np.sin(uu), 0.35 * np.sin(vv)], axis=-1).reshape(-1, 3)
    idx = np.arange(major * minor).reshape(major, minor)
    a, b = idx, np.roll(idx, -1, axis=0)
    c, d = np.roll(b, -1, axis=1), np.roll(a, -1, axis=1)
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return pts, faces


def write_raw(path, v, f):
    v = np.ascontiguousarray(v, dtype="<f8")
    f = np.ascontiguousarray(f, dtype="<i8")
    with open(path, "wb") as fh:
        fh.write(np.array([len(v), len(f)], dtype="<i8").tobytes())
        fh.write(v.tobytes())
        fh.write(f.tobytes())


def time_python(v, f, kind, occ, min_seconds):
    times, start = [], time.process_time()
    desc = None
    while len(times) < 3 or (time.process_time() - start < min_seconds and len(times) < 200):
        t = time.process_time()
        desc = describe(v, f, kind=kind, grid=10, occupancy=occ, open_mesh="reject", backend="numpy")
        times.append(time.process_time() - t)
    return min(times), statistics.median(times), desc


def time_c(path, kind, occ, min_seconds, out):
    res = subprocess.run([C_BENCH, path, kind, occ, "10", str(min_seconds), out], check=True,
                         capture_output=True, text=True)
    head, phases = res.stdout.splitlines()[0], res.stdout.splitlines()[1].strip()
    fields = dict(item.split("=") for item in head.split())
    return float(fields["min_ms"]) / 1e3, float(fields["median_ms"]) / 1e3, phases


def agree(c_path, py):
    with open(c_path, "rb") as fh:
        c = descriptor_from_wire(msgpack.unpackb(fh.read()))
    if len(c.frames) != len(py.frames):
        return f"frames {len(c.frames)} vs {len(py.frames)}"
    dt = max(float(np.abs(a.T - b.T).max()) for a, b in zip(c.frames, py.frames))
    if py.kind != "moment" and any(a.bits.tobytes() != b.bits.tobytes() for a, b in zip(c.frames, py.frames)):
        return f"bits differ (dT {dt:.1e})"
    return f"yes (dT {dt:.0e})"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,10000,100000")
    ap.add_argument("--shapes", default="fragment,ellipsoid,torus")
    ap.add_argument("--kinds", default="improved_voxel/surface,moment/surface")
    ap.add_argument("--seconds", type=float, default=1.0, help="minimum timing budget per case and side")
    ap.add_argument("--phases", action="store_true", help="print the C per-phase breakdown")
    args = ap.parse_args()
    build_c()
    rng = np.random.default_rng(20261212)
    makers = {"fragment": fragment, "ellipsoid": ellipsoid, "torus": torus}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for shape in args.shapes.split(","):
            for n in (int(x) for x in args.sizes.split(",")):
                v, f = makers[shape](n, rng)
                path = os.path.join(tmp, f"{shape}_{n}.mesh")
                write_raw(path, v, f)
                for variant in args.kinds.split(","):
                    kind, occ = variant.split("/")
                    out = os.path.join(tmp, "c.msgpack")
                    c_min, c_med, phases = time_c(path, kind, occ, args.seconds, out)
                    p_min, p_med, py = time_python(v, f, kind, occ, args.seconds)
                    rows.append((shape, len(f), variant, len(py.frames), c_min, c_med, p_min, p_med,
                                 p_min / c_min, agree(out, py)))
                    if args.phases:
                        print(f"{shape} {len(f)} {variant}: {phases}", file=sys.stderr)
    print("| shape | triangles | descriptor | frames | C min (ms) | C median (ms) | Python min (ms) "
          "| Python median (ms) | Python / C | C == Python |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---|")
    for shape, n, variant, fr, cmin, cmed, pmin, pmed, ratio, ok in rows:
        print(f"| {shape} | {n} | {variant} | {fr} | {1e3 * cmin:.3f} | {1e3 * cmed:.3f} | {1e3 * pmin:.1f} "
              f"| {1e3 * pmed:.1f} | {ratio:.0f}x | {ok} |")


if __name__ == "__main__":
    main()
