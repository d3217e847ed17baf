"""The error of the physics a lookup returns, against the converged ground truth.

The ground truth is :mod:`bench.ground_truth` (exact inertia of the query
mesh; quadratic tetrahedra on finer fTetWild meshes than the builder's, with
a convergence check), never the builder's pipeline run on the query. The
builder's pipeline still runs on some queries, for its timings only: the cost
of computing the physics online (:func:`online_timings`).

A lookup's physics is the retrieved entry's payload expressed in the query's
frame, :meth:`shapedb.payload.Physics.in_query_frame`, by a similarity
(``adapt="similarity"``, the paper's mapping) or by the affine adaptation
when the SDK offers it (``adapt="affine"``; :func:`adapt_modes`).

Errors (per query; see :func:`errors`):

- ``inertia_tensor``: ``||I - I_gt||_F / ||I_gt||_F`` of the inertia tensor
  handed back (about its centre of mass, at the material density, in the
  query's frame) against the exact one;
- ``inertia``: max over the three sorted principal moments of ``|l - l_gt| / l_gt``;
- ``freq``: mean over the first 6 non-rigid modes of ``|f - f_gt| / f_gt``
  (``freq_max``: their max); ``cents``: mean over them of
  ``|1200 log2(f / f_gt)|`` (``cents_max``);
- ``volume``: ``|V_tet - V| / V`` of the tet mesh handed back against the
  query's exact volume; ``volume_gt``: the same for the ground truth's finest
  tet mesh (fTetWild's envelope error).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import numpy as np

from bench.ground_truth import GTSettings
from builder.materials import Material
from builder.pipeline import BuildOptions, run_task
from builder.shapes import Task
from shapedb.payload import Physics, decode_physics

N_FREQ = 6
ONLINE_STAGES = ("prepare", "normalize", "tetrahedralize", "mass_check", "modal", "collision")
"""Stages of run_task that computing physics online needs (not describe, not encode)."""
ADAPT_MODES = ("similarity", "affine")
ERROR_KEYS = ("inertia", "inertia_tensor", "freq", "freq_max", "cents", "cents_max", "volume", "volume_gt")


def build_options(manifest):
    """The BuildOptions a database was built with (from its manifest)."""
    tet = manifest.get("tetra", {})
    coll = manifest.get("collision", {})
    kw = {}
    if "edge_length_fac" in tet:
        kw["edge_length_fac"] = float(tet["edge_length_fac"])
    if "epsilon" in tet:
        kw["epsilon"] = float(tet["epsilon"])
    if manifest.get("modes"):
        kw["n_modes"] = int(manifest["modes"])
    mat = material_of(manifest)
    if mat is not None:
        kw["material"] = mat
    if manifest.get("grid"):
        kw["grid"] = int(manifest["grid"])
    if coll.get("max_pieces"):
        kw["max_pieces"] = int(coll["max_pieces"])
    if coll.get("sectors"):
        kw["sectors"] = int(coll["sectors"])
    return BuildOptions(**kw)


def material_of(manifest):
    """The Material of a database manifest, or None when it names none."""
    mat = manifest.get("material")
    if not mat:
        return None
    return Material(str(mat["name"]), float(mat["young"]), float(mat["poisson"]), float(mat["density"]))


def gt_settings(options, levels=None, order=2):
    """GTSettings for a database built with ``options`` (its material; finer than its edge length)."""
    kw = {"material": options.material, "builder_edge_length_fac": float(options.edge_length_fac),
          "order": int(order)}
    if levels is not None:
        kw["levels"] = tuple(levels)
    return GTSettings(**kw)


def adapt_modes():
    """The adaptations :meth:`Physics.in_query_frame` offers: ``("similarity",)`` or both ADAPT_MODES."""
    params = inspect.signature(Physics.in_query_frame).parameters
    return ADAPT_MODES if "adapt" in params else ADAPT_MODES[:1]


@dataclass(frozen=True)
class PhysicsSummary:
    """What the errors compare: in the query's frame, at the material density.

    principal : (3,) float64, sorted principal moments of inertia
    inertia : (3, 3) float64, about the centre of mass
    freqs : (k,) float64, non-rigid frequencies (Hz)
    tet_volume_ratio : float, volume of the tet mesh handed back / the query's volume
    stretch : dict or None, the adaptation's report (``shapedb.adapt.Adaptation.as_dict``; affine only)
    surface : ((n, 3) float64, (m, 3) int64), the adapted surface in the query's frame
    """

    principal: np.ndarray
    inertia: np.ndarray
    freqs: np.ndarray
    tet_volume_ratio: float
    surface: tuple
    stretch: dict | None = None


def _tet_volume(v, t):
    t = np.asarray(t, dtype=np.int64)
    a, b, c, d = (v[t[:, i]] for i in range(4))
    return float(np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)).sum() / 6.0)


def summarize(physics_n, T, query_volume, adapt="similarity", moments=None, match=None):
    """PhysicsSummary of a normalized-frame Physics adapted to a query of normalization T (4, 4).

    Parameters
    ----------
    physics_n : Physics, frame "normalized"
    T : (4, 4) float64
    query_volume : float, the query's exact volume
    adapt : one of :func:`adapt_modes`
    moments : (3,) float64, the query's normalized principal moments (what the affine adaptation needs)
    match : (kind, distance) or (kind, distance, genus) of the match, or None: the adaptation's distance
        and topology guards (as the service applies them; genus is the query's)
    """
    T = np.asarray(T, dtype=np.float64)
    if adapt not in adapt_modes():
        raise ValueError(f"adapt must be one of {adapt_modes()}, got {adapt!r}")
    if len(adapt_modes()) == 1:
        ph = physics_n.in_query_frame(T)
    elif adapt == "similarity":
        ph = physics_n.in_query_frame(T, adapt="similarity")
    else:
        kind, distance, genus = (tuple(match) + (None,))[:3] if match is not None else (None, None, None)
        ph = physics_n.in_query_frame(T, moments=moments, adapt=adapt, kind=kind, distance=distance, genus=genus)
    inertia = np.asarray(ph.inertia, dtype=np.float64)  # at the material density, about the centre
    info = getattr(ph, "adaptation", None)
    return PhysicsSummary(np.linalg.eigvalsh((inertia + inertia.T) / 2), inertia,
                          np.asarray(ph.frequencies_hz, dtype=np.float64),
                          _tet_volume(np.asarray(ph.tet_vertices, dtype=np.float64), ph.tets) / query_volume,
                          (np.asarray(ph.surface_vertices, dtype=np.float64),
                           np.asarray(ph.surface_faces, dtype=np.int64)),
                          info.as_dict() if info is not None and adapt != "similarity" else None)


def lookup_summary(blob, T, query_volume, adapt="similarity", moments=None, match=None):
    """PhysicsSummary of an entry's payload blob adapted to a query of normalization T (4, 4)."""
    return summarize(decode_physics(blob), T, query_volume, adapt, moments, match)


def inertia_errors(inertia, gt_inertia):
    """``(tensor, principal)`` relative errors of a (3, 3) inertia against the exact one."""
    inertia, gt_inertia = np.asarray(inertia, dtype=np.float64), np.asarray(gt_inertia, dtype=np.float64)
    p = np.linalg.eigvalsh((inertia + inertia.T) / 2)
    p_gt = np.linalg.eigvalsh((gt_inertia + gt_inertia.T) / 2)
    return (float(np.linalg.norm(inertia - gt_inertia) / np.linalg.norm(gt_inertia)),
            float(np.max(np.abs(p - p_gt) / p_gt)))


def frequency_errors(freqs, gt_freqs, n=N_FREQ):
    """Relative and cent errors of the first ``n`` frequencies: dict freq, freq_max, cents, cents_max."""
    f, g = np.asarray(freqs, dtype=np.float64), np.asarray(gt_freqs, dtype=np.float64)
    k = min(n, len(f), len(g))
    if k == 0:
        raise ValueError(f"no frequency to compare ({len(f)} returned, {len(g)} in the ground truth)")
    rel = np.abs(f[:k] - g[:k]) / g[:k]
    cents = np.abs(1200.0 * np.log2(f[:k] / g[:k]))
    return {"freq": float(rel.mean()), "freq_max": float(rel.max()),
            "cents": float(cents.mean()), "cents_max": float(cents.max())}


def errors(got, gt):
    """Errors of a lookup (PhysicsSummary) against a converged GroundTruth: dict of ERROR_KEYS."""
    tensor, principal = inertia_errors(got.inertia, gt.mass["inertia"])
    finest = gt.levels[-1] if gt.levels else {}
    vol_gt = abs(finest.get("tet_volume", float("nan")) / gt.mass["volume"] - 1.0)
    out = {"inertia": principal, "inertia_tensor": tensor, "volume": float(abs(got.tet_volume_ratio - 1.0)),
           "volume_gt": float(vol_gt)}
    out.update(frequency_errors(got.freqs, gt.freqs) if gt.ok else
               {k: float("nan") for k in ("freq", "freq_max", "cents", "cents_max")})
    return out


def online_timings(qid, vertices, faces, options):
    """Stage timings of the builder's pipeline on a query: dict (``timings``, ``online_s``, ``ok``, ``reason``).

    Only the time is used: it is the cost of computing the physics online, which a lookup saves.
    """
    task = Task(0, "query", {}, qid, np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64))
    res = run_task(task, options)
    online = float(sum(res.timings.get(s, 0.0) for s in ONLINE_STAGES))
    return {"qid": qid, "ok": bool(res.ok), "reason": "" if res.ok else f"{res.stage}: {res.reason}",
            "timings": dict(res.timings), "online_s": online}
