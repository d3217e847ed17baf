"""Evaluation of a shapedb database: physics against a converged ground truth, geometry, search, timing.

Usage::

    python bench/evaluate.py --db DIR [--queries N] [--quick] [--out docs/evaluation] [--gt-cache DIR]
    python bench/evaluate.py --gt-only --preset demo [--queries N]   # ground truth alone, no database

For each query of the seeded sets of ``bench/queries.py`` (in-family off
grid, fragments, out-of-family, real meshes) and each descriptor variant
(``bench/eval_descriptors.py``):

- physics: the retrieved entry's payload in the query's frame (similarity,
  and affine when the SDK offers it) against the converged ground truth of
  ``bench/ground_truth.py`` (exact inertia; quadratic tets on finer meshes
  than the builder's, two resolutions within 1 %): inertia error, first-6
  frequency error in % and cents (``bench/eval_physics.py``); the answer's
  own (query) inertia when the SDK computes it;
- geometry: volumetric IoU between the normalized query and the entry
  (search quality), and between the query and the entry adapted onto it in
  the query's frame (``bench/eval_iou.py``);
- topology: query genus vs entry genus, convex queries answered by holed
  entries (``bench/eval_topology.py``);
- search quality: the oracle is the entry (and query frame) of largest IoU
  over ALL entries; regret = oracle IoU - retrieved IoU;
- exactness: ``VoxelIndex`` exact mode and paper mode (r = 6) against brute force;
- timing: the builder's pipeline on a few queries per set (the online
  computation a lookup saves) vs the lookup, in process and over HTTP; search
  time vs database size (``bench/eval_timing.py``).

The ground truth is cached per query and resolution (``--gt-cache``), so a
stopped run resumes and a second run reuses it. Writes ``report.md``,
``results.json`` and PNG plots into ``--out`` (``bench/eval_report.py``).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench import eval_report  # noqa: E402
from bench.eval_descriptors import DEFAULT, EntryTable, Variant, all_variants, describe_query, entry_solid  # noqa: E402
from bench.eval_iou import StackedSurfaces, analytic_check, iou_against  # noqa: E402
from bench.eval_physics import (  # noqa: E402
    adapt_modes,
    build_options,
    errors,
    gt_settings,
    inertia_errors,
    lookup_summary,
    online_timings,
)
from bench.eval_timing import (  # noqa: E402
    LocalServer,
    lookup_http,
    lookup_in_process,
    search_time_vs_size,
)
from bench.eval_topology import mismatch, topology  # noqa: E402
from bench.ground_truth import default_cache_dir, ground_truths  # noqa: E402
from bench.queries import SETS, db_families, query_sets  # noqa: E402
from service.index import PAPER_RADIUS, VoxelIndex  # noqa: E402
from shapedb.geometry import prepare_solid  # noqa: E402
from shapedb.geometry.descriptor import solid_genus  # noqa: E402
from shapedb.payload import decode_physics  # noqa: E402
from store.reader import DatabaseReader  # noqa: E402

WITHIN = 0.01
"""A retrieved entry is 'within 1 %' of the oracle when IoU >= (1 - WITHIN) x oracle IoU."""
ORACLE_CANDIDATES = 8
"""(entry, frame) pairs refined at the fine IoU grid after the coarse pass over all entries."""


def _transform(T, v):
    return v @ T[:3, :3].T + T[:3, 3]


class Entries:
    """Every entry of a database: ids, payload blobs' normalized surfaces, descriptor records, topology."""

    def __init__(self, reader):
        self.ids, self.records, self.solids = [], [], []
        for entry_id, rec in reader.iter_descriptors():
            self.ids.append(int(entry_id))
            self.records.append(rec)
            self.solids.append(entry_solid(decode_physics(reader.payload_bytes(entry_id))))
        self.ids = np.asarray(self.ids, dtype=np.int64)
        self.volumes = np.array([s.mass.volume for s in self.solids])
        self.stacked = StackedSurfaces([(s.vertices, s.faces) for s in self.solids], self.volumes)
        self._topology = {}

    def topology(self, row):
        """:func:`bench.eval_topology.topology` of an entry's surface (cached)."""
        if row not in self._topology:
            s = self.solids[row]
            self._topology[row] = topology(s.vertices, s.faces)
        return self._topology[row]


def query_mass_of(vertices, faces):
    """The query's own mass properties as the SDK hands them back with an answer (unit density), or None.

    None when the SDK has no ``shapedb.geometry.query_mass``.
    """
    try:
        from shapedb.geometry import describe, query_mass
    except ImportError:
        return None
    return query_mass(describe(vertices, faces))


