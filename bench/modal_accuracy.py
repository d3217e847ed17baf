"""Accuracy and cost of the builder's modal analysis on its own meshing settings.

Usage::

    python bench/modal_accuracy.py [--repeats 3]

For each reference case, the surface is meshed as the builder meshes an entry
(``BuildOptions``: fTetWild target edge, thin-solid refinement, envelope) and
solved with linear (P1) and quadratic (P2) tetrahedra. fTetWild is not
reproducible, so each case is meshed ``--repeats`` times and the range of the
errors is printed. References (``tests/builder/analytic.py``): a converged
Timoshenko beam, Leissa's free square plate, the sphere's l = 2 torsional mode.
A structured-mesh refinement study of the L/h = 20 beam shows P2's convergence
rate. Times are CPU seconds of the modal stage (assembly, eigen-solve and the
stretch sensitivities) in this process.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np
import trimesh
from skfem import MeshTet

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from builder.materials import STEEL  # noqa: E402
from builder.modal import modal_analysis  # noqa: E402
from builder.pipeline import BuildOptions  # noqa: E402
from builder.tetra import signed_volumes, tetrahedralize, thin_edge_length_fac  # noqa: E402
from tests.builder.analytic import LEISSA_FREE_SQUARE, SPHERE_TORSIONAL_L2_ETA, timoshenko_free_free  # noqa: E402

E, NU, RHO = STEEL.young, STEEL.poisson, STEEL.density


def builder_tets(mesh):
    o = BuildOptions()
    v = np.asarray(mesh.vertices)
    edge = thin_edge_length_fac(v, o.edge_length_fac, o.thickness_fac)
    return tetrahedralize(v, np.asarray(mesh.faces), edge_length_fac=edge, epsilon=o.epsilon)


def beam_errors(result, side):
    ref = timoshenko_free_free(1.0, side, E, NU, RHO, n_modes=2)
    f = result.frequencies_hz[:4].reshape(2, 2).mean(axis=1)
    return f / ref - 1.0


def plate_errors(result, t):
    d = E * t**3 / (12.0 * (1.0 - NU**2))
    lam = 2.0 * math.pi * result.frequencies_hz[:5] * math.sqrt(RHO * t / d)
    return lam / np.asarray(LEISSA_FREE_SQUARE) - 1.0


def sphere_errors(result, verts, tets):
    radius = (3.0 * signed_volumes(verts, tets).sum() / (4.0 * math.pi)) ** (1.0 / 3.0)
    x = verts - verts.mean(axis=0)
    along = np.einsum("kpi,pi->kp", result.modes, x) ** 2
    radial = np.sum(along / np.maximum(np.sum(x**2, axis=1), 1e-30), axis=1) / np.sum(result.modes**2, axis=(1, 2))
    torsional = np.flatnonzero(radial < 0.01)[:5]
    eta = 2.0 * math.pi * result.frequencies_hz[torsional] * radius / STEEL.shear_wave_speed
    return np.array([eta.mean() / SPHERE_TORSIONAL_L2_ETA - 1.0])


CASES = {
    "beam L/h = 10": (lambda: trimesh.creation.box((1.0, 0.1, 0.1)).subdivide().subdivide(),
                      lambda r, v, t: beam_errors(r, 0.1)),
    "beam L/h = 20": (lambda: trimesh.creation.box((1.0, 0.05, 0.05)).subdivide().subdivide(),
                      lambda r, v, t: beam_errors(r, 0.05)),
    "square plate t/a = 0.05": (lambda: trimesh.creation.box((1.0, 1.0, 0.05)).subdivide().subdivide(),
                                lambda r, v, t: plate_errors(r, 0.05)),
    "sphere, l = 2 torsion": (lambda: trimesh.creation.icosphere(3), sphere_errors),
}


def timed(fn):
    t0 = time.process_time()
    out = fn()
    return out, time.process_time() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    print("| case | tets | P1 error (max over modes) | P2 error (max over modes) | P1 CPU s | P2 CPU s |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, (make, errors) in CASES.items():
        rows = []
        for _ in range(args.repeats):
            v, t = builder_tets(make())
            r1, c1 = timed(lambda: modal_analysis(v, t, STEEL, 20, order=1))
            r2, c2 = timed(lambda: modal_analysis(v, t, STEEL, 20, order=2, stretch=True))
            rows.append((len(t), np.max(np.abs(errors(r1, v, t))), np.max(np.abs(errors(r2, v, t))), c1, c2))
        a = np.array(rows)
        print(f"| {name} | {int(a[:, 0].min())}-{int(a[:, 0].max())} | "
              f"{100 * a[:, 1].min():.1f}-{100 * a[:, 1].max():.1f} % "
              f"| {100 * a[:, 2].min():.2f}-{100 * a[:, 2].max():.2f} % | "
              f"{np.median(a[:, 3]):.2f} | {np.median(a[:, 4]):.2f} |")
    print()
    print("Structured refinement, beam L/h = 20 (6 tets per hex), P2, first two bending pairs:")
    print("| hexes | tets | pair 1 error | pair 2 error |")
    print("|---|---:|---:|---:|")
    for nx, ny in ((10, 1), (20, 2), (40, 4)):
        mesh = MeshTet.init_tensor(np.linspace(0, 1, nx + 1), np.linspace(0, 0.05, ny + 1),
                                   np.linspace(0, 0.05, ny + 1))
        r = modal_analysis(mesh.p.T.copy(), mesh.t.T.astype(np.int64), STEEL, 6)
        e = beam_errors(r, 0.05)
        print(f"| {nx}x{ny}x{ny} | {mesh.t.shape[1]} | {100 * e[0]:+.3f} % | {100 * e[1]:+.3f} % |")


if __name__ == "__main__":
    main()
