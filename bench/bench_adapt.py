"""Cost of mapping an entry onto a query: decode, similarity, affine adaptation.

Usage::

    python bench/bench_adapt.py [--db data/tiny] [--repeats 200]

For the entries whose tet meshes are nearest to 500, 2,000 and 5,000 tets, a
query is the entry's own surface stretched off its grid point (by 8 % and
1/1.08 along two axes) and posed; its moments come from its descriptor. Each
step is timed in process (median of ``--repeats`` calls, all in the same run):

* decode: ``decode_physics`` of the payload blob;
* similarity: ``Physics.in_query_frame(T, adapt="similarity")`` (the paper's mapping);
* affine: ``Physics.in_query_frame(T, moments=...)`` (residual stretch, then the similarity);

and the affine adaptation's own cost is affine minus similarity. The ratio
affine / similarity is printed per entry.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from shapedb.geometry import describe  # noqa: E402
from shapedb.payload import decode_physics  # noqa: E402
from store.reader import DatabaseReader  # noqa: E402


def median_us(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e6 * float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", default="data/tiny")
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args(argv)
    reader = DatabaseReader(args.db)
    tets = {eid: int(reader.meta(eid)["counts"]["tets"]) for eid, _ in reader.iter_descriptors()}
    print(f"database {args.db}: {len(tets)} entries")
    print("| entry | tets | modes | decode µs | similarity µs | affine µs | adaptation µs | affine / similarity |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for target in (500, 2000, 5000):
        eid = min(tets, key=lambda e: abs(tets[e] - target))
        blob = reader.payload_bytes(eid)
        ph = decode_physics(blob)
        a = np.array([1.08, 1.0, 1.0 / 1.08])
        rot = np.linalg.qr(np.random.default_rng(eid).normal(size=(3, 3)))[0]
        qv = (ph.surface_vertices * a) @ rot.T * 0.3 + 1.0
        desc = describe(qv, ph.surface_faces, kind="moment")
        T = desc.frames[0].T
        t_dec = median_us(lambda: decode_physics(blob), args.repeats)
        t_sim = median_us(lambda: ph.in_query_frame(T, adapt="similarity"), args.repeats)
        t_aff = median_us(lambda: ph.in_query_frame(T, moments=desc.moments), args.repeats)
        applied = ph.in_query_frame(T, moments=desc.moments).adaptation.applied
        print(f"| {reader.meta(eid)['name']} | {tets[eid]} | {len(ph.eigenvalues)} | {t_dec:.0f} | {t_sim:.0f} | "
              f"{t_aff:.0f}{'' if applied else ' (not applied)'} | {t_aff - t_sim:.0f} | {t_aff / t_sim:.2f} |")
    reader.close()


if __name__ == "__main__":
    main()
