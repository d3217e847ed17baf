"""Markdown report and JSON results of ``bench/evaluate.py`` (the plots are ``bench/eval_plots.py``'s).

:func:`render` joins one renderer per section of ``docs/evaluation/report.md``;
the figures come from :mod:`bench.eval_stats`.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from bench.eval_plots import write_plots
from bench.eval_stats import (
    DIAGNOSTIC,
    FREQ_MEDIAN_TARGET,
    INERTIA_TARGET,
    IOU_MEDIAN_TARGET,
    SETS,
    answer_stats,
    finite,
    lookup_by_stretch,
    mean,
    median,
    oracle_stats,
    sets_present,
    timing_stats,
    variant_stats,
)


def _f(x, pct=False, digits=3):
    """A figure as report text: a percentage with ``pct``, else ``digits`` significant digits; "n/a" if not finite."""
    if x is None or (isinstance(x, float) and (math.isnan(x) or math.isinf(x))):
        return "n/a"
    return f"{100 * x:.1f}%" if pct else f"{x:.{digits}g}"



def _yes(ok):
    return "n/a" if ok is None else ("yes" if ok else "NO")


def _met(value, goal, below=True):
    """"yes" / "NO" for value <= goal (or >= when not below); "n/a" without a goal or a finite value."""
    if goal is None or value is None or not math.isfinite(value):
        return "n/a"
    return _yes(value <= goal if below else value >= goal)


def _header(results):
    q = results["quick"]
    return [
        "# shapedb evaluation\n",
        f"Database `{results['db_name']}` ({results['entries']} entries, in-family families "
        f"{', '.join(results['families'])}, preset k = {results['preset_k']}); {len(results['queries'])} queries "
        f"({results['queries_per_set']} per set, seed {results['seed']})"
        f"{' — QUICK MODE (smoke test, coarse grids)' if q else ''}. "
        f"Machine: {results['machine']['cpus']} CPUs, Python {results['machine']['python']}. "
        f"Run time {results['runtime_s']:.0f} s, of which ground truth {results['ground_truth_wall_s']:.0f} s "
        f"(cached levels are not recomputed). Produced by `{results.get('command', 'python bench/evaluate.py')}`; "
        "raw figures in `results.json`.\n",
        "The paper (Glondu et al. 2011, section 7) names as future work \"a measurement of the physical "
        "correctness\" and \"a metric to measure the performances of the similarity search\"; this is both.\n",
    ]


def _target_rows(results, s):
    """(target, goal, measured, met) rows of one set."""
    modes = results.get("adapt_modes", ["similarity"])
    sim = answer_stats(results, s, "similarity")
    aff = answer_stats(results, s, "affine") if "affine" in modes else None
    best = aff or sim
    name = "affine" if aff else "similarity"
    st = variant_stats(results, s, results["default"])
    own = best["own_inertia_max"]
    entry_max = max((q["variants"][results["default"]]["physics"][name]["errors"]["inertia_tensor"]
                     for q in results["queries"] if q["set"] == s), default=float("nan"))
    rows = [("inertia-tensor error of the answer's own (query) inertia, max", "<= 0.5%", _f(own, True),
             _met(own, INERTIA_TARGET)),
            (f"inertia-tensor error of the adapted entry ({name}), median / max", "(beside it)",
             f"{_f(best['inertia_tensor_median'], True)} / {_f(entry_max, True)}", "n/a")]
    goal = FREQ_MEDIAN_TARGET.get(s)
    rows.append((f"first-6 frequency error, median ({name})", f"<= {100 * goal:g}%" if goal else "(none)",
                 f"{_f(best['freq_median'], True)} ({_f(best['cents_median'])} cents)"
                 + (f"; similarity {_f(sim['freq_median'], True)}" if aff else ""),
                 _met(best["freq_median"], goal)))
    rows.append((f"first-6 frequency error, p90 ({name})", "<= similarity's p90",
                 f"{_f(best['freq_p90'], True)} vs {_f(sim['freq_p90'], True)}",
                 _met(best["freq_p90"], sim["freq_p90"]) if aff else "n/a"))
    goal = IOU_MEDIAN_TARGET.get(s)
    rows.append((f"IoU of the adapted entry ({name}), median", f">= {goal}" if goal else "(none)",
                 _f(best["iou_median"]) + (f"; similarity {_f(sim['iou_median'])}" if aff else ""),
                 _met(best["iou_median"], goal, below=False)))
    rows.append(("convex queries answered by a holed entry", "0" if s == "fragment" else "(none)",
                 str(st["holed_for_convex"]), _yes(st["holed_for_convex"] == 0) if s == "fragment" else "n/a"))
    rows.append(("genus of the answer differs from the query's", "(share)", _f(st["genus_mismatch_rate"], True), "n/a"))
    return rows


def _targets(results):
    L = ["## Targets, per set (default descriptor: improved voxel, surface occupancy, grid 10)\n",
         "Physics against the converged ground truth (section *Ground truth*); frequency figures over the "
         "queries whose ground truth converged. *Affine* is the SDK's adaptation onto the query, "
         "*similarity* the paper's mapping (rotation and uniform scale); the affine rows read n/a when the "
         "SDK has no affine adaptation.\n"]
    for s in [x for x in SETS if any(q["set"] == x for q in results["queries"])]:
        n = sum(q["set"] == s for q in results["queries"])
        conv = sum(q["gt_converged"] for q in results["queries"] if q["set"] == s)
        L.append(f"### {s} ({n} queries, {conv} with a converged ground truth)\n")
        L.append("| target | goal | measured | met |\n|---|---|---|---|")
        L.extend(f"| {a} | {b} | {c} | {d} |" for a, b, c, d in _target_rows(results, s))
        L.append("")
    return L


def _physics_tables(results):
    L = ["## Physics of the answer against the ground truth\n",
         "Per set and adaptation, for the default descriptor's answer and for the oracle entry (largest IoU "
         "over all entries). Inertia: relative Frobenius error of the inertia tensor handed back (about its "
         "centre of mass, in the query's frame) and max relative error of the principal moments; frequency: "
         "mean over the first 6 modes of |f - f_gt| / f_gt, and of |1200 log2(f / f_gt)| in cents; IoU: the "
         "entry's surface adapted into the query's frame against the query.\n",
         "*Stretch applied / too large / too far / genus*: queries where the affine adaptation applied its "
         "residual stretch, where it declined one beyond its limit, where it declined because the match's "
         "descriptor distance exceeded its limit, and where it declined because the entry's genus differs from "
         "the query's (`shapedb.adapt`; the oracle has no distance and is not checked for its genus).\n",
         "| set | answer | adaptation | n (GT converged) | inertia tensor med / p90 | principal med / p90 | "
         "freq med / p90 | cents med / p90 | adapted IoU med / p10 | answer's own inertia med | "
         "stretch applied / too large / too far / genus |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in sets_present(results):
        for who in ("default", "oracle"):
            for adapt in ("similarity", "affine"):
                st = answer_stats(results, s, adapt, who)
                if st is None:
                    L.append(f"| {s} | {who} | {adapt} | n/a | n/a | n/a | n/a | n/a | n/a | n/a | n/a |")
                    continue
                L.append(f"| {s} | {who} | {adapt} | {st['n']} ({st['n_converged']}) | "
                         f"{_f(st['inertia_tensor_median'], True)} / {_f(st['inertia_tensor_p90'], True)} | "
                         f"{_f(st['inertia_median'], True)} / {_f(st['inertia_p90'], True)} | "
                         f"{_f(st['freq_median'], True)} / {_f(st['freq_p90'], True)} | "
                         f"{_f(st['cents_median'])} / {_f(st['cents_p90'])} | "
                         f"{_f(st['iou_median'])} / {_f(st['iou_p10'])} | {_f(st['own_inertia_median'], True)} | "
                         + (f"{st['stretch_applied']} / {st['stretch_too_large']} / {st['stretch_too_far']} / "
                            f"{st.get('stretch_topology', 0)} |"
                            if adapt == "affine" else "- |"))
    L.append("")
    return L


def _ground_truth_section(results):
    g = results["gt_settings"]
    gts = results["ground_truth"]
    secs = [x["compute_s"] for x in gts]
    conv = [x for x in gts if x["converged"]]
    L = ["## Ground truth\n",
         f"Independent of the database's build settings (`bench/ground_truth.py`): exact inertia from surface "
         f"integrals of the query mesh (trimesh); frequencies from quadratic tetrahedra (P{g['order']}, "
         f"`builder.modal.modal_analysis(order={g['order']})`) on fTetWild meshes of the query at edge lengths "
         f"{', '.join(str(x) for x in g['levels'])} of the bounding-box diagonal (the database: "
         f"{g['builder_edge_length_fac']}), envelope {g['epsilon']}, material {g['material']}. Two levels are "
         f"solved; converged = their first {g['n_freq']} frequencies agree within {100 * g['tol']:g}%; otherwise "
         "the next level is solved and compared once. The finest level solved is the ground truth.\n",
         f"- converged: {len(conv)}/{len(gts)}; failed: {sum(not x['ok'] for x in gts)}.",
         f"- compute per query (sum of its levels' solve times, {results.get('gt_workers', 1)} worker(s)): "
         f"median {_f(median(secs))} s, max "
         f"{_f(max(secs, default=float('nan')))} s, total {_f(float(np.sum(secs)) if secs else float('nan'))} s.",
         f"- finest-level tets: median {_f(median([x['levels'][-1]['tets'] for x in gts if x['levels']]))}; "
         f"agreement of the last two levels: median {_f(median([x['disagreement'] for x in gts]), True)}.", ""]
    bad = [x for x in gts if not x["converged"]]
    if bad:
        L.append("Unconverged or failed (their frequency errors are left out of the medians; inertia and "
                 "geometry remain):\n")
        L.extend(f"- `{x['qid']}`: {x['reason']}" for x in bad)
        L.append("")
    return L


def _method(results):
    chk = results["iou_check"]
    return [
        "## Method\n",
        "**Queries** (`bench/queries.py`, seeded): *in-family* — members of the database's families with "
        "parameters strictly between the preset's grid points (25–75 % of a log-space grid interval), meshed "
        "with other tessellations than the builder's (uv spheres, other section / subdivision counts), under a "
        "random rotation, translation and log-uniform scale in [0.1, 10]; *fragment* — Voronoi fragments "
        "(`builder/fracture.py`) of a plate, a beam and a ball each broken into 20–100 pieces around an impact "
        "(other solids and seeds than the database's fragment families); *out-of-family* — capsule, cone, star "
        "prism, L-bracket, T-beam, U-channel, cross, hexagonal prism, lathe vase, hemisphere, pyramid, convex "
        "hulls of unions of primitives, posed at random; *real* — CAD and scanned meshes of "
        "`tests/fixtures/meshes` (one random pose each).\n",
        "**Topology** (`bench/eval_topology.py`): genus from the Euler characteristic of the closed surface "
        "(query and entry surface); a query is convex when V / V_hull >= 0.999.\n",
        f"**IoU** (`bench/eval_iou.py`): exact ray-parity point membership of the {results['iou_grid']}^3 "
        f"(jittered) cell centres of the first solid's bounding box; intersection = its volume x fraction of its "
        f"points inside the other; IoU = I / (V_a + V_b - I) with exact volumes. Accuracy against "
        f"{chk['cases']} pairs of analytic boxes under random rotations: max abs error {chk['max_abs']:.2g}, "
        f"mean {chk['mean_abs']:.2g}. Search-quality IoU: both solids in their normalized frames; adapted IoU: "
        "the adapted entry and the query in the query's frame.\n",
        f"**Oracle**: the (entry, query frame) of largest IoU over ALL entries and all admissible query frames: "
        f"a coarse pass ({results['iou_coarse_grid']}^3) over everything, then the best 8 pairs and every "
        f"variant's retrieved pair at the fine grid. Regret = oracle IoU − retrieved IoU; *within 1%* means "
        f"retrieved IoU >= 0.99 x oracle IoU.\n",
        "**Descriptors**: moment, voxel and improved voxel, each with nodes (paper) and surface (ours) "
        "occupancy, grids 8, 10, 16; entry descriptors at grids 8 and 16 are computed in process from the "
        "payloads' normalized surfaces in the entry's own normalized frame, as the builder does "
        "(`bench/eval_descriptors.py`); grid 10 is recomputed, both that way and with the builder's "
        f"`descriptor_record`, for {results['stored_checked']} sampled entries and checked against the stored "
        "records ("
        + ", ".join(f"{k} {v} mismatches" for k, v in results["stored_mismatch"].items())
        + "). Retrieval uses the brute-force references (`service.index.BruteForce*`).\n",
    ]


def _descriptor_tables(results):
    lab = results["default"]
    L = []
    for s in sets_present(results):
        L.append(f"## {s}: every descriptor{' (diagnostic set, not a target)' if s == DIAGNOSTIC else ''}\n")
        if s == DIAGNOSTIC:
            L.append("Database members themselves (parameters ON the grid), re-meshed and posed like the in-family "
                     "queries: what remains is the error of pose, tessellation, descriptor and search, without the "
                     "database's density.\n")
        L.append("Similarity adaptation. | descriptor | median IoU | median regret | p90 regret | = oracle | "
                 "within 1% | within 5% | genus mismatch | principal moments med / p90 | tensor med | "
                 "freq med / p90 | volume med | GT volume med |")
        L[-1] = L[-1].replace("Similarity adaptation. ", "")
        L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for v in results["variants"]:
            st = variant_stats(results, s, v)
            L.append(f"| {v}{' (default)' if v == lab else ''} | {_f(st['iou_median'])} | {_f(st['regret_median'])} | "
                     f"{_f(st['regret_p90'])} | {_f(st['oracle_rate'], True)} | {_f(st['within_rate'], True)} | "
                     f"{_f(st['within5_rate'], True)} | {_f(st['genus_mismatch_rate'], True)} | "
                     f"{_f(st['inertia_median'], True)} / {_f(st['inertia_p90'], True)} | "
                     f"{_f(st['inertia_tensor_median'], True)} | "
                     f"{_f(st['freq_median'], True)} / {_f(st['freq_p90'], True)} | {_f(st['volume_median'], True)} | "
                     f"{_f(st['volume_gt_median'], True)} |")
        o = oracle_stats(results, s)
        L.append(f"| *oracle entry (largest IoU)* | {_f(o['iou_median'])} | 0 | 0 | 100% | 100% | 100% | - | "
                 f"{_f(o['inertia_median'], True)} / {_f(o['inertia_p90'], True)} | "
                 f"{_f(o['inertia_tensor_median'], True)} | "
                 f"{_f(o['freq_median'], True)} / {_f(o['freq_p90'], True)} | {_f(o['volume_median'], True)} | "
                 f"{_f(o['volume_gt_median'], True)} |")
        L.append("")
        L.append("The entries' physics is mapped by the similarity here; the oracle row is the physics of the "
                 "entry of largest IoU: what a perfect geometric search would return.\n")
    return L


def _exactness(results):
    L = ["## Exactness of the index\n",
         "`VoxelIndex` on the same entry arrays as the brute force, all queries of all sets: exact mode must "
         "return the brute-force entry and distance; paper mode (empty-cell window r = 6) may miss.\n",
         "| descriptor | exact = brute force | paper r=6 miss rate | of which empty window | "
         "median distance excess of a miss |", "|---|---|---|---|---|"]
    for v in results["variants"]:
        recs = [q["variants"][v] for q in results["queries"]]
        if not recs or "exact_agrees" not in recs[0]:
            continue
        miss = [r["paper_distance_excess"] for r in recs if not r["paper_hit"]]
        kept = finite(miss)
        L.append(f"| {v} | {_f(mean(r['exact_agrees'] for r in recs), True)} | "
                 f"{_f(1 - mean(r['paper_hit'] for r in recs), True)} | {len(miss) - len(kept)} | "
                 f"{_f(median(kept)) if kept else '-'} |")
    L.append("")
    return L


def _timing(results):
    L = ["## Timing: online computation vs lookup\n",
         "Online = the builder's pipeline stages a simulator would have to run on the query (prepare, normalize, "
         "fTetWild, mass check, modal analysis, collision decomposition) with the database's build options, "
         f"timed on {len(results.get('online', []))} queries (the first of each set). Lookup in process = SDK "
         "descriptor + exact index search + payload read/decode/adapt, median of repeats. Load average (1, 5, "
         "15 min) when the lookups were timed: "
         + ", ".join(f"{x:.1f}" for x in results.get("load_average_at_timing", [])) +
         f" on {results['machine']['cpus']} CPUs (other jobs shared the machine).\n",
         "| set | online n | online median | lookup median | describe (Python) | search | payload | speed-up median | "
         "speed-up min | describe (C) | lookup with C describe | its speed-up median / min | HTTP median | "
         "HTTP speed-up median |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in (*sets_present(results), None):
        tm = timing_stats(results, s)
        L.append(f"| {s or 'all'} | {tm['online_n']} | {_f(tm['online_median_s'])} s | "
                 f"{_f(tm['lookup_median_s'] * 1e3)} ms | "
                 f"{_f(tm['describe_median_s'] * 1e3)} ms | {_f(tm['search_median_s'] * 1e3)} ms | "
                 f"{_f(tm['payload_median_s'] * 1e3)} ms | {_f(tm['speedup_median'])}x | {_f(tm['speedup_min'])}x | "
                 f"{_f(tm['c_describe_median_s'] * 1e3)} ms | {_f(tm['c_lookup_median_s'] * 1e3)} ms | "
                 f"{_f(tm['c_speedup_median'])}x / {_f(tm['c_speedup_min'])}x | "
                 f"{_f(tm['http_median_s'] * 1e3)} ms | {_f(tm.get('http_speedup_median'))}x |")
    L.append("")
    split = lookup_by_stretch(results)
    if split:
        L += ["The lookup by its adaptation, every set: a stretched answer also pays the stretch of its "
              "positions, modes and primitives (its radiation moments are left to the sound functions).\n",
              "| adaptation | queries | payload median | lookup with C describe, median | p90 |",
              "|---|---|---|---|---|"]
        for flag, name in ((True, "stretched"), (False, "similarity (stretch declined or not needed)")):
            r = split[flag]
            L.append(f"| {name} | {r['n']} | {_f(r['payload_median_s'] * 1e3)} ms | "
                     f"{_f(r['c_lookup_median_s'] * 1e3)} ms | {_f(r['c_lookup_p90_s'] * 1e3)} ms |")
        L.append("")
    st = timing_stats(results)["stages_median_s"]
    L.append("Online stages (median seconds, timed queries): " +
             ", ".join(f"{k} {_f(v)}" for k, v in st.items()) + ".\n")
    c = results.get("c_describe", {})
    if c.get("available"):
        repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        L.append(f"C describe: `shapedb_describe` of `{os.path.relpath(c['library'], repo)}` through ctypes "
                 f"(`bench/eval_cdescribe.py`); its canonical occupancy equals the Python SDK's on "
                 f"{c['bits_agree']}/{c['queries']} queries. \"Lookup with C describe\" = C describe + the same "
                 "search + payload.\n")
    else:
        L.append(f"C describe: not measured ({c.get('reason', 'disabled')}).\n")
    h = results["http"]
    if h.get("available"):
        how = ("`Client.match` against " + h["url"]
               + " (descriptor computed client-side, payload inlined, adapted to the query frame)")
    else:
        how = "not measured: " + (h.get("reason") or "disabled")
    L.append(f"HTTP: {how}.\n")
    return L


def _scaling(results):
    c = results["scaling_constant_s"]
    L = ["## Time per fragment vs database size\n",
         f"Search time of the default index (median over the fragment queries) on subsets of the real "
         f"entries and on synthetic databases (real descriptors replicated with cell flips and centroid "
         f"jitter). Per fragment add the describe (Python {_f(c['describe'] * 1e3)} ms, C "
         f"{_f((c.get('c_describe') or float('nan')) * 1e3)} ms) and payload ({_f(c['payload'] * 1e3)} ms) medians "
         "of the fragment queries. Reference: the paper's 4 ms per fragment for the optimized "
         "improved-voxel search at ~4,500 entries on a 2011 laptop (C++).\n",
         "| entries | synthetic | exact search | paper-mode search | per fragment, Python describe | "
         "per fragment, C describe |", "|---|---|---|---|---|---|"]
    cd = c.get("c_describe", float("nan"))
    cd = float("nan") if cd is None else cd
    for r in results["scaling"]:
        L.append(f"| {r['size']} | {'yes' if r['synthetic'] else 'no'} | {_f(r['exact_s'] * 1e3)} ms | "
                 f"{_f(r['paper_s'] * 1e3)} ms | {_f((r['exact_s'] + c['describe'] + c['payload']) * 1e3)} ms | "
                 f"{_f((r['exact_s'] + cd + c['payload']) * 1e3)} ms |")
    L.append("")
    return L


def _plots_section():
    return ["## Plots\n",
            "- `errors_by_descriptor.png`: distributions of the principal-moment error, frequency error and "
            "IoU regret per descriptor and set (targets dashed; values below 1e-6, e.g. zero regret, drawn at 1e-6).",
            "- `time_vs_db_size.png`: time per fragment vs database size, with the paper's reference.",
            "- `speedup_vs_error.png`: per timed query, the speed-up of the lookup against its physical error.\n",
            "![errors](errors_by_descriptor.png)\n\n![scaling](time_vs_db_size.png)\n\n![speedup](speedup_vs_error.png)\n"]


def render(results):
    """The Markdown report (str)."""
    parts = (_header(results), _targets(results), _physics_tables(results), _ground_truth_section(results),
             _method(results), _descriptor_tables(results), family_table(results), _exactness(results),
             _timing(results), _scaling(results), _plots_section())
    return "\n".join(line for part in parts for line in part)


def family_table(results):
    """Markdown lines: per family, in-family (and on-grid) medians of the default, the oracle and moment."""
    lab = results["default"]
    from builder.shapes import LENGTH_RANGE, RATIO_MIN

    k = int(results["preset_k"])
    r1 = (1.0 / RATIO_MIN) ** (1.0 / max(k - 1, 1))
    r2 = (LENGTH_RANGE[1] / LENGTH_RANGE[0]) ** (1.0 / max(math.ceil(k / 2) - 1, 1))
    L = ["## Per family (in-family and on-grid queries)\n",
         "Medians per family, similarity adaptation, converged ground truths; *default* = improved/surface/10, "
         "*oracle* = the entry of largest IoU, *moment* = "
         f"the moment descriptor. The preset's grid (k = {k}) puts neighbouring ratios {r1:.2f}x apart, but the "
         f"half-length of the cylinder, wedge and tube families only {math.ceil(k / 2)} values {r2:.2f}x apart, "
         f"so an off-grid query lies up to {math.sqrt(r1):.2f}x ({math.sqrt(r2):.2f}x) from its nearest entry "
         "in each parameter.\n",
         "| set | family | n | principal moments: default / oracle / moment | freq: default / oracle / moment | "
         "within 1% |", "|---|---|---|---|---|---|"]
    for s in ("in_family", DIAGNOSTIC):
        qs = [q for q in results["queries"] if q["set"] == s and q["gt_converged"]]
        for fam in results["families"]:
            fq = [q for q in qs if q["kind"] == fam]
            if not fq:
                continue

            def med(sel, key):
                return _f(median([sel(q)["errors"][key] for q in fq]), True)

            def d(q):
                return q["variants"][lab]

            def m(q):
                return q["variants"]["moment"]

            def o(q):
                return q["oracle"]["physics"]["similarity"]

            L.append(f"| {s} | {fam} | {len(fq)} | {med(d, 'inertia')} / {med(o, 'inertia')} / {med(m, 'inertia')} | "
                     f"{med(d, 'freq')} / {med(o, 'freq')} / {med(m, 'freq')} | "
                     f"{_f(mean(d(q)['within'] for q in fq), True)} |")
    L.append("")
    return L


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if (math.isnan(x) or math.isinf(x)) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_all(results, out_dir):
    """Write report.md, results.json and the plots; returns their paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = write_plots(results, out_dir)
    p = os.path.join(out_dir, "results.json")
    with open(p, "w") as fh:
        json.dump(_jsonable(results), fh, separators=(",", ":"))
    paths.append(p)
    p = os.path.join(out_dir, "report.md")
    with open(p, "w") as fh:
        fh.write(render(results))
    paths.append(p)
    return paths