def adapted_iou(q_vertices, q_faces, q_volume, summary, n):
    """IoU of the entry adapted onto the query (its surface in the query's frame) against the query."""
    v, f = summary.surface
    vol = prepare_solid(v, f, open_mesh="reject").mass.volume
    return float(iou_against(q_vertices, q_faces, q_volume, StackedSurfaces([(v, f)], [vol]), n=n)[0])


def physics_of(blob, T, moments, q, gt, iou_n, match=None):
    """Errors, adapted IoU and stretch of one entry's payload per adaptation: dict adapt -> dict.

    moments : (3,) float64, the query's normalized principal moments (for the affine adaptation)
    match : (kind, distance, query genus) of the answer, for the adaptation's distance and topology
        guards; None for the oracle (an entry no search returned has no distance)
    """
    out = {}
    for adapt in adapt_modes():
        summ = lookup_summary(blob, T, gt.mass["volume"], adapt, moments, match)
        rec = {"errors": errors(summ, gt), "iou": adapted_iou(q.vertices, q.faces, gt.mass["volume"], summ, iou_n)}
        if summ.stretch is not None:
            rec["stretch"] = summ.stretch
        out[adapt] = rec
    return out


def evaluate_query(q, gt, entries, table, variants, indexes, reader, iou_n, coarse_n):
    """All per-variant figures of one query: dict."""
    solid = prepare_solid(q.vertices, q.faces)
    descs, Ts = describe_query(solid, variants)
    normalized = [(_transform(T, solid.vertices), solid.faces, solid.mass.volume * float(np.linalg.det(T[:3, :3])))
                  for T in Ts]
    # Oracle: coarse IoU over all entries and frames, then the best candidates refined.
    coarse = np.array([iou_against(v, f, vol, entries.stacked, n=coarse_n) for v, f, vol in normalized])
    order = np.argsort(-coarse, axis=None, kind="stable")[:ORACLE_CANDIDATES]
    pairs = {(int(r), int(fr)) for fr, r in zip(*np.unravel_index(order, coarse.shape))}
    hits = {}
    q_genus = solid_genus(solid)
    for var in variants:
        row, dist, fr = table.search(var, descs[var.label], genus=q_genus)
        hits[var.label] = (row, dist, fr)
        pairs.add((row, fr))
    fine = {}
    for fr in sorted({p[1] for p in pairs}):
        rows = sorted(p[0] for p in pairs if p[1] == fr)
        v, f, vol = normalized[fr]
        for r, x in zip(rows, iou_against(v, f, vol, entries.stacked, ids=rows, n=iou_n)):
            fine[(r, fr)] = float(x)
    (o_row, o_fr), o_iou = max(fine.items(), key=lambda kv: (kv[1], -kv[0][0], -kv[0][1]))
    q_topo = topology(q.vertices, q.faces)
    out = {"qid": q.qid, "set": q.set, "kind": q.kind, "n_frames": len(Ts), "faces": int(len(q.faces)),
           "topology": q_topo,
           "oracle": {"entry_id": int(entries.ids[o_row]), "frame": o_fr, "iou": o_iou,
                      "coarse_best": float(coarse.max())},
           "gt_ok": gt.ok, "gt_converged": gt.converged, "gt_reason": gt.reason, "variants": {}}
    qm = query_mass_of(q.vertices, q.faces)
    if qm is not None:
        tensor, principal = inertia_errors(np.asarray(qm.inertia) * gt.mass["mass"] / gt.mass["volume"],
                                           gt.mass["inertia"])
        out["query_mass"] = {"inertia_tensor": tensor, "inertia": principal,
                             "volume": abs(float(qm.volume) / gt.mass["volume"] - 1.0)}
    moments = np.asarray(descs["moment"][0], dtype=np.float64)
    out["oracle"]["physics"] = physics_of(reader.payload_bytes(int(entries.ids[o_row])), Ts[o_fr], moments, q, gt,
                                          iou_n)
    default = Variant(*DEFAULT).label
    for var in variants:
        row, dist, fr = hits[var.label]
        iou = fine[(row, fr)]
        rec = {"entry_id": int(entries.ids[row]), "distance": dist, "frame": fr, "iou": iou,
               "regret": o_iou - iou, "is_oracle": row == o_row, "within": iou >= (1 - WITHIN) * o_iou,
               "within5": iou >= 0.95 * o_iou, **mismatch(q_topo, entries.topology(row)),
               "entry_genus": entries.topology(row)["genus"]}
        blob = reader.payload_bytes(int(entries.ids[row]))
        if var.label == default:
            rec["physics"] = physics_of(blob, Ts[fr], moments, q, gt, iou_n, match=(var.kind, dist, q_genus))
            rec["errors"] = rec["physics"]["similarity"]["errors"]
        else:
            rec["errors"] = errors(lookup_summary(blob, Ts[fr], gt.mass["volume"]), gt)
        if var.label in indexes:
            frames = descs[var.label]
            ex = indexes[var.label].search(frames, k=1, mode="exact", genus=q_genus)[0]
            pa = indexes[var.label].search(frames, k=1, mode="paper", radius=PAPER_RADIUS, genus=q_genus)
            rec["exact_agrees"] = bool(int(ex.entry_id) == row and ex.distance == dist)
            rec["paper_hit"] = bool(len(pa) > 0 and int(pa[0].entry_id) == row)
            rec["paper_distance_excess"] = float(pa[0].distance - dist) if len(pa) else float("inf")
        out["variants"][var.label] = rec
    return out


