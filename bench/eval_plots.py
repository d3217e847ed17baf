"""PNG plots of the evaluation's results (``bench/evaluate.py``), drawn with matplotlib (Agg)."""

from __future__ import annotations

import math
import os

import numpy as np

from bench.eval_stats import FREQ_MEDIAN_TARGET, INERTIA_TARGET, SPEEDUP_TARGET, sets_present

PLOTS = ("errors_by_descriptor.png", "time_vs_db_size.png", "speedup_vs_error.png")


def plot_errors(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = results["variants"]
    metrics = (("inertia", "principal-moment error (max of 3)"), ("freq", "first-6 frequency error (mean)"),
               ("regret", "IoU regret (oracle - retrieved)"))
    sets = sets_present(results)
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
            if key == "inertia":
                ax.axhline(INERTIA_TARGET, color="r", lw=0.8, ls="--")
            elif key == "freq" and s in FREQ_MEDIAN_TARGET:
                ax.axhline(FREQ_MEDIAN_TARGET[s], color="r", lw=0.8, ls="--")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_scaling(results, path):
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


def plot_speedup(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    onl = {o["qid"]: o for o in results.get("online", []) if o["ok"]}
    lab = results["default"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, key, title in ((axes[0], "inertia_tensor", "inertia-tensor error"),
                           (axes[1], "freq", "first-6 frequency error")):
        for s, mk in zip(sets_present(results), "o^svD"):
            pts = [(onl[q["qid"]]["online_s"] / q["lookup"]["total"], q["variants"][lab]["errors"][key])
                   for q in results["queries"] if q["set"] == s and q["qid"] in onl and q["gt_converged"]]
            if pts:
                a = np.asarray(pts)
                ax.scatter(a[:, 0], np.maximum(a[:, 1], 1e-6), marker=mk, s=18, label=s)
        ax.axvline(SPEEDUP_TARGET, color="r", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("speed-up: online computation (builder pipeline) / in-process lookup")
        ax.set_ylabel(f"{title} of the lookup (similarity)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        ax.set_title(f"{lab}: speed-up vs physical error", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)



def write_plots(results, out_dir):
    """Draw the three plots of :data:`PLOTS` into ``out_dir``; returns their paths."""
    paths = []
    for name, fn in zip(PLOTS, (plot_errors, plot_scaling, plot_speedup)):
        p = os.path.join(out_dir, name)
        fn(results, p)
        paths.append(p)
    return paths
