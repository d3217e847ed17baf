"""The evaluation's ground truth (``bench/ground_truth.py``) against analytic references.

Cases
-----
``beam``
    Free-free steel beam of square section, length 1 m, L/h = 10 and 20,
    against the converged 1D Timoshenko model of
    ``tests/builder/analytic.py`` (Cowper's shear coefficient): the first two
    bending pairs (modes 1-2 and 3-4 of the 3D body, each pair's mean).
``sphere``
    Free steel sphere (icosphere, 3 subdivisions, radius 1 m), lowest
    torsional mode l = 2: ``omega R / c_s = 2.5011``, 5-fold degenerate (modes
    1-5); ``R`` is the radius of the sphere of the faceted surface's volume.

For each case every level of the ladder is solved (P2 by default, cached like
the evaluation's ground truth) and the verdict of :func:`ground_truth` with
the evaluation's settings is given. ``python bench/eval_gt_check.py``
prints the Markdown table of ``docs/evaluation/ground_truth.md``.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.ground_truth import GTCache, GTSettings, cached_level, default_cache_dir, ground_truth, mesh_digest  # noqa: E402
from builder.materials import STEEL  # noqa: E402

SPHERE_TORSIONAL_L2_ETA = 2.5011
LADDER = (0.09, 0.07, 0.05, 0.035)
SPHERE_LADDER = LADDER[:3]
"""The sphere is within 0.05 % from the coarsest level; its P2 solve at 0.035 did not end within 20 minutes here."""


def beam_case(slenderness, material=STEEL):
    """(vertices, faces, reference) of the L/h beam; reference: (2,) Hz, the first two Timoshenko bending modes."""
    import trimesh

    from tests.builder.analytic import timoshenko_free_free

    h = 1.0 / slenderness
    m = trimesh.creation.box((1.0, h, h))
    ref = timoshenko_free_free(1.0, h, material.young, material.poisson, material.density, n_modes=2)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64), ref


def beam_errors(freqs, ref):
    """Relative errors (2,) of the means of modes (1, 2) and (3, 4) against the two Timoshenko modes."""
    f = np.asarray(freqs, dtype=np.float64)
    return np.array([f[:2].mean(), f[2:4].mean()]) / ref - 1.0


def sphere_case(material=STEEL, subdivisions=3):
    """(vertices, faces, reference Hz) of the icosphere; the reference uses its volume-equivalent radius."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    radius = (3.0 * m.volume / (4.0 * math.pi)) ** (1.0 / 3.0)
    ref = SPHERE_TORSIONAL_L2_ETA * material.shear_wave_speed / (2.0 * math.pi * radius)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64), ref


def sphere_errors(freqs, ref):
    """Relative errors (5,) of modes 1-5 against the l = 2 torsional frequency."""
    return np.asarray(freqs[:5], dtype=np.float64) / ref - 1.0


def ladder(vertices, faces, settings, levels, cache):
    """Every level of ``levels`` solved (cached): list of solve_level dicts."""
    digest = mesh_digest(vertices, faces)
    return [cached_level(vertices, faces, digest, settings, fac, cache)[0] for fac in levels]


def cases():
    """name -> (vertices, faces, reference, error function, label of the compared modes, ladder)."""
    out = {}
    for s in (10, 20):
        v, f, ref = beam_case(s)
        out[f"beam L/h={s}"] = (v, f, ref, beam_errors, "bending pairs 1, 2 (Timoshenko)", LADDER)
    v, f, ref = sphere_case()
    out["sphere"] = (v, f, ref, sphere_errors, "torsional l=2, modes 1-5", SPHERE_LADDER)
    return out


def table(settings, cache=None, names=None):
    """Markdown lines of the check (every case, every level, then the evaluation's verdict)."""
    cache = cache or GTCache(None)
    L = [f"| case | compared modes | edge length | tets | P{settings.order} error per mode | solve s |",
         "|---|---|---|---|---|---|"]
    verdicts = []
    for name, (v, f, ref, err, label, levels) in cases().items():
        if names and name not in names:
            continue
        for rec in ladder(v, f, settings, levels, cache):
            e = err(rec["freqs"], ref) if rec["ok"] else None
            es = ", ".join(f"{100 * x:+.2f}%" for x in e) if e is not None else rec["reason"]
            L.append(f"| {name} | {label} | {rec['fac']} | {rec['tets']} | {es} | {rec['seconds']:.1f} |")
        g = ground_truth(name, v, f, settings, cache)
        e = err(g.freqs, ref)
        verdicts.append(f"- {name}: levels {[r['fac'] for r in g.levels]} -> "
                        f"{'converged' if g.converged else 'UNCONVERGED'} (last two differ by "
                        f"{100 * g.disagreement:.2f}%); ground truth error "
                        + ", ".join(f"{100 * x:+.2f}%" for x in e))
    return L + [""] + verdicts


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gt-cache", default=default_cache_dir())
    ap.add_argument("--order", type=int, default=2, choices=(1, 2))
    ap.add_argument("--cases", nargs="+", default=None)
    args = ap.parse_args(argv)
    settings = GTSettings(order=args.order)
    lines = table(settings, cache=GTCache(args.gt_cache or None), names=args.cases)
    print(f"Evaluation settings: levels {settings.levels}, epsilon {settings.epsilon}, P{settings.order}, "
          f"tol {100 * settings.tol:g}%. Machine: {os.cpu_count()} CPUs, {platform.platform()}.\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
