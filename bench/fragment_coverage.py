"""Fragment coverage: the adapted IoU of held-out fragments against fragment databases of growing size.

Geometry only (no tetrahedra, no modes), to tell how many fragment entries a
database needs before the nearest entry, adapted onto a fragment, resembles it.

Databases
    A pool of convex Voronoi cells from the builder's own generators
    (:func:`builder.shapes.fracture_cells`: the slab, beam and ball of the
    fragment families, admissible cells only), fractured in rounds: every
    round breaks each solid once per ``(cell count, impact)`` pair of the
    plan (default: the ``demo`` preset's ``FRAGMENT_PLANS``: 4 and 8 cells
    uniform, 16 and 32 around an impact), with fracture seeds
    :data:`SEED_BASE` + round (above the queries' seeds). The pool is
    shuffled (seeded) and the database of size N is its first N cells, so
    the databases are nested.
Queries
    The evaluation's held-out fragments, :func:`bench.queries.fragment_queries`
    (other slab and beam, 20 to 100 pieces around an impact, seeds below
    1000); or, as a diagnostic (``--queries-from pool``), cells of the
    databases' own solids and plan from fractures no database holds
    (seeds from :data:`POOL_QUERY_SEED_BASE`).
Search
    Each entry is described like a database entry, in its canonical frame
    (``shapedb.geometry.describe``, improved voxel / surface / 10, frame 0;
    the builder describes the normalized surface with the identity rotation,
    the same occupancy up to rounding); each query with all its admissible
    frames; the nearest entry of the first N is the smallest
    ``shapedb.geometry.distance`` (brute force, lowest index on ties).
Adaptation
    As the SDK adapts an answer (``shapedb.adapt``): the volume-keeping
    residual axis stretch :func:`shapedb.adapt.residual_stretch` from the
    entry's normalized second moments to the query's moments, applied unless
    it exceeds ``MAX_LOG_STRETCH`` (too large) or the match's distance
    exceeds ``MAX_DISTANCE["improved_voxel"]`` (too far); otherwise the
    similarity alone.
IoU
    :func:`bench.eval_iou.iou_against` (ray parity on the first solid's grid,
    exact volumes), in the query's normalized frame of the matched frame (IoU
    is similarity invariant, so this is the adapted IoU in the query's frame
    up to the grid's orientation). The oracle of size N is the best
    (entry, query frame) of the first N by IoU: a coarse pass over every
    entry with its stretch applied (unless too large), then the best
    :data:`REFINE` pairs per N and the nearest's pair at the fine grid, each
    with the similarity and (unless too large) the stretch; so the oracle is
    at least the served answer's IoU by construction.

``python bench/fragment_coverage.py [--sizes 60 200 600 2000 6000] [--queries 30] [--queries-from pool]``
prints the command, the machine's load and one row per N, and fits the
median's distance to 1 as a power law of N to tell where it reaches
:data:`TARGET` (``bench.eval_stats.IOU_MEDIAN_TARGET["fragment"]``).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.eval_iou import StackedSurfaces, iou_against  # noqa: E402
from bench.eval_stats import IOU_MEDIAN_TARGET  # noqa: E402
from bench.evaluate import ORACLE_CANDIDATES  # noqa: E402
from bench.queries import FRAGMENT_SEED_LIMIT, Query, fragment_queries  # noqa: E402
from builder.pipeline import apply_transform  # noqa: E402
from builder.shapes import FRAGMENT_PLANS, FRAGMENT_SOLIDS, fracture_cells  # noqa: E402
from shapedb.adapt import MAX_DISTANCE, MAX_LOG_STRETCH, residual_stretch  # noqa: E402
from shapedb.geometry import describe, distance, surface_mass_properties  # noqa: E402
from shapedb.stretch import stretch_magnitude  # noqa: E402

SIZES = (60, 200, 600, 2000, 6000)
"""Database sizes (fragment entries) of the default run."""
SEED_BASE = 10 * FRAGMENT_SEED_LIMIT
"""Fracture seed of round 0; round r uses SEED_BASE + r (the queries' seeds are below FRAGMENT_SEED_LIMIT)."""
POOL_QUERY_SEED_BASE = 20 * FRAGMENT_SEED_LIMIT
"""Fracture seed of round 0 of the ``--queries-from pool`` queries (other fractures than any database's)."""
QUERY_SOURCES = ("fragments", "pool")
"""``fragments``: bench.queries.fragment_queries (held out: other solids); ``pool``: cells of the database's own
solids and plan with other fracture seeds (in distribution), a diagnostic."""
TARGET = IOU_MEDIAN_TARGET["fragment"]
"""Median adapted IoU the fragment set must reach."""
KIND = "improved_voxel"
"""The descriptor kind (``describe``'s default, with surface occupancy and grid 10)."""
REFINE = ORACLE_CANDIDATES
"""Pairs (entry, query frame) per database size refined at the fine grid for the oracle, as bench/evaluate.py."""
CPU_S_PER_ENTRY = 2.3
"""Build CPU seconds per entry (docs/performance.md: tetrahedralization 0.79 s + modes 1.47 s on average)."""
BUILD_WORKERS = 2


def default_plan():
    """``((cell count, impact), ...)`` of the demo preset's fractures (one solid's, in plan order)."""
    out = []
    for _, n, _, impact, _ in FRAGMENT_PLANS["demo"]:
        if (n, impact) not in out:
            out.append((int(n), int(impact)))
    return tuple(out)


def parse_plan(text):
    """``"4:0,8:0,16:1"`` -> ``((4, 0), (8, 0), (16, 1))``; ValueError naming the bad item."""
    out = []
    for item in text.split(","):
        n, sep, impact = item.strip().partition(":")
        if not sep or not n.isdigit() or impact not in ("0", "1") or int(n) < 1:
            raise ValueError(f"a plan item is 'cells:impact' with cells >= 1 and impact 0 or 1, got {item!r}")
        out.append((int(n), int(impact)))
    return tuple(out)


@dataclass(frozen=True)
class Entries:
    """The fragment pool, described and normalized like database entries, in database order.

    names : list of str, e.g. ``plate-n16-seed10003-impact1-cell4``
    descriptors : list of canonical Descriptor
    surfaces : list of (vertices (p_i, 3) float64, faces (m_i, 3) int64), normalized (volume 1)
    volumes : (N,) float64, the normalized volumes
    inertia : (N, 3, 3) float64, unit-density inertia of the normalized surfaces
    """

    names: list
    descriptors: list
    surfaces: list
    volumes: np.ndarray
    inertia: np.ndarray

    def __len__(self):
        return len(self.names)


def fragment_pool(n_cells, plan=None, seed=0, seed_base=SEED_BASE):
    """``n_cells`` admissible Voronoi cells of the fragment families' solids, shuffled: list of (name, v, f).

    Round r breaks each of ``FRAGMENT_SOLIDS`` once per ``(cells, impact)`` of ``plan`` with fracture
    seed ``seed_base + r``; rounds are added until the pool holds ``n_cells``, then a permutation
    seeded by ``seed`` orders it and the first ``n_cells`` are returned.
    """
    plan = default_plan() if plan is None else tuple(plan)
    if n_cells < 1:
        raise ValueError(f"n_cells must be >= 1, got {n_cells}")
    pool = []
    r = 0
    while len(pool) < n_cells:
        for kind in FRAGMENT_SOLIDS:
            for n, impact in plan:
                cells, kept = fracture_cells(kind, n, seed_base + r, bool(impact))
                pool += [(f"{kind}-n{n}-seed{seed_base + r}-impact{impact}-cell{c}", *cells[c]) for c in kept]
        r += 1
    order = np.random.default_rng([seed, 7]).permutation(len(pool))[:n_cells]
    return [pool[i] for i in order]


def describe_entries(pool):
    """:class:`Entries` of a pool of (name, vertices, faces)."""
    names, descs, surfaces, volumes, inertia = [], [], [], [], []
    for name, v, f in pool:
        d = describe(v, f).canonical()
        nv = apply_transform(d.frames[0].T, np.asarray(v, dtype=np.float64))
        mass = surface_mass_properties(nv, f)
        names.append(name)
        descs.append(d)
        surfaces.append((nv, np.asarray(f, dtype=np.int64)))
        volumes.append(mass.volume)
        inertia.append(mass.inertia)
    return Entries(names, descs, surfaces, np.asarray(volumes), np.asarray(inertia))


def stretches(entries, moments):
    """Residual stretches ``(N, 3) float64`` from every entry to query moments (ones where there is none)."""
    out = np.ones((len(entries), 3))
    for i, inertia in enumerate(entries.inertia):
        # residual_stretch reads the entry's normalized surface inertia only (shapedb.adapt).
        a = residual_stretch(SimpleNamespace(surface_inertia=inertia), moments)
        if a is not None:
            out[i] = a
    return out


def _percentile(x, q):
    return float(np.percentile(np.asarray(x, dtype=np.float64), q))


class _PairIoU:
    """Fine-grid IoU of (entry, query frame, mapping) pairs of one query, cached."""

    def __init__(self, frames, entries, a, n):
        self.frames, self.entries, self.a, self.n = frames, entries, a, n
        self.cache = {}

    def __call__(self, row, fr, stretched):
        key = (row, fr, bool(stretched))
        if key not in self.cache:
            v, f = self.entries.surfaces[row]
            if stretched:
                v = v * self.a[row]
            one = StackedSurfaces([(v, f)], [self.entries.volumes[row]])
            self.cache[key] = float(iou_against(*self.frames[fr], one, n=self.n)[0])
        return self.cache[key]


def query_coverage(q, entries, sizes, iou_n=64, coarse_n=16):
    """Per database size, the nearest entry's adapted IoU and the oracle's, for one query.

    Parameters
    ----------
    q : bench.queries.Query
    entries : Entries
    sizes : sequence of int, each <= len(entries)
    iou_n, coarse_n : int, cells per axis of the fine and the coarse (oracle pass) IoU grid

    Returns
    -------
    list of dict per size: ``served`` (the adapted answer's IoU), ``similarity``, ``stretched``
    (the nearest with its stretch always applied), ``oracle``, ``distance``, ``stretch``
    (max |log a|), ``too_large``, ``too_far``, ``applied``, ``entry``
    """
    dq = describe(q.vertices, q.faces)
    frames = []
    for fr in dq.frames:
        v = apply_transform(fr.T, np.asarray(q.vertices, dtype=np.float64))
        frames.append((v, q.faces, surface_mass_properties(v, q.faces).volume))
    hits = [distance(dq, e) for e in entries.descriptors]
    dist = np.array([h[0] for h in hits])
    frame_of = np.array([h[1] for h in hits], dtype=np.int64)
    a = stretches(entries, dq.moments)
    magnitude = np.array([stretch_magnitude(x) for x in a])
    too_large = magnitude > MAX_LOG_STRETCH
    oracle_a = np.where(too_large[:, None], 1.0, a)
    stacked = StackedSurfaces([(v * s, f) for (v, f), s in zip(entries.surfaces, oracle_a)], entries.volumes)
    coarse = np.array([iou_against(*fr, stacked, n=coarse_n) for fr in frames])  # (F, N)
    fine = _PairIoU(frames, entries, a, iou_n)
    out = []
    for n in sizes:
        row = int(np.argmin(dist[:n]))
        fr = int(frame_of[row])
        far = bool(dist[row] > MAX_DISTANCE[KIND])
        big = bool(too_large[row])
        applied = not (far or big or np.all(a[row] == 1.0))
        similarity = fine(row, fr, False)
        stretched = fine(row, fr, True)
        best = np.argsort(-coarse[:, :n], axis=None, kind="stable")[:REFINE]
        pairs = {(int(r), int(f)) for f, r in zip(*np.unravel_index(best, (len(frames), n)))} | {(row, fr)}
        oracle = max(max(fine(r, f, False), -1.0 if too_large[r] else fine(r, f, True)) for r, f in pairs)
        out.append({"size": int(n), "entry": entries.names[row], "distance": float(dist[row]),
                    "stretch": float(magnitude[row]), "too_large": big, "too_far": far, "applied": applied,
                    "served": stretched if applied else similarity, "similarity": similarity,
                    "stretched": stretched, "oracle": oracle})
    return out


def summarize(per_query, sizes):
    """One row per size: medians and percentiles over the queries (list of dict)."""
    rows = []
    for k, n in enumerate(sizes):
        recs = [r[k] for r in per_query]
        col = {key: [r[key] for r in recs] for key in ("served", "similarity", "stretched", "oracle", "distance")}
        rows.append({
            "size": int(n), "queries": len(recs),
            "served_median": _percentile(col["served"], 50), "served_p10": _percentile(col["served"], 10),
            "served_p90": _percentile(col["served"], 90),
            "similarity_median": _percentile(col["similarity"], 50),
            "stretched_median": _percentile(col["stretched"], 50),
            "oracle_median": _percentile(col["oracle"], 50), "oracle_p10": _percentile(col["oracle"], 10),
            "oracle_p90": _percentile(col["oracle"], 90),
            "distance_median": _percentile(col["distance"], 50),
            "too_large": float(np.mean([r["too_large"] for r in recs])),
            "too_far": float(np.mean([r["too_far"] for r in recs])),
            "applied": float(np.mean([r["applied"] for r in recs])),
        })
    return rows


def fit_size(sizes, medians, target=TARGET):
    """Where a median IoU reaches ``target``: fit ``1 - IoU = c N^-b`` (least squares in log-log).

    Returns
    -------
    dict: ``b`` and ``c`` of the fit; ``reached`` (the smallest measured size at or above target, or None);
    ``n_target`` (the fit's N at the target, float; inf when the fit does not decrease)
    """
    n = np.asarray(sizes, dtype=np.float64)
    m = np.asarray(medians, dtype=np.float64)
    if n.shape != m.shape or n.size < 2:
        raise ValueError(f"sizes and medians must be two or more values of one shape, got {n.shape}, {m.shape}")
    reached = next((int(s) for s, x in zip(sizes, m) if x >= target), None)
    gap = np.clip(1.0 - m, 1e-6, None)
    slope, intercept = np.polyfit(np.log(n), np.log(gap), 1)
    b, c = -float(slope), float(math.exp(intercept))
    n_target = (c / (1.0 - target)) ** (1.0 / b) if b > 0 else math.inf
    return {"b": b, "c": c, "reached": reached, "n_target": float(n_target)}


def build_minutes(n_entries, cpu_per_entry=CPU_S_PER_ENTRY, workers=BUILD_WORKERS):
    """Wall minutes to build ``n_entries`` on ``workers`` cores at ``cpu_per_entry`` CPU seconds each."""
    return n_entries * cpu_per_entry / workers / 60.0


def pool_queries(n, plan=None, seed=0):
    """``n`` in-distribution queries: cells of the database's solids and plan, other fracture seeds.

    Returns
    -------
    list of bench.queries.Query (set ``pool``, kind the solid, in the solid's frame)
    """
    return [Query(f"pool-{i:03d}", "pool", name.split("-")[0], v, f, {"cell": name})
            for i, (name, v, f) in enumerate(fragment_pool(n, plan, seed + 1, POOL_QUERY_SEED_BASE))]


def run(sizes=SIZES, n_queries=30, seed=0, plan=None, iou_n=64, coarse_n=16, progress=None,
        query_source="fragments"):
    """The measurement: dict with ``rows`` (:func:`summarize`), ``per_query``, ``fit`` and timings."""
    sizes = sorted({int(s) for s in sizes})
    if not sizes or sizes[0] < 1:
        raise ValueError(f"sizes must be positive, got {sizes}")
    if query_source not in QUERY_SOURCES:
        raise ValueError(f"query_source must be one of {QUERY_SOURCES}, got {query_source!r}")
    t0 = time.time()
    pool = fragment_pool(sizes[-1], plan, seed)
    t1 = time.time()
    entries = describe_entries(pool)
    t2 = time.time()
    queries = fragment_queries(n_queries, seed) if query_source == "fragments" else pool_queries(n_queries, plan,
                                                                                                 seed)
    per_query = []
    for i, q in enumerate(queries):
        per_query.append(query_coverage(q, entries, sizes, iou_n, coarse_n))
        if progress:
            last = per_query[-1][-1]
            progress(f"  {i + 1}/{len(queries)} {q.qid} ({q.kind}): N={sizes[-1]} served {last['served']:.3f}, "
                     f"oracle {last['oracle']:.3f}, distance {last['distance']:.3f}")
    t3 = time.time()
    rows = summarize(per_query, sizes)
    fit = fit_size(sizes, [r["served_median"] for r in rows]) if len(sizes) > 1 else None
    fit_oracle = fit_size(sizes, [r["oracle_median"] for r in rows]) if len(sizes) > 1 else None
    return {"rows": rows, "per_query": per_query, "fit": fit, "fit_oracle": fit_oracle,
            "plan": list(plan or default_plan()), "seconds": {"fracture": t1 - t0, "describe": t2 - t1,
                                                              "queries": t3 - t2, "total": t3 - t0}}


def format_table(rows):
    """The per-size table as Markdown (str)."""
    head = ("| entries | adapted IoU med / p10 / p90 | similarity med | stretch always med | "
            "oracle med / p10 / p90 | distance med | stretch applied / too large / too far |")
    lines = [head, "|" + "---:|" * 7]
    for r in rows:
        lines.append(
            f"| {r['size']:,} | {r['served_median']:.3f} / {r['served_p10']:.3f} / {r['served_p90']:.3f} | "
            f"{r['similarity_median']:.3f} | {r['stretched_median']:.3f} | "
            f"{r['oracle_median']:.3f} / {r['oracle_p10']:.3f} / {r['oracle_p90']:.3f} | "
            f"{r['distance_median']:.3f} | {r['applied']:.0%} / {r['too_large']:.0%} / {r['too_far']:.0%} |")
    return "\n".join(lines)


def format_fit(label, fit):
    """One sentence on where a median reaches the target (str)."""
    if fit is None:
        return f"{label}: one size only, no fit"
    head = f"{label}: 1 - IoU = {fit['c']:.3g} N^-{fit['b']:.3g}"
    if fit["reached"] is not None:
        return f"{head}; at or above {TARGET} from N = {fit['reached']:,} (measured)"
    if not math.isfinite(fit["n_target"]):
        return f"{head}; the gap does not shrink with N: no extrapolation"
    return (f"{head}; reaches {TARGET} at N ~ {fit['n_target']:,.0f} (extrapolated), "
            f"{build_minutes(fit['n_target']):,.0f} min of build on {BUILD_WORKERS} cores at "
            f"{CPU_S_PER_ENTRY} CPU s per entry")


def _uptime():
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        return "(uptime unavailable)"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), help="database sizes (fragment entries)")
    ap.add_argument("--queries", type=int, default=30, help="held-out fragments (bench.queries.fragment_queries)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the queries and of the pool's order")
    ap.add_argument("--plan", type=parse_plan, default=None,
                    help="fractures per solid and round, 'cells:impact,...' (default: the demo preset's)")
    ap.add_argument("--queries-from", choices=QUERY_SOURCES, default="fragments",
                    help="held-out fragments (default) or in-distribution cells of the database's own generators")
    ap.add_argument("--quick", action="store_true", help="IoU grids 32 / 8 instead of 64 / 16")
    args = ap.parse_args(argv)
    iou_n, coarse_n = (32, 8) if args.quick else (64, 16)
    print("command: " + " ".join(shlex.quote(a) for a in [sys.executable, *sys.argv]))
    print(f"machine: {platform.node()}, {os.cpu_count()} cores; before: {_uptime()}")
    res = run(args.sizes, args.queries, args.seed, args.plan, iou_n, coarse_n, progress=print,
              query_source=args.queries_from)
    print(f"after: {_uptime()}")
    plan = ", ".join(f"{n}:{i}" for n, i in res["plan"])
    s = res["seconds"]
    print(f"plan (cells:impact per solid and round): {plan}; IoU grid {iou_n}^3, oracle pass {coarse_n}^3; "
          f"{args.queries} queries ({args.queries_from}); fracture {s['fracture']:.0f} s, "
          f"describe {s['describe']:.0f} s, queries {s['queries']:.0f} s, total {s['total']:.0f} s")
    print(format_table(res["rows"]))
    print(format_fit("adapted IoU median", res["fit"]))
    print(format_fit("oracle median", res["fit_oracle"]))
    return res


if __name__ == "__main__":
    main()
