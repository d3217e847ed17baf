"""Aggregates of the evaluation's results (``bench/evaluate.py``): medians, rates and speed-ups, and the targets.

Every function reads the ``results`` dict that ``bench/evaluate.py`` builds (and
``docs/evaluation/results.json`` holds); ``None``, NaN and infinite values are
left out of medians and percentiles.
"""

from __future__ import annotations

import math

import numpy as np

SETS = ("in_family", "fragment", "out_of_family", "real")
DIAGNOSTIC = "on_grid"
INERTIA_TARGET = 0.005
"""Relative error of the inertia tensor handed back, every set."""
FREQ_MEDIAN_TARGET = {"in_family": 0.02, "fragment": 0.06, "out_of_family": 0.10}
"""Median first-6 frequency error against the converged ground truth, per set."""
IOU_MEDIAN_TARGET = {"in_family": 0.97, "fragment": 0.85}
"""Median IoU of the entry adapted onto the query, per set."""
SPEEDUP_TARGET = 1000.0
"""Speed-up of a lookup over computing the physics online (the builder's pipeline on the query)."""
ERROR_KEYS = ("inertia", "inertia_tensor", "freq", "freq_max", "cents", "cents_max", "volume", "volume_gt")


def sets_present(results):
    """The target sets present, then the on-grid diagnostic set when present."""
    have = {q["set"] for q in results["queries"]}
    return [s for s in (*SETS, DIAGNOSTIC) if s in have]


def finite(xs):
    """The values of ``xs`` that are neither None, NaN nor infinite (list)."""
    return [x for x in xs if x is not None and not (isinstance(x, float) and (math.isnan(x) or math.isinf(x)))]


def median(xs):
    """Median (float) of the finite values of ``xs``; NaN when there are none."""
    xs = finite(xs)
    return float(np.median(xs)) if xs else float("nan")


def percentile(xs, q):
    """The ``q``-th percentile (float) of the finite values of ``xs``; NaN when there are none."""
    xs = finite(xs)
    return float(np.percentile(xs, q)) if xs else float("nan")


def mean(flags):
    """Mean (float) of ``flags`` (booleans or numbers, e.g. a rate); NaN when there are none."""
    flags = list(flags)
    return float(np.mean(flags)) if flags else float("nan")


def error_stats(errs, converged):
    """Median and p90 of every error key; frequency keys over the converged ground truths only."""
    out = {}
    for key in ERROR_KEYS:
        vals = [e[key] for e, c in zip(errs, converged) if c or not key.startswith(("freq", "cents"))]
        out[f"{key}_median"], out[f"{key}_p90"] = median(vals), percentile(vals, 90)
    return out


def variant_stats(results, set_name, label):
    """Aggregates of one variant on one query set (similarity adaptation): dict."""
    qs = [q for q in results["queries"] if q["set"] == set_name]
    recs = [q["variants"][label] for q in qs]
    out = {
        "n": len(recs), "n_physics": sum(q["gt_converged"] for q in qs),
        "iou_median": median([r["iou"] for r in recs]),
        "regret_median": median([r["regret"] for r in recs]),
        "regret_p90": percentile([r["regret"] for r in recs], 90),
        "oracle_rate": mean(r["is_oracle"] for r in recs),
        "within_rate": mean(r["within"] for r in recs),
        "within5_rate": mean(r["within5"] for r in recs),
        "genus_mismatch_rate": mean(r["genus_mismatch"] for r in recs),
        "holed_for_convex": int(sum(r["holed_for_convex"] for r in recs)),
    }
    out.update(error_stats([r["errors"] for r in recs], [q["gt_converged"] for q in qs]))
    if recs and "exact_agrees" in recs[0]:
        out["exact_rate"] = mean(r["exact_agrees"] for r in recs)
        out["paper_miss_rate"] = 1.0 - mean(r["paper_hit"] for r in recs)
    return out


