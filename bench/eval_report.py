"""Markdown report, JSON results and PNG plots of ``bench/evaluate.py``."""

from __future__ import annotations

import json
import math
import os

import numpy as np

SETS = ("in_family", "fragment", "out_of_family")
DIAGNOSTIC = "on_grid"


def _sets(results):
    """The target sets, then the on-grid diagnostic set when present."""
    have = {q["set"] for q in results["queries"]}
    return [s for s in (*SETS, DIAGNOSTIC) if s in have]
PLOTS = ("errors_by_descriptor.png", "time_vs_db_size.png", "speedup_vs_error.png")
TARGETS = {"inertia": 0.05, "freq": 0.10, "within": 0.95, "speedup": 1000.0}


def _med(xs):
    xs = [x for x in xs if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return float(np.median(xs)) if xs else float("nan")


def _pct(xs, q):
    xs = [x for x in xs if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return float(np.percentile(xs, q)) if xs else float("nan")


def _mean(flags):
    flags = list(flags)
    return float(np.mean(flags)) if flags else float("nan")


def _f(x, pct=False, digits=3):
    if x is None or (isinstance(x, float) and (math.isnan(x) or math.isinf(x))):
        return "n/a"
    return f"{100 * x:.1f}%" if pct else f"{x:.{digits}g}"


def variant_stats(results, set_name, label):
    """Aggregates of one variant on one query set: dict."""
    recs = [q["variants"][label] for q in results["queries"] if q["set"] == set_name]
    err = [r["errors"] for r in recs if "errors" in r]
    out = {
        "n": len(recs), "n_physics": len(err),
        "iou_median": _med([r["iou"] for r in recs]),
        "regret_median": _med([r["regret"] for r in recs]),
        "regret_p90": _pct([r["regret"] for r in recs], 90),
        "oracle_rate": _mean(r["is_oracle"] for r in recs),
        "within_rate": _mean(r["within"] for r in recs),
        "within5_rate": _mean(r["within5"] for r in recs),
    }
    for key in ("inertia", "inertia_tensor", "freq", "freq_max", "volume", "volume_gt"):
        out[f"{key}_median"] = _med([e[key] for e in err])
        out[f"{key}_p90"] = _pct([e[key] for e in err], 90)
    if recs and "exact_agrees" in recs[0]:
        out["exact_rate"] = _mean(r["exact_agrees"] for r in recs)
        out["paper_miss_rate"] = 1.0 - _mean(r["paper_hit"] for r in recs)
    return out


def oracle_stats(results, set_name):
    """Physics errors of the oracle entry (largest IoU) on one set: the floor the database's density sets."""
    err = [q["oracle"]["errors"] for q in results["queries"] if q["set"] == set_name and "errors" in q["oracle"]]
    out = {"iou_median": _med([q["oracle"]["iou"] for q in results["queries"] if q["set"] == set_name])}
    for key in ("inertia", "inertia_tensor", "freq", "freq_max", "volume", "volume_gt"):
        out[f"{key}_median"] = _med([e[key] for e in err])
        out[f"{key}_p90"] = _pct([e[key] for e in err], 90)
    return out


def timing_stats(results, set_name=None):
    """Medians of online and lookup seconds and the speed-ups: dict."""
    gts = {g["qid"]: g for g in results["ground_truth"]}
    qs = [q for q in results["queries"] if set_name is None or q["set"] == set_name]
    online = [gts[q["qid"]]["online_s"] for q in qs if gts[q["qid"]]["ok"]]
    look = [q["lookup"]["total"] for q in qs if gts[q["qid"]]["ok"]]
    http = [q["http"]["total"] for q in qs if gts[q["qid"]]["ok"] and "http" in q]
    sp = [o / t for o, t in zip(online, look)]
    c_look = [q["lookup"]["c_total"] for q in qs if gts[q["qid"]]["ok"] and "c_total" in q["lookup"]]
    c_sp = [gts[q["qid"]]["online_s"] / q["lookup"]["c_total"] for q in qs
            if gts[q["qid"]]["ok"] and "c_total" in q["lookup"]]
    out = {"online_median_s": _med(online), "lookup_median_s": _med(look),
           "describe_median_s": _med([q["lookup"]["describe"] for q in qs]),
           "search_median_s": _med([q["lookup"]["search"] for q in qs]),
           "payload_median_s": _med([q["lookup"]["payload"] for q in qs]),
           "speedup_median": _med(sp), "speedup_min": min(sp) if sp else float("nan"),
           "http_median_s": _med(http),
           "c_describe_median_s": _med([q["lookup"].get("c_describe") for q in qs]),
           "c_lookup_median_s": _med(c_look), "c_speedup_median": _med(c_sp),
           "c_speedup_min": min(c_sp) if c_sp else float("nan")}
    if http:
        online_h = [gts[q["qid"]]["online_s"] for q in qs if gts[q["qid"]]["ok"] and "http" in q]
        hs = [o / t for o, t in zip(online_h, http)]
        out["http_speedup_median"], out["http_speedup_min"] = _med(hs), min(hs)
    stages = {}
    for q in qs:
        g = gts[q["qid"]]
        for k, v in g["timings"].items():
            stages.setdefault(k, []).append(v)
    out["stages_median_s"] = {k: _med(v) for k, v in stages.items()}
    return out


# ------------------------------------------------------------------ plots

def _plot_errors(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = results["variants"]
    metrics = (("inertia", "principal-moment error (max of 3)"), ("freq", "first-6 frequency error (mean)"),
               ("regret", "IoU regret (oracle - retrieved)"))
    sets = _sets(results)
    fig, axes = plt.subplots(len(sets), len(metrics), figsize=(18, 4 * len(sets)), squeeze=False)
    for i, s in enumerate(sets):
        qs = [q for q in results["queries"] if q["set"] == s]
        for j, (key, title) in enumerate(metrics):
            ax = axes[i][j]
            data = []
            for lab in labels:
                recs = [q["variants"][lab] for q in qs]
                vals = [r["regret"] for r in recs] if key == "regret" else \
                    [r["errors"][key] for r in recs if "errors" in r]
                data.append(np.maximum(np.asarray(vals, dtype=float), 1e-6) if vals else np.array([np.nan]))
            ax.boxplot(data, showfliers=True, flierprops={"markersize": 2})
            ax.set_yscale("log")
            ax.set_xticks(range(1, len(labels) + 1))
            ax.set_xticklabels(labels, rotation=70, fontsize=7)
            ax.set_title(f"{s}: {title}", fontsize=9)
            if key in ("inertia", "freq"):
                ax.axhline(TARGETS[key], color="r", lw=0.8, ls="--")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_scaling(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = results["scaling"]
    c = results["scaling_constant_s"]
    const = (c["describe"] or 0.0) + (c["payload"] or 0.0)
    x = np.array([r["size"] for r in rows], dtype=float)
    ex = np.array([r["exact_s"] for r in rows]) * 1e3
    pa = np.array([r["paper_s"] for r in rows]) * 1e3
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot(x, ex, "o-", label="search, exact mode")
    ax.plot(x, pa, "s-", label=f"search, paper mode (r={6})")
    if not math.isnan(const):
        ax.plot(x, ex + const * 1e3, "o--", label="per fragment: Python describe + exact search + payload")
    c_desc = c.get("c_describe")
    if c_desc is not None and not math.isnan(c_desc):
        ax.plot(x, ex + (c_desc + (c["payload"] or 0.0)) * 1e3, "d--",
                label="per fragment: C describe + exact search + payload")
    synth = [r["synthetic"] for r in rows]
    if any(synth):
        ax.axvspan(min(r["size"] for r in rows if r["synthetic"]) * 0.9, x.max() * 1.1, color="0.92",
                   label="synthetic (replicated + noise)")
    ax.axhline(4.0, color="r", ls=":", lw=1)
    ax.plot([4500], [4.0], "r*", ms=12, label="paper: 4 ms / fragment at ~4,500 entries (2011 laptop)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("database entries")
    ax.set_ylabel("milliseconds per fragment")
    ax.legend(fontsize=7)
    ax.set_title("Time per fragment vs database size (improved voxel, surface, grid 10)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_speedup(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gts = {g["qid"]: g for g in results["ground_truth"]}
    lab = results["default"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, key, title in ((axes[0], "inertia", "principal-moment error"), (axes[1], "freq", "first-6 frequency error")):
        for s, mk in zip(_sets(results), "o^sv"):
            pts = [(gts[q["qid"]]["online_s"] / q["lookup"]["total"], q["variants"][lab]["errors"][key])
                   for q in results["queries"] if q["set"] == s and "errors" in q["variants"][lab]]
            if pts:
                a = np.asarray(pts)
                ax.scatter(a[:, 0], np.maximum(a[:, 1], 1e-6), marker=mk, s=18, label=s)
        ax.axvline(TARGETS["speedup"], color="r", ls=":", lw=1)
        ax.axhline(TARGETS[key], color="r", ls="--", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("speed-up: online computation / in-process lookup")
        ax.set_ylabel(f"{title} of the lookup")
        ax.legend(fontsize=8)
        ax.set_title(f"{lab}: speed-up vs physical error", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ----------------------------------------------------------------- report

def c_sp_ok(tm):
    return not math.isnan(tm.get("c_speedup_median", float("nan")))


def _headline(results):
    lab = results["default"]
    st = variant_stats(results, "in_family", lab)
    tm = timing_stats(results)
    rows = [
        ("median principal-moment error, in-family", "< 5%", st["inertia_median"], st["inertia_median"] < 0.05, True),
        ("median first-6 frequency error, in-family", "< 10%", st["freq_median"], st["freq_median"] < 0.10, True),
        ("retrieved within 1% of the oracle IoU, in-family", ">= 95%", st["within_rate"],
         st["within_rate"] >= 0.95, True),
        ("lookup speed-up over online (median, in process)", ">= 1000x", tm["speedup_median"],
         tm["speedup_median"] >= 1000, False),
        ("lookup speed-up over online (slowest query, in process)", ">= 1000x", tm["speedup_min"],
         tm["speedup_min"] >= 1000, False),
    ]
    if c_sp_ok(tm):
        rows.append(("lookup speed-up, descriptor by the C client (median)", ">= 1000x", tm["c_speedup_median"],
                     tm["c_speedup_median"] >= 1000, False))
        rows.append(("lookup speed-up, descriptor by the C client (slowest query)", ">= 1000x", tm["c_speedup_min"],
                     tm["c_speedup_min"] >= 1000, False))
    if "http_speedup_median" in tm:
        rows.append(("lookup speed-up over online (median, HTTP)", ">= 1000x", tm["http_speedup_median"],
                     tm["http_speedup_median"] >= 1000, False))
    return rows


def render(results):
    """The Markdown report (str)."""
    L = []
    lab = results["default"]
    n_q = len(results["queries"])
    L.append("# shapedb evaluation\n")
    L.append(f"Database `{results['db_name']}` ({results['entries']} entries, families "
             f"{', '.join(results['families'])}, preset k = {results['preset_k']}); {n_q} queries "
             f"({results['queries_per_set']} per set, seed {results['seed']}){' — QUICK MODE (smoke test, coarse grids)' if results['quick'] else ''}. "
             f"Machine: {results['machine']['cpus']} CPUs, Python {results['machine']['python']}. "
             f"Run time {results['runtime_s']:.0f} s. Produced by `{results.get('command', 'python bench/evaluate.py')}`; "
             "raw figures in `results.json`.\n")
    L.append("The paper (Glondu et al. 2011, section 7) names as future work \"a measurement of the physical "
             "correctness\" and \"a metric to measure the performances of the similarity search\"; this is both.\n")

    L.append("## Headline (default descriptor: improved voxel, surface occupancy, grid 10)\n")
    L.append("| target | goal | measured | met |\n|---|---|---|---|")
    for name, goal, val, ok, pct in _headline(results):
        L.append(f"| {name} | {goal} | {_f(val, pct) if pct else _f(val) + 'x'} | {'yes' if ok else 'NO'} |")
    L.append("")
    o = oracle_stats(results, "in_family")
    L.append(f"- in-family floor: returning the oracle entry (largest IoU) instead would give a median "
             f"principal-moment error of {_f(o['inertia_median'], True)} and a median first-6 frequency error of "
             f"{_f(o['freq_median'], True)} (the database's density, not the descriptor).")
    if any(q["set"] == DIAGNOSTIC for q in results["queries"]):
        st = variant_stats(results, DIAGNOSTIC, lab)
        L.append(f"- on-grid diagnostic ({st['n']} database members re-meshed and posed): median principal-moment "
                 f"error {_f(st['inertia_median'], True)}, median first-6 frequency error "
                 f"{_f(st['freq_median'], True)}, within 1% of the oracle {_f(st['within_rate'], True)}.")
    for s in ("fragment", "out_of_family"):
        st = variant_stats(results, s, lab)
        L.append(f"- {s} ({st['n']} queries): median principal-moment error {_f(st['inertia_median'], True)}, median first-6 "
                 f"frequency error {_f(st['freq_median'], True)}, median IoU {_f(st['iou_median'])}, within 1% of "
                 f"the oracle {_f(st['within_rate'], True)}.")
    L.append("")

    L.append("## Method\n")
    chk = results["iou_check"]
    L.append(
        "**Queries** (`bench/queries.py`, seeded): *in-family* — members of the database's families with "
        "parameters strictly between the preset's grid points (25–75 % of a log-space grid interval), meshed "
        "with other tessellations than the builder's (uv spheres, other section / subdivision counts), under a "
        "random rotation, translation and log-uniform scale in [0.1, 10]; *fragment* — Voronoi fragments "
        "(`builder/fracture.py`) of a plate, a beam and a ball each broken into 20–100 pieces around an impact; "
        "*out-of-family* — capsule, cone, star prism, L-bracket, T-beam, U-channel, cross, hexagonal prism, "
        "lathe vase, hemisphere, pyramid, convex hulls of unions of primitives, posed at random.\n")
    L.append(
        "**Ground truth**: each query goes through the builder's own `builder.pipeline.run_task` (normalize, "
        "fTetWild, mass check, modal analysis, collision shape) with the database's build options, and is "
        "expressed in the query's frame with the same `Physics.in_query_frame` a lookup uses. Lookup physics: "
        "the retrieved entry's payload adapted with the winning frame's T (`in_query_frame`, material density). "
        "Errors are relative: *principal-moment* = max over the 3 sorted principal moments; *tensor* = "
        "Frobenius norm of the inertia-tensor difference (also counts axes the frame choice rotated); "
        "*frequency* = mean over the first 6 non-rigid modes (after the 1/L scaling); *volume* = "
        "|V_tet - V| / V of the tet mesh handed back against the query's exact volume (the reported volume "
        "is L^3 = V by construction), *GT volume* the same for the ground truth's own tet mesh.\n")
    L.append(
        f"**IoU** (`bench/eval_iou.py`): both solids in their normalized frames (query by the winning frame's "
        f"T, entry = its payload's normalized surface). Exact ray-parity point membership of the {results['iou_grid']}^3 "
        f"(jittered) cell centres of the query's bounding box; intersection = query volume x fraction of its "
        f"points inside the entry; IoU = I / (V_q + V_e - I) with exact volumes. Accuracy against "
        f"{chk['cases']} pairs of analytic boxes under random rotations: max abs error {chk['max_abs']:.2g}, "
        f"mean {chk['mean_abs']:.2g}.\n")
    L.append(
        f"**Oracle**: the (entry, query frame) of largest IoU over ALL entries and all admissible query frames: "
        f"a coarse pass ({results['iou_coarse_grid']}^3) over everything, then the best {8} pairs and every "
        f"variant's retrieved pair at the fine grid. Regret = oracle IoU − retrieved IoU; *within 1%* means "
        f"retrieved IoU >= 0.99 x oracle IoU.\n")
    L.append(
        "**Descriptors**: moment, voxel and improved voxel, each with nodes (paper) and surface (ours) "
        "occupancy, grids 8, 10, 16; entry descriptors at grids 8 and 16 are computed in process from the "
        "payloads' normalized surfaces in the entry's own normalized frame, as the builder does "
        "(`bench/eval_descriptors.py`); grid 10 is recomputed, both that way and with the builder's "
        f"`descriptor_record`, for {results['stored_checked']} sampled entries and checked against the stored "
        "records: "
        + ", ".join(f"{k} {v} mismatches" for k, v in results["stored_mismatch"].items())
        + "). Retrieval uses the brute-force references (`service.index.BruteForce*`).\n")

    for s in _sets(results):
        L.append(f"## {s}: every descriptor{' (diagnostic set, not a target)' if s == DIAGNOSTIC else ''}\n")
        if s == DIAGNOSTIC:
            L.append("Database members themselves (parameters ON the grid), re-meshed and posed like the in-family "
                     "queries: what remains is the error of pose, tessellation, descriptor and search, without the "
                     "database's density.\n")
        L.append("| descriptor | median IoU | median regret | p90 regret | = oracle | within 1% | within 5% | "
                 "principal moments med / p90 | tensor med | freq med / p90 | volume med | GT volume med |")
        L.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
        for v in results["variants"]:
            st = variant_stats(results, s, v)
            L.append(f"| {v}{' (default)' if v == lab else ''} | {_f(st['iou_median'])} | {_f(st['regret_median'])} | "
                     f"{_f(st['regret_p90'])} | {_f(st['oracle_rate'], True)} | {_f(st['within_rate'], True)} | "
                     f"{_f(st['within5_rate'], True)} | "
                     f"{_f(st['inertia_median'], True)} / {_f(st['inertia_p90'], True)} | "
                     f"{_f(st['inertia_tensor_median'], True)} | "
                     f"{_f(st['freq_median'], True)} / {_f(st['freq_p90'], True)} | {_f(st['volume_median'], True)} | "
                     f"{_f(st['volume_gt_median'], True)} |")
        o = oracle_stats(results, s)
        L.append(f"| *oracle entry (largest IoU)* | {_f(o['iou_median'])} | 0 | 0 | 100% | 100% | 100% | "
                 f"{_f(o['inertia_median'], True)} / {_f(o['inertia_p90'], True)} | {_f(o['inertia_tensor_median'], True)} | "
                 f"{_f(o['freq_median'], True)} / {_f(o['freq_p90'], True)} | {_f(o['volume_median'], True)} | "
                 f"{_f(o['volume_gt_median'], True)} |")
        L.append("")
        L.append("The oracle row is the physics of the entry of largest IoU: what a perfect geometric search "
                 "would return, so the floor that the database's density (not the descriptor) sets.\n")

    L.extend(family_table(results))
    L.append("## Exactness of the index\n")
    L.append("`VoxelIndex` on the same entry arrays as the brute force, all queries of all sets: exact mode must "
             "return the brute-force entry and distance; paper mode (empty-cell window r = 6) may miss.\n")
    L.append("| descriptor | exact = brute force | paper r=6 miss rate | of which empty window | "
             "median distance excess of a miss |")
    L.append("|---|---|---|---|---|")
    for v in results["variants"]:
        recs = [q["variants"][v] for q in results["queries"]]
        if not recs or "exact_agrees" not in recs[0]:
            continue
        miss = [r["paper_distance_excess"] for r in recs if not r["paper_hit"]]
        finite = [x for x in miss if x is not None and math.isfinite(x)]
        L.append(f"| {v} | {_f(_mean(r['exact_agrees'] for r in recs), True)} | "
                 f"{_f(1 - _mean(r['paper_hit'] for r in recs), True)} | {len(miss) - len(finite)} | "
                 f"{_f(_med(finite)) if finite else '-'} |")
    L.append("")

    L.append("## Timing: online computation vs lookup\n")
    L.append("Online = the pipeline stages a simulator would have to run on the query (prepare, normalize, "
             "fTetWild, mass check, modal analysis, collision decomposition), measured in the ground-truth run "
             f"({results['workers']} worker processes in parallel, so each stage shared the machine). Lookup in "
             "process = SDK descriptor + exact index search + payload read/decode/adapt, median of repeats. "
             "Load average (1, 5, 15 min) when the lookups were timed: "
             + ", ".join(f"{x:.1f}" for x in results.get("load_average_at_timing", [])) +
             f" on {results['machine']['cpus']} CPUs (other jobs shared the machine).\n")
    L.append("| set | online median | lookup median | describe (Python) | search | payload | speed-up median | "
             "speed-up min | describe (C) | lookup with C describe | its speed-up median / min | HTTP median | "
             "HTTP speed-up median |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for s in (*SETS, None):
        tm = timing_stats(results, s)
        L.append(f"| {s or 'all'} | {_f(tm['online_median_s'])} s | {_f(tm['lookup_median_s'] * 1e3)} ms | "
                 f"{_f(tm['describe_median_s'] * 1e3)} ms | {_f(tm['search_median_s'] * 1e3)} ms | "
                 f"{_f(tm['payload_median_s'] * 1e3)} ms | {_f(tm['speedup_median'])}x | {_f(tm['speedup_min'])}x | "
                 f"{_f(tm['c_describe_median_s'] * 1e3)} ms | {_f(tm['c_lookup_median_s'] * 1e3)} ms | "
                 f"{_f(tm['c_speedup_median'])}x / {_f(tm['c_speedup_min'])}x | "
                 f"{_f(tm['http_median_s'] * 1e3)} ms | {_f(tm.get('http_speedup_median'))}x |")
    L.append("")
    st = timing_stats(results)["stages_median_s"]
    L.append("Online stages (median seconds, all queries): " +
             ", ".join(f"{k} {_f(v)}" for k, v in st.items()) + ".\n")
    c = results.get("c_describe", {})
    if c.get("available"):
        L.append(f"C describe: `shapedb_describe` of `{os.path.relpath(c['library'], os.path.dirname(os.path.dirname(os.path.abspath(__file__))))}` through ctypes "
                 f"(`bench/eval_cdescribe.py`); its canonical occupancy equals the Python SDK's on "
                 f"{c['bits_agree']}/{c['queries']} queries. \"Lookup with C describe\" = C describe + the same "
                 "search + payload.\n")
    else:
        L.append(f"C describe: not measured ({c.get('reason', 'disabled')}).\n")
    h = results["http"]
    L.append(f"HTTP: {'`Client.match` against ' + h['url'] + ' (descriptor computed client-side, payload inlined, adapted to the query frame)' if h.get('available') else 'not measured: ' + (h.get('reason') or 'disabled')}.\n")

    L.append("## Time per fragment vs database size\n")
    c = results["scaling_constant_s"]
    L.append(f"Search time of the default index (median over the fragment queries) on subsets of the real "
             f"entries and on synthetic databases (real descriptors replicated with cell flips and centroid "
             f"jitter). Per fragment add the describe (Python {_f(c['describe'] * 1e3)} ms, C "
             f"{_f(c.get('c_describe', float('nan')) * 1e3)} ms) and payload ({_f(c['payload'] * 1e3)} ms) medians "
             "of the fragment queries. Reference: the paper's 4 ms per fragment for the optimized "
             "improved-voxel search at ~4,500 entries on a 2011 laptop (C++).\n")
    L.append("| entries | synthetic | exact search | paper-mode search | per fragment, Python describe | "
             "per fragment, C describe |")
    L.append("|---|---|---|---|---|---|")
    cd = c.get("c_describe", float("nan"))
    cd = float("nan") if cd is None else cd
    for r in results["scaling"]:
        L.append(f"| {r['size']} | {'yes' if r['synthetic'] else 'no'} | {_f(r['exact_s'] * 1e3)} ms | "
                 f"{_f(r['paper_s'] * 1e3)} ms | {_f((r['exact_s'] + c['describe'] + c['payload']) * 1e3)} ms | "
                 f"{_f((r['exact_s'] + cd + c['payload']) * 1e3)} ms |")
    L.append("")

    bad = [g for g in results["ground_truth"] if not g["ok"]]
    L.append("## Ground-truth failures\n")
    if bad:
        L.append("Queries whose online computation failed carry no physics error (their geometry figures remain):\n")
        for g in bad:
            L.append(f"- `{g['qid']}`: {g['reason']}")
    else:
        L.append("None: the pipeline succeeded on every query.")
    L.append("")
    L.append("## Plots\n")
    L.append("- `errors_by_descriptor.png`: distributions of the principal-moment error, frequency error and "
             "IoU regret per descriptor and set (targets dashed; values below 1e-6, e.g. zero regret, drawn at 1e-6).")
    L.append("- `time_vs_db_size.png`: time per fragment vs database size, with the paper's reference.")
    L.append("- `speedup_vs_error.png`: per query, the speed-up of the lookup against its physical error.\n")
    L.append("![errors](errors_by_descriptor.png)\n\n![scaling](time_vs_db_size.png)\n\n![speedup](speedup_vs_error.png)\n")
    return "\n".join(L)


def family_table(results):
    """Markdown lines: per family, in-family (and on-grid) medians of the default, the oracle and moment."""
    lab = results["default"]
    from builder.shapes import LENGTH_RANGE, RATIO_MIN

    k = int(results["preset_k"])
    r1 = (1.0 / RATIO_MIN) ** (1.0 / max(k - 1, 1))
    r2 = (LENGTH_RANGE[1] / LENGTH_RANGE[0]) ** (1.0 / max(math.ceil(k / 2) - 1, 1))
    L = ["## Per family (in-family and on-grid queries)\n",
         "Medians per family; *default* = improved/surface/10, *oracle* = the entry of largest IoU, *moment* = "
         f"the moment descriptor. The preset's grid (k = {k}) puts neighbouring ratios {r1:.2f}x apart, but the "
         f"half-length of the cylinder, wedge and tube families only {math.ceil(k / 2)} values {r2:.2f}x apart, "
         f"so an off-grid query lies up to {math.sqrt(r1):.2f}x ({math.sqrt(r2):.2f}x) from its nearest entry "
         "in each parameter.\n",
         "| set | family | n | principal moments: default / oracle / moment | freq: default / oracle / moment | "
         "within 1% |", "|---|---|---|---|---|---|"]
    for s in ("in_family", DIAGNOSTIC):
        qs = [q for q in results["queries"] if q["set"] == s and q["gt_ok"]]
        for fam in results["families"]:
            fq = [q for q in qs if q["kind"] == fam]
            if not fq:
                continue

            def med(sel, key):
                return _f(_med([sel(q)["errors"][key] for q in fq]), True)

            d, o, m = (lambda q: q["variants"][lab]), (lambda q: q["oracle"]), (lambda q: q["variants"]["moment"])
            L.append(f"| {s} | {fam} | {len(fq)} | {med(d, 'inertia')} / {med(o, 'inertia')} / {med(m, 'inertia')} | "
                     f"{med(d, 'freq')} / {med(o, 'freq')} / {med(m, 'freq')} | "
                     f"{_f(_mean(d(q)['within'] for q in fq), True)} |")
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
    paths = []
    for name, fn in zip(PLOTS, (_plot_errors, _plot_scaling, _plot_speedup)):
        p = os.path.join(out_dir, name)
        fn(results, p)
        paths.append(p)
    p = os.path.join(out_dir, "results.json")
    with open(p, "w") as fh:
        json.dump(_jsonable(results), fh, separators=(",", ":"))
    paths.append(p)
    p = os.path.join(out_dir, "report.md")
    with open(p, "w") as fh:
        fh.write(render(results))
    paths.append(p)
    return paths