def _logger(args, t_start, phases):
    def log(msg):
        now = time.time()
        if not msg.startswith("  "):
            phases[msg.split(";")[0][:40]] = now
        if not args.silent:
            print(f"[{now - t_start:7.1f} s] {msg}", flush=True)
    return log


def _sets_for(args, manifest):
    families, k = db_families(manifest)
    n_per_set = args.queries if args.queries is not None else (3 if args.quick else 20)
    n_diag = args.on_grid if args.on_grid is not None else (1 if args.quick else n_per_set)
    sets = query_sets(families, k, n_per_set, args.seed, diagnostic=n_diag)
    queries = [q for name, qs in sets.items() if not args.sets or name in args.sets for q in qs]
    return families, k, n_per_set, n_diag, queries


def gt_summary(gts):
    """JSON-able per-query ground-truth records (settings-independent fields only)."""
    out = []
    for g in gts:
        d = g.to_dict()
        d["levels"] = [{k: r[k] for k in ("fac", "ok", "reason", "tets", "tet_vertices", "tet_volume", "seconds",
                                          "freqs")} for r in g.levels]
        d["compute_s"] = float(sum(r["seconds"] for r in g.levels))
        out.append(d)
    return out


def run_gt_only(args):
    """Compute (and cache) the ground truth of the query sets of a preset; no database needed."""
    from builder.manifest import families_summary

    t_start = time.time()
    log = _logger(args, t_start, {})
    manifest = {"name": args.preset, "families": families_summary(args.preset)}
    settings = gt_settings(build_options(manifest), args.gt_levels, args.gt_order)
    *_, queries = _sets_for(args, manifest)
    log(f"{len(queries)} queries of the {args.preset} preset; ground truth {settings.levels}, P{settings.order}, "
        f"cache {args.gt_cache or '(none)'}")
    gts = ground_truths(queries, settings, args.gt_cache or None, workers=args.gt_workers, progress=log)
    secs = [sum(r["seconds"] for r in g.levels) for g in gts]
    log(f"done: {sum(g.converged for g in gts)}/{len(gts)} converged; "
        f"compute per query median {np.median(secs):.0f} s, "
        f"max {np.max(secs):.0f} s, total {np.sum(secs):.0f} s")
    return {"ground_truth": gt_summary(gts), "settings": settings, "wall_s": time.time() - t_start}


