"""The lookup in process, as the service answers ``frame=query``: by query set, by adaptation, by entry size.

Usage::

    python bench/bench_lookup.py [--db data/demo] [--queries 20] [--repeats 5]

For the evaluation's query sets (``bench/queries.py``: in-family off-grid,
fragments, out of family, the real meshes; ``--queries`` per set) against the
database, each lookup is timed by :func:`bench.eval_timing.lookup_in_process`
(median of ``--repeats``): the SDK's describe (its compiled path when
installed), the exact improved-voxel search, and the winning payload read,
decoded and mapped to the query (the affine adaptation with the service's
guards). The baseline, in the same run and on the same queries, is the
payload step with the paper's similarity mapping (``adapt="similarity"``),
added to the same describe and search; the ratio affine / similarity is the
price of the adaptation in the whole lookup. Medians are printed
per set, for the answers the adaptation stretched and for those it did not,
and for stretched answers from entries of 1,500 to 2,500 tets; with the
machine's load before and after. Not a test.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.eval_timing import lookup_in_process  # noqa: E402
from bench.queries import db_families, query_sets  # noqa: E402
from service.indexes import build_indexes  # noqa: E402
from store import DatabaseReader  # noqa: E402

VARIANT = "improved_voxel/surface"


def _row(name, rows):
    if not rows:
        return
    a = np.array([[r["describe"], r["search"], r["payload"], r["total"], r["sim_payload"], r["sim_total"]]
                  for r in rows]) * 1e3
    med = np.median(a, axis=0)
    print(f"| {name} | {len(rows)} | {med[0]:.2f} | {med[1]:.3f} | {med[2]:.2f} | {med[3]:.2f} | "
          f"{np.percentile(a[:, 3], 90):.2f} | {med[4]:.2f} | {med[5]:.2f} | {med[3] / med[5]:.2f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", default="data/demo")
    ap.add_argument("--queries", type=int, default=20, help="queries per set")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print(f"machine: {os.cpu_count()} cores, load {'/'.join(f'{x:.1f}' for x in os.getloadavg())} (1/5/15 min)")
    reader = DatabaseReader(args.db)
    try:
        fams, k = db_families(reader.manifest)
        sets = query_sets(fams, k, args.queries, seed=args.seed)
        vi = build_indexes(reader)[VARIANT]
        grid = int(reader.manifest["grid"])
        rows = []
        for name, queries in sets.items():
            for q in queries:
                aff = lookup_in_process(q.vertices, q.faces, vi, reader, grid, args.repeats)
                sim = lookup_in_process(q.vertices, q.faces, vi, reader, grid, args.repeats, adapt="similarity")
                tets = int(reader.meta(aff["entry_id"])["counts"]["tets"])
                rows.append(dict(aff, set=name, tets=tets, sim_payload=sim["payload"],
                                 sim_total=aff["describe"] + aff["search"] + sim["payload"]))
    finally:
        reader.close()
    print(f"database {args.db}: {len(vi.row_ids)} entries; {len(rows)} queries")
    print("| queries | n | describe ms | search ms | payload ms | lookup ms | lookup p90 | similarity: payload ms | "
          "similarity: lookup ms | affine / similarity |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name in sets:
        _row(name, [r for r in rows if r["set"] == name])
    _row("all", rows)
    _row("stretched", [r for r in rows if r["stretched"]])
    _row("not stretched", [r for r in rows if not r["stretched"]])
    _row("stretched, entries of 1,500-2,500 tets", [r for r in rows if r["stretched"] and 1500 <= r["tets"] <= 2500])
    print(f"load at the end {'/'.join(f'{x:.1f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