def answer_stats(results, set_name, adapt, who="default"):
    """Physics of the answer (default variant, or the oracle entry) under one adaptation: dict or None."""
    qs = [q for q in results["queries"] if q["set"] == set_name]
    recs = [(q["variants"][results["default"]] if who == "default" else q["oracle"]).get("physics", {}).get(adapt)
            for q in qs]
    if not qs or any(r is None for r in recs):
        return None
    out = {"n": len(qs), "n_converged": sum(q["gt_converged"] for q in qs),
           "iou_median": median([r["iou"] for r in recs]), "iou_p10": percentile([r["iou"] for r in recs], 10)}
    out.update(error_stats([r["errors"] for r in recs], [q["gt_converged"] for q in qs]))
    own = [q["query_mass"] for q in qs if "query_mass" in q]
    out["own_inertia_median"] = median([m["inertia_tensor"] for m in own]) if own else float("nan")
    out["own_inertia_max"] = max((m["inertia_tensor"] for m in own), default=float("nan"))
    stretched = [r["stretch"] for r in recs if "stretch" in r]
    out["stretch_applied"] = sum(bool(x.get("applied")) for x in stretched)
    out["stretch_too_large"] = sum(bool(x.get("too_large")) for x in stretched)
    out["stretch_too_far"] = sum(bool(x.get("too_far")) for x in stretched)
    out["stretch_topology"] = sum(bool(x.get("topology_mismatch")) for x in stretched)
    return out


def oracle_stats(results, set_name):
    """Physics errors of the oracle entry (largest IoU, similarity) on one set: the floor of the database."""
    qs = [q for q in results["queries"] if q["set"] == set_name]
    out = {"iou_median": median([q["oracle"]["iou"] for q in qs])}
    out.update(error_stats([q["oracle"]["physics"]["similarity"]["errors"] for q in qs],
                            [q["gt_converged"] for q in qs]))
    return out


def lookup_by_stretch(results):
    """The in-process lookup split by whether its adaptation applied a stretch: dict ``stretched``
    (bool) -> {n, payload_median_s, c_lookup_median_s, c_lookup_p90_s}, over the queries of every set
    whose lookup record says (``bench/eval_timing.py``); empty for results without it."""
    out = {}
    for flag in (True, False):
        qs = [q["lookup"] for q in results["queries"] if q["lookup"].get("stretched") is flag]
        c = [x["c_total"] for x in qs if "c_total" in x]
        out[flag] = {"n": len(qs), "payload_median_s": median([x["payload"] for x in qs]),
                     "c_lookup_median_s": median(c),
                     "c_lookup_p90_s": float(np.percentile(c, 90)) if c else float("nan")}
    return out if any(v["n"] for v in out.values()) else {}


def timing_stats(results, set_name=None):
    """Medians of online and lookup seconds and the speed-ups: dict.

    Online seconds exist for the queries the builder's pipeline was timed on (``results["online"]``).
    """
    onl = {o["qid"]: o for o in results.get("online", []) if o["ok"]}
    qs = [q for q in results["queries"] if set_name is None or q["set"] == set_name]
    timed = [q for q in qs if q["qid"] in onl]
    online = [onl[q["qid"]]["online_s"] for q in timed]
    sp = [onl[q["qid"]]["online_s"] / q["lookup"]["total"] for q in timed]
    http = [q["http"]["total"] for q in qs if "http" in q]
    c_sp = [onl[q["qid"]]["online_s"] / q["lookup"]["c_total"] for q in timed if "c_total" in q["lookup"]]
    out = {"online_n": len(timed), "online_median_s": median(online),
           "lookup_median_s": median([q["lookup"]["total"] for q in qs]),
           "describe_median_s": median([q["lookup"]["describe"] for q in qs]),
           "search_median_s": median([q["lookup"]["search"] for q in qs]),
           "payload_median_s": median([q["lookup"]["payload"] for q in qs]),
           "speedup_median": median(sp), "speedup_min": min(sp) if sp else float("nan"),
           "http_median_s": median(http),
           "c_describe_median_s": median([q["lookup"].get("c_describe") for q in qs]),
           "c_lookup_median_s": median([q["lookup"]["c_total"] for q in qs if "c_total" in q["lookup"]]),
           "c_speedup_median": median(c_sp), "c_speedup_min": min(c_sp) if c_sp else float("nan")}
    hs = [onl[q["qid"]]["online_s"] / q["http"]["total"] for q in timed if "http" in q]
    if hs:
        out["http_speedup_median"], out["http_speedup_min"] = median(hs), min(hs)
    stages = {}
    for q in timed:
        for k, v in onl[q["qid"]]["timings"].items():
            stages.setdefault(k, []).append(v)
    out["stages_median_s"] = {k: median(v) for k, v in stages.items()}
    return out