def run(args):
    if args.gt_only:
        return run_gt_only(args)
    t_start = time.time()
    os.makedirs(args.out, exist_ok=True)
    reader = DatabaseReader(args.db)
    manifest = reader.manifest
    iou_n, coarse_n = (32, 16) if args.quick else (64, 32)
    variants = all_variants()
    phases = {}
    log = _logger(args, t_start, phases)

    log(f"loading {manifest.get('entries')} entries of {args.db}")
    entries = Entries(reader)
    table = EntryTable(entries.ids, entries.solids, entries.records, variants,
                       check_sample=10 if args.quick else 60, seed=args.seed, workers=args.workers,
                       cache=args.cache or None, cache_key=str(manifest.get("checksum")))
    indexes = {}
    for var in variants:
        if var.kind == "moment":
            continue
        a = table.arrays[var.label]
        indexes[var.label] = VoxelIndex(a["bits"], var.grid, a["centroids"], a["offsets"], genus=table.genus)

    families, k, n_per_set, n_diag, queries = _sets_for(args, manifest)
    options = build_options(manifest)
    settings = gt_settings(options, args.gt_levels, args.gt_order)
    log(f"{len(queries)} queries; converged ground truth {settings.levels} P{settings.order} "
        f"({args.gt_workers} workers, cache {args.gt_cache or '(none)'})")
    t = time.time()
    gts = ground_truths(queries, settings, args.gt_cache or None, workers=args.gt_workers, progress=log)
    gt_wall = time.time() - t

    n_online = args.online if args.online is not None else (1 if args.quick else 3)
    log(f"online computation (builder pipeline) on {n_online} queries per set, for timing")
    online = {}
    for s in (*SETS, "on_grid"):
        for q in [q for q in queries if q.set == s][:n_online]:
            online[q.qid] = online_timings(q.qid, q.vertices, q.faces, options)

    log("per-query evaluation")
    per_query = []
    for i, (q, gt) in enumerate(zip(queries, gts)):
        per_query.append(evaluate_query(q, gt, entries, table, variants, indexes, reader, iou_n, coarse_n))
        log(f"  {i + 1}/{len(queries)} {q.qid} {q.kind}: oracle IoU {per_query[-1]['oracle']['iou']:.3f}, "
            f"default IoU {per_query[-1]['variants'][Variant(*DEFAULT).label]['iou']:.3f}")

    load_before = os.getloadavg()
    log("timing the lookup in process")
    from service.indexes import build_indexes

    svc = build_indexes(reader)["improved_voxel/surface"]
    repeats = 2 if args.quick else 3
    for q, rec in zip(queries, per_query):
        rec["lookup"] = lookup_in_process(q.vertices, q.faces, svc, reader,
                                          int(manifest.get("grid", 10)), repeats)
    c_describe = time_c_describe(queries, per_query, repeats)
    http = {"available": False, "reason": ""}
    if args.url or not args.no_http:
        http = time_http(args, queries, per_query, repeats)

    log("search time vs database size")
    frag = [q for q in queries if q.set == "fragment"]
    frag_frames = [describe_query(prepare_solid(q.vertices, q.faces), [Variant(*DEFAULT)])[0][
        Variant(*DEFAULT).label] for q in frag]
    a = table.arrays[Variant(*DEFAULT).label]
    n = len(entries.ids)
    sizes = sorted({s for s in ([10, n // 4, n // 2, n, 4 * n] if args.quick else
                                [50, 100, n // 4, n // 2, n, 2000, 4500, 10000, 30000]) if s >= 1})
    scaling = search_time_vs_size(a["bits"], a["centroids"], a["offsets"], 10, frag_frames, sizes,
                                  seed=args.seed, repeats=repeats)
    lk = [r["lookup"] for r in per_query if r["set"] == "fragment"]
    const = {"describe": float(np.median([x["describe"] for x in lk])) if lk else float("nan"),
             "payload": float(np.median([x["payload"] for x in lk])) if lk else float("nan"),
             "c_describe": float(np.median([x["c_describe"] for x in lk])) if lk and "c_describe" in lk[0]
             else float("nan")}

    results = {
        "command": "python bench/evaluate.py " + " ".join(sys.argv[1:] if args.argv is None else args.argv),
        "on_grid_queries": n_diag,
        "db": os.path.abspath(args.db), "db_name": manifest.get("name"), "entries": int(n),
        "families": families, "preset_k": k, "queries_per_set": n_per_set, "seed": args.seed,
        "quick": bool(args.quick), "iou_grid": iou_n, "iou_coarse_grid": coarse_n,
        "iou_check": analytic_check(n=iou_n, seed=args.seed),
        "stored_mismatch": table.stored_mismatch, "stored_checked": table.stored_checked,
        "variants": [v.label for v in variants], "default": Variant(*DEFAULT).label,
        "adapt_modes": list(adapt_modes()),
        "gt_settings": {"levels": list(settings.levels), "epsilon": settings.epsilon, "order": settings.order,
                        "n_freq": settings.n_freq, "tol": settings.tol,
                        "builder_edge_length_fac": settings.builder_edge_length_fac,
                        "material": settings.material.name},
        "ground_truth_wall_s": gt_wall, "workers": args.workers, "gt_workers": args.gt_workers,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "queries": per_query,
        "ground_truth": gt_summary(gts),
        "online": list(online.values()),
        "load_average_at_timing": list(load_before),
        "c_describe": c_describe,
        "http": http, "scaling": scaling, "scaling_constant_s": const,
        "runtime_s": None,
    }
    results["runtime_s"] = time.time() - t_start
    marks = sorted(phases.items(), key=lambda kv: kv[1]) + [("end", time.time())]
    results["phase_s"] = {a[0]: b[1] - a[1] for a, b in zip(marks[:-1], marks[1:])}
    paths = eval_report.write_all(results, args.out)
    reader.close()
    log("wrote " + ", ".join(paths))
    return results


def time_c_describe(queries, per_query, repeats):
    """Time the C client's describe on every query when its library is built (``bench/eval_cdescribe.py``)."""
    from bench.eval_cdescribe import CDescribe, library_path

    path = library_path()
    if path is None:
        return {"available": False, "reason": "no built clients/c library (set SHAPEDB_C_LIB)"}
    try:
        c = CDescribe(path)
    except OSError as exc:
        return {"available": False, "reason": f"{path}: {exc}"}
    agree = 0
    for q, rec in zip(queries, per_query):
        t, (status, bits, _) = c.time(q.vertices, q.faces, repeats)
        from shapedb.geometry import describe

        py = describe(q.vertices, q.faces).frames[0].bits
        same = status == 0 and bits is not None and np.array_equal(bits, py)
        agree += same
        rec["lookup"]["c_describe"] = t
        rec["lookup"]["c_total"] = t + rec["lookup"]["search"] + rec["lookup"]["payload"]
    c.close()
    return {"available": True, "library": path, "bits_agree": agree, "queries": len(queries)}


def time_http(args, queries, per_query, repeats):
    """Time Client.match on every query against --url or a local ``shapedb serve``."""
    from shapedb.client import Client

    def measure(url):
        with Client(url) as client:
            for q, rec in zip(queries, per_query):
                rec["http"] = lookup_http(client, q.vertices, q.faces, repeats)
        return {"available": True, "url": url, "reason": ""}

    if args.url:
        return measure(args.url)
    log_path = os.path.join(tempfile.gettempdir(), f"shapedb-eval-serve-{os.getpid()}.log")
    with LocalServer(args.db, log_path) as srv:
        if srv.url is None:
            return {"available": False, "reason": srv.error}
        return measure(srv.url)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", help="database directory (required unless --gt-only)")
    ap.add_argument("--queries", type=int, default=None, help="queries per set (default 20, 3 with --quick)")
    ap.add_argument("--quick", action="store_true", help="small grids and sizes (CI smoke test)")
    ap.add_argument("--out", default="docs/evaluation")
    ap.add_argument("--url", help="time HTTP against this running service instead of starting one")
    ap.add_argument("--no-http", action="store_true", help="skip the HTTP timing (unless --url)")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                    help="processes for the entry descriptors")
    ap.add_argument("--gt-workers", type=int, default=1,
                    help="processes for the ground truth (default 1: each P2 solve holds a large factorization)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", default=os.path.join(tempfile.gettempdir(), "shapedb-eval-cache"),
                    help="directory for the entries' computed descriptors, keyed by the database checksum "
                         "('' disables)")
    ap.add_argument("--gt-cache", default=default_cache_dir(),
                    help="directory of the cached ground truth, per query and resolution (default "
                         "$SHAPEDB_EVAL_CACHE or ~/.cache/shapedb-eval; '' disables)")
    ap.add_argument("--gt-levels", type=float, nargs="+", default=None,
                    help="fTetWild edge lengths of the ground truth, coarse to fine (default "
                         "bench.ground_truth.GTSettings.levels)")
    ap.add_argument("--gt-only", action="store_true",
                    help="compute and cache the ground truth of the query sets of --preset, then stop")
    ap.add_argument("--preset", default="demo", help="preset whose query sets --gt-only computes")
    ap.add_argument("--gt-order", type=int, default=2, choices=(1, 2),
                    help="element order of the ground truth (default 2; 1 only to test the harness quickly)")
    ap.add_argument("--sets", nargs="+", default=None, choices=(*SETS, "on_grid"),
                    help="evaluate only these query sets (default: all)")
    ap.add_argument("--online", type=int, default=None,
                    help="queries per set timed through the builder's pipeline (default 3, 1 with --quick)")
    ap.add_argument("--on-grid", type=int, default=None,
                    help="queries of the on-grid diagnostic set (default: --queries; 1 with --quick)")
    ap.add_argument("--silent", action="store_true")
    args = ap.parse_args(argv)
    if not args.gt_only and not args.db:
        ap.error("--db is required (or --gt-only)")
    args.argv = None if argv is None else list(argv)
    return args


def main(argv=None):
    run(parse_args(argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
