"""Pitch of the sound of a lookup against the converged ground truth, in cents.

For each query of the seeded sets of ``bench/queries.py`` (in-family off grid,
fragments, out-of-family, real meshes), the lookup is what the service does for
one mesh (``bench/eval_timing.py``, ``lookup_in_process``): the SDK's improved-voxel
descriptor, the exact index search over the database, the entry's payload in the
query's frame with the SDK's default (affine) adaptation and its distance guard,
at the material's density. Three hits on the query's mesh (the default hit of
:func:`shapedb.sound.default_impact` and two seeded random surface vertices struck
along random directions, all at t = 0) are synthesized with that physics
(:func:`shapedb.sound.sound_model` with the stored radiation moments, the listener
of :func:`shapedb.sound.default_listener`).

The pitch of each of the first 6 modes is measured on the synthesized sound:
the largest peak of the Hann-windowed, 4x zero-padded spectrum inside the mode's
window (between the geometric midpoints to its neighbouring modes, the sound's
7th and later modes included), refined by a
parabola through the log magnitudes of its three bins. A mode is heard when its
peak is a local maximum inside the window and within 60 dB of the loudest peak.

The reference is the ground truth of ``bench/ground_truth.py`` (quadratic tets on
finer fTetWild meshes than the builder's, two resolutions within 1 %): its first
6 frequencies, rescaled to the material (:func:`shapedb.materials.rescale_frequencies`)
and damped (``f sqrt(1 - xi^2)``), the pitch at which a mode of that frequency rings.
The error of a mode is ``1200 log2(f_heard / f_gt)``; the measurement's own error is
the same against the lookup model's damped frequencies (``--self-check`` column).
Only converged ground truths count.

    .venv/bin/python bench/eval_sound.py --db data/tiny [--queries 8] [--sets in_family fragment ...] [--on-grid 4]
        [--material steel] [--gt-cache DIR] [--gt-workers 2] [--json out.json]

Prints per set: queries, modes heard / compared, median and p90 of |cents| over the
modes, median of the per-query mean, and the measurement's own error. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.eval_physics import build_options, gt_settings  # noqa: E402
from bench.ground_truth import default_cache_dir, ground_truths  # noqa: E402
from bench.queries import SETS, db_families, query_sets  # noqa: E402
from service.indexes import build_indexes  # noqa: E402
from shapedb.geometry import describe  # noqa: E402
from shapedb.materials import material_by_name, material_of, rescale_frequencies  # noqa: E402
from shapedb.payload import decode_physics  # noqa: E402
from shapedb.sound import MAX_SAMPLE_RATE, default_impact, default_listener, sound_model, synthesize  # noqa: E402
from store.reader import DatabaseReader  # noqa: E402

N_MODES = 6
VARIANT = "improved_voxel/surface"
AUDIBLE_DB = 60.0
"""A mode's peak within this many dB of the loudest peak counts as heard."""
PAD = 4
"""Zero padding of the FFT (its length is PAD x the number of samples)."""


def lookup_physics(q, vi, reader, grid, density):
    """(entry id, descriptor distance, Physics in the query's frame) of the lookup of one query
    (``vi``: the service's improved-voxel VariantIndex)."""
    desc = describe(q.vertices, q.faces, "improved_voxel", grid, "surface")
    res = vi.index.search([(f.bits, f.centroids) for f in desc.frames], k=1, mode="exact", genus=desc.genus)
    hit = res[0]
    entry = int(vi.row_ids[hit.entry_id])
    T = desc.frames[hit.frame_index].T
    ph = decode_physics(reader.payload_bytes(entry)).in_query_frame(
        T, density=density, moments=desc.moments, kind="improved_voxel", distance=float(hit.distance),
        genus=desc.genus, db_genus=vi.genus_of(hit.entry_id))
    return entry, float(hit.distance), ph


