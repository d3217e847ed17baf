"""Time of shapedb.link.link_points against the exhaustive search, on tiny-database entries.

For the entry with the most tets and the one of median count: the link of ``--impacts``
random surface points (impact points: surface vertices, which mostly lie just outside
fTetWild's tets, and random points on surface triangles) and of every surface vertex (what
the builder's sound stage links). Both functions run in the same process, interleaved, median
wall time of ``--repeats`` each; the ratio is exhaustive / link_points. Their answers are
compared (indices, weights, inside flags, exactly). Prints ``os.getloadavg`` before and after.
Not a test.

    .venv/bin/python bench/bench_link.py [--repeats 11] [--impacts 50] [--db DIR]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from shapedb.link import link_points, link_points_exhaustive  # noqa: E402
from shapedb.payload import decode_physics  # noqa: E402
from store.reader import DatabaseReader  # noqa: E402
from tests.tinydb import tiny_db_path  # noqa: E402


def entries(db: str) -> list[tuple[str, object]]:
    """(label, Physics) of the entry with the most tets and of the median count."""
    reader = DatabaseReader(db)
    try:
        rows = sorted(((len(ph.tets), i, ph) for i, ph in
                       ((i, decode_physics(reader.payload_bytes(i))) for i, _ in reader.iter_descriptors())),
                      key=lambda e: (e[0], e[1]))
        picks = (("largest", rows[-1]), ("median", rows[len(rows) // 2]))
        return [(f"{label} {reader.meta(i).get('name')}", ph) for label, (_, i, ph) in picks]
    finally:
        reader.close()


def impact_points(ph, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) float64: half surface vertices, half random points on surface triangles."""
    verts = ph.surface_vertices[rng.integers(len(ph.surface_vertices), size=n - n // 2)]
    tri = ph.surface_vertices[ph.surface_faces[rng.integers(len(ph.surface_faces), size=n // 2)]]
    w = rng.dirichlet(np.ones(3), size=n // 2)
    return np.vstack([verts, np.einsum("sk,skd->sd", w, tri)])


def compare(points: np.ndarray, ph, repeats: int) -> tuple[float, float, bool]:
    """(median s of link_points, median s of the exhaustive search, equal answers), interleaved runs."""
    fast, slow = [], []
    out_f = out_s = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out_f = link_points(points, ph.tet_vertices, ph.tets)
        t1 = time.perf_counter()
        out_s = link_points_exhaustive(points, ph.tet_vertices, ph.tets)
        t2 = time.perf_counter()
        fast.append(t1 - t0)
        slow.append(t2 - t1)
    same = all(np.array_equal(a, b) for a, b in zip(out_f, out_s))
    return statistics.median(fast), statistics.median(slow), same


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=11)
    ap.add_argument("--impacts", type=int, default=50)
    ap.add_argument("--db", default=None, help="database (default: the tiny test database)")
    args = ap.parse_args()
    print(f"load average before {os.getloadavg()}")
    rng = np.random.default_rng(0)
    print(f"{'entry':<34} {'points':<22} {'link_points ms':>14} {'exhaustive ms':>14} {'ratio':>7} same")
    for label, ph in entries(args.db or tiny_db_path()):
        sets = ((f"{args.impacts} impacts", impact_points(ph, args.impacts, rng)),
                (f"{len(ph.surface_vertices)} surface vertices", ph.surface_vertices))
        for what, points in sets:
            t_fast, t_slow, same = compare(points, ph, args.repeats)
            print(f"{label + f' ({len(ph.tets)} tets)':<34} {what:<22} {1e3 * t_fast:>14.2f} {1e3 * t_slow:>14.2f} "
                  f"{t_slow / t_fast:>7.1f} {same}")
    print(f"load average after {os.getloadavg()}")


if __name__ == "__main__":
    main()
