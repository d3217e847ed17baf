"""Per-stage cost of a database entry, and the projected build time of each preset.

For a sample of each preset's tasks (``--per-family`` shapes per family,
spread evenly over the family's parameter grid) the pipeline runs in this
process with CPU-time stage clocks (``time.process_time``: the machine may be
shared, CPU seconds are what 2 dedicated cores would spend). The projection
of a preset is ``sum over families (count x mean CPU s per entry) / workers``.

Baseline, measured in the same run: fTetWild on a unit icosphere(2) at the
build's settings. Every figure is also printed as a ratio to it, which
carries over between machines better than seconds do.

Usage: .venv/bin/python bench/bench_build.py [--per-family 3] [--workers 2] [--presets tiny demo paper]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from builder.pipeline import STAGES, BuildOptions, run_task  # noqa: E402
from builder.shapes import Task, make_shape, preset_specs, shape_name  # noqa: E402

BASELINE_REPEATS = 5


def baseline_seconds(options):
    """Mean CPU seconds of tetrahedralizing a unit icosphere(2) (float)."""
    import trimesh

    from builder.tetra import tetrahedralize

    m = trimesh.creation.icosphere(subdivisions=2)
    tetrahedralize(m.vertices, m.faces, edge_length_fac=options.edge_length_fac, epsilon=options.epsilon)
    t = time.process_time()
    for _ in range(BASELINE_REPEATS):
        tetrahedralize(m.vertices, m.faces, edge_length_fac=options.edge_length_fac, epsilon=options.epsilon)
    return (time.process_time() - t) / BASELINE_REPEATS


def sample(preset, per_family):
    """{family: [(params), ...]} evenly spaced picks of each family's tasks in a preset."""
    by_family = {}
    for family, params in preset_specs(preset):
        by_family.setdefault(family, []).append(params)
    out = {}
    for family, plist in by_family.items():
        n = min(per_family, len(plist))
        idx = sorted({round(i * (len(plist) - 1) / max(n - 1, 1)) for i in range(n)})
        out[family] = (len(plist), [plist[i] for i in idx])
    return out


def measure(preset, per_family, options):
    """Per-family (count, mean CPU s per entry) and per-stage CPU lists of a preset sample."""
    fam_cost, stages, failures = {}, {s: [] for s in STAGES}, []
    for family, (count, plist) in sample(preset, per_family).items():
        totals = []
        for params in plist:
            v, f = make_shape(family, params)
            r = run_task(Task(0, family, params, shape_name(family, params), v, f), options, clock=time.process_time)
            if not r.ok:
                failures.append(f"{r.name}: [{r.stage}] {r.reason}")
            for s, t in r.timings.items():
                stages[s].append(t)
            totals.append(sum(r.timings.values()))
        fam_cost[family] = (count, sum(totals) / len(totals))
    return fam_cost, stages, failures


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-family", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--presets", nargs="+", default=["tiny", "demo", "paper"])
    ap.add_argument("--edge-length-fac", type=float, default=None, help="override the build's tetra setting")
    ap.add_argument("--epsilon", type=float, default=None, help="override the build's fTetWild envelope")
    args = ap.parse_args(argv)
    options = BuildOptions()
    overrides = {k: v for k, v in (("edge_length_fac", args.edge_length_fac), ("epsilon", args.epsilon)) if v}
    if overrides:
        from dataclasses import replace

        options = replace(options, **overrides)
    print(f"options: {options.to_dict()}")
    base = baseline_seconds(options)
    print(f"baseline: fTetWild on icosphere(2) = {base:.3f} CPU s (mean of {BASELINE_REPEATS})")
    for preset in args.presets:
        fam_cost, stages, failures = measure(preset, args.per_family, options)
        n = sum(c for c, _ in fam_cost.values())
        cpu = sum(c * m for c, m in fam_cost.values())
        wall = cpu / args.workers
        print(f"\n== {preset}: {n} entries, sample of {len(stages['prepare'])} shapes")
        print(f"  {'stage':16s} {'mean CPU s':>10s} {'max':>8s} {'x baseline':>10s}")
        for s in STAGES:
            if stages[s]:
                mean = sum(stages[s]) / len(stages[s])
                print(f"  {s:16s} {mean:10.3f} {max(stages[s]):8.3f} {mean / base:10.2f}")
        print(f"  {'family':12s} {'count':>6s} {'CPU s/entry':>12s} {'x baseline':>10s}")
        for family, (count, mean) in fam_cost.items():
            print(f"  {family:12s} {count:6d} {mean:12.2f} {mean / base:10.2f}")
        print(f"  projected build: {cpu:.0f} CPU s = {wall / 60:.1f} min on {args.workers} workers "
              f"({cpu / n / base:.2f} x baseline per entry; ratio projected/baseline = {wall / base:.0f})")
        for f in failures:
            print(f"  sample failure: {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