def hits(q, center, seed):
    """Three impacts (points (3, 3), impulses (3, 3) N s): the default hit and two seeded random ones."""
    point, inward = default_impact(q.vertices, q.faces, center)
    rng = np.random.default_rng(seed)
    pick = q.vertices[rng.integers(len(q.vertices), size=2)]
    dirs = rng.normal(size=(2, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return np.vstack([point, pick]), 0.01 * np.vstack([inward, dirs])


def sample_rate_for(f_top):
    """Samples per second putting ``f_top`` Hz below 0.4 of it (at least 44.1 kHz, at most MAX_SAMPLE_RATE)."""
    return int(min(MAX_SAMPLE_RATE, max(44100, int(np.ceil(f_top / 0.4 / 1000.0)) * 1000)))


def measured_pitches(samples, rate, expected, others):
    """Pitch (Hz) of each expected mode in ``samples``, and whether it is heard: (k,) float64, (k,) bool.

    expected : (k,) float64 Hz, sorted; others : (j,) float64 Hz, the sound's other modes (the window
    of a mode ends halfway, geometrically, to the nearest mode on each side)
    """
    every = np.sort(np.concatenate([expected, others]))
    below = np.array([every[every < f].max(initial=f / 2.25) for f in expected])
    above = np.array([every[every > f].min(initial=f * 2.25) for f in expected])
    lo, hi = np.sqrt(below * expected), np.sqrt(above * expected)
    n = len(samples)
    spec = np.abs(np.fft.rfft(samples * np.hanning(n), PAD * n))
    logmag = np.log(spec + 1e-300)
    df = rate / (PAD * n)
    top = float(spec.max())
    out, heard = np.full(len(expected), np.nan), np.zeros(len(expected), dtype=bool)
    for m, (a, b) in enumerate(zip(lo, hi)):
        i0, i1 = max(int(np.ceil(a / df)), 1), min(int(np.floor(b / df)), len(spec) - 2)
        if i1 <= i0:
            continue
        i = i0 + int(np.argmax(spec[i0:i1 + 1]))
        y0, y1, y2 = logmag[i - 1], logmag[i], logmag[i + 1]
        denom = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / denom if denom < 0 else 0.0
        out[m] = (i + shift) * df
        heard[m] = (i0 < i < i1 and spec[i] >= spec[i - 1] and spec[i] >= spec[i + 1]
                    and 20 * np.log10(spec[i] / top) >= -AUDIBLE_DB)
    return out, heard


def evaluate_query(q, gt, lookup, material, built, seed):
    """Per-mode record of one query: dict (or None when the lookup's sound has fewer than 6 ringing modes)."""
    entry, dist, ph = lookup
    ph = ph.with_radiation_moments()  # a stretched answer leaves them to be computed
    listener = default_listener(ph.radiation_moments)
    model = sound_model(ph, listener, material)
    omega_d = model.omega_d[:N_MODES]
    rate = sample_rate_for(float(omega_d.max() / (2 * np.pi)))
    ringing = model.rings[:N_MODES] & (omega_d < np.pi * rate) & (omega_d > 0)
    if not ringing.all():
        return {"qid": q.qid, "set": q.set, "entry_id": entry, "skipped": "a first-6 mode does not ring"}
    expected = omega_d / (2 * np.pi)
    rest = model.omega_d[N_MODES:][model.rings[N_MODES:] & (model.omega_d[N_MODES:] < np.pi * rate)] / (2 * np.pi)
    spacing = float(np.min(np.abs(np.diff(np.sort(expected))) / expected[1:])) if N_MODES > 1 else 1.0
    duration = float(np.clip(40.0 / (max(spacing, 1e-3) * expected[0]), 0.5, 4.0))
    points, impulses = hits(q, ph.center, seed)
    samples = synthesize(model, points, impulses, np.zeros(len(points)), duration, rate)
    f_heard, heard = measured_pitches(samples, rate, expected, rest)
    f_gt = rescale_frequencies(gt.freqs[:N_MODES], built, material)
    w_gt = 2 * np.pi * f_gt
    f_gt_d = f_gt * np.sqrt(np.clip(1.0 - material.damping_ratio(w_gt) ** 2, 0.0, None))
    return {"qid": q.qid, "set": q.set, "kind": q.kind, "entry_id": entry, "distance": dist,
            "stretched": bool(ph.adaptation is not None and ph.adaptation.applied), "rate": rate,
            "duration": duration, "heard": heard.tolist(),
            "cents": (1200 * np.log2(f_heard / f_gt_d)).tolist(),
            "self_cents": (1200 * np.log2(f_heard / expected)).tolist(),
            "modal_cents": (1200 * np.log2(model.frequencies_hz[:N_MODES] / f_gt)).tolist()}


def summary(rows):
    """Per-set figures of the per-query records: dict set -> dict."""
    out = {}
    for s in sorted({r["set"] for r in rows}, key=lambda x: (SETS + ("on_grid",)).index(x)):
        rs = [r for r in rows if r["set"] == s and "cents" in r]
        heard = np.concatenate([np.asarray(r["heard"]) for r in rs]) if rs else np.zeros(0, dtype=bool)
        cents = np.abs(np.concatenate([np.asarray(r["cents"]) for r in rs])) if rs else np.zeros(0)
        selfc = np.abs(np.concatenate([np.asarray(r["self_cents"]) for r in rs])) if rs else np.zeros(0)
        modal = np.abs(np.concatenate([np.asarray(r["modal_cents"]) for r in rs])) if rs else np.zeros(0)
        per_query = [float(np.mean(np.abs(np.asarray(r["cents"])[np.asarray(r["heard"])])))
                     for r in rs if any(r["heard"])]
        c = cents[heard]
        out[s] = {"queries": len(rs), "skipped": sum(1 for r in rows if r["set"] == s and "cents" not in r),
                  "modes_heard": int(heard.sum()), "modes": int(heard.size),
                  "median_cents": float(np.median(c)) if c.size else float("nan"),
                  "p90_cents": float(np.percentile(c, 90)) if c.size else float("nan"),
                  "median_query_mean_cents": float(np.median(per_query)) if per_query else float("nan"),
                  "modal_median_cents": float(np.median(modal[heard])) if c.size else float("nan"),
                  "self_check_max_cents": float(selfc[heard].max()) if c.size else float("nan"),
                  "stretched": sum(1 for r in rs if r.get("stretched"))}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--db", required=True)
    ap.add_argument("--queries", type=int, default=8, help="queries per set")
    ap.add_argument("--sets", nargs="*", default=list(SETS), choices=list(SETS))
    ap.add_argument("--on-grid", type=int, default=0,
                    help="also this many queries of the diagnostic on_grid set (shapes at the database's grid points)")
    ap.add_argument("--material", default="steel")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gt-cache", default=default_cache_dir())
    ap.add_argument("--gt-workers", type=int, default=1)
    ap.add_argument("--json", default=None, help="write the per-query records and the summary here")
    args = ap.parse_args(argv)
    t0 = time.time()
    print(f"load average before {os.getloadavg()}", flush=True)
    reader = DatabaseReader(args.db)
    manifest = reader.manifest
    families, k = db_families(manifest)
    sets = query_sets(families, k, {s: (args.queries if s in args.sets else 0) for s in SETS}, args.seed,
                      diagnostic=args.on_grid)
    queries = [q for s in (*args.sets, *(("on_grid",) if args.on_grid else ())) for q in sets[s]]
    options = build_options(manifest)
    settings = gt_settings(options)
    print(f"{len(queries)} queries ({', '.join(args.sets)}) on {args.db} ({manifest.get('entries')} entries); "
          f"ground truth {settings.levels} P{settings.order}, cache {args.gt_cache}", flush=True)
    gts = ground_truths(queries, settings, args.gt_cache, workers=args.gt_workers,
                        progress=lambda line: print(f"  [{time.time() - t0:.0f} s] {line}", flush=True))
    vi = build_indexes(reader)[VARIANT]
    material = material_by_name(args.material)
    built = material_of(manifest["material"])
    rows = []
    for i, (q, gt) in enumerate(zip(queries, gts)):
        if not gt.converged:
            rows.append({"qid": q.qid, "set": q.set, "skipped": f"ground truth: {gt.reason}"})
            continue
        lookup = lookup_physics(q, vi, reader, int(manifest.get("grid", 10)), material.density)
        rows.append(evaluate_query(q, gt, lookup, material, built, args.seed + i))
    table = summary(rows)
    print(f"\n{args.material}, first {N_MODES} modes, |cents| of the sound's pitch against the ground truth "
          f"({args.db})")
    print(f"{'set':<14} {'queries':>7} {'skipped':>7} {'heard':>9} {'median':>8} {'p90':>8} {'query mean':>10} "
          f"{'modal':>7} {'self max':>8} {'stretched':>9}")
    for s, r in table.items():
        print(f"{s:<14} {r['queries']:>7} {r['skipped']:>7} {r['modes_heard']:>4}/{r['modes']:<4} "
              f"{r['median_cents']:>8.1f} {r['p90_cents']:>8.1f} {r['median_query_mean_cents']:>10.1f} "
              f"{r['modal_median_cents']:>7.1f} {r['self_check_max_cents']:>8.2f} {r['stretched']:>9}")
    print(f"load average after {os.getloadavg()}; {time.time() - t0:.0f} s", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"summary": table, "queries": rows, "db": args.db, "material": args.material}, fh, indent=1)
    reader.close()


if __name__ == "__main__":
    main()
