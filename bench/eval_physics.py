"""Ground-truth physics of a query, and the error of the physics a lookup returns.

The ground truth is computed on the query itself by the builder's own code
path, :func:`builder.pipeline.run_task` (normalize, fTetWild, mass check,
modal analysis, collision shape) with the database's build options, and
brought back to the query's frame by the same
:meth:`shapedb.payload.Physics.in_query_frame` as a lookup. Its stage
timings are the cost of computing the physics online.

Errors (all relative, per query):

- ``inertia``: max over the three principal moments (sorted eigenvalues of
  the inertia tensor at the material density) of ``|l - l_gt| / l_gt``;
- ``inertia_tensor``: ``||I - I_gt||_F / ||I_gt||_F`` (also penalizes
  principal axes that the frame choice rotated);
- ``freq``: mean over the first 6 non-rigid modes of ``|f - f_gt| / f_gt``
  (``freq_max``: their max);
- ``volume``: ``|V_tet - V| / V`` of the tet mesh the lookup hands back
  (the entry's tet mesh mapped to the query frame) against the query's exact
  volume ``V`` (``in_query_frame`` itself reports ``V = L^3`` by
  construction, so comparing those would be 0 always); ``volume_gt`` is the
  same for the ground truth's own tet mesh (fTetWild's envelope error).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import msgpack
import numpy as np

from builder.materials import Material
from builder.pipeline import BuildOptions, run_task
from builder.shapes import Task
from shapedb.payload import decode_physics
from shapedb.wire import decode_array

N_FREQ = 6
ONLINE_STAGES = ("prepare", "normalize", "tetrahedralize", "mass_check", "modal", "collision")
"""Stages of run_task that computing physics online needs (not describe, not encode)."""


def build_options(manifest):
    """The BuildOptions a database was built with (from its manifest)."""
    tet = manifest.get("tetra", {})
    coll = manifest.get("collision", {})
    mat = manifest.get("material")
    kw = {}
    if "edge_length_fac" in tet:
        kw["edge_length_fac"] = float(tet["edge_length_fac"])
    if "epsilon" in tet:
        kw["epsilon"] = float(tet["epsilon"])
    if manifest.get("modes"):
        kw["n_modes"] = int(manifest["modes"])
    if mat:
        kw["material"] = Material(str(mat["name"]), float(mat["young"]), float(mat["poisson"]), float(mat["density"]))
    if manifest.get("grid"):
        kw["grid"] = int(manifest["grid"])
    if coll.get("max_pieces"):
        kw["max_pieces"] = int(coll["max_pieces"])
    if coll.get("sectors"):
        kw["sectors"] = int(coll["sectors"])
    return BuildOptions(**kw)


@dataclass(frozen=True)
class PhysicsSummary:
    """What the errors compare: in the query's frame, at the material density.

    principal : (3,) float64, sorted principal moments of inertia
    inertia : (3, 3) float64
    freqs : (k,) float64, non-rigid frequencies (Hz)
    volume : float, as reported (L^3, the query's volume)
    tet_volume_ratio : float, volume of the tet mesh / the volume it stands for
        (the normalized payload's tet volume, 1 for a perfect mesh)
    """

    principal: np.ndarray
    inertia: np.ndarray
    freqs: np.ndarray
    volume: float
    tet_volume_ratio: float = 1.0


def summarize(physics_n, T):
    """PhysicsSummary of a normalized-frame Physics adapted to a query of normalization T (4, 4)."""
    physics_q = physics_n.in_query_frame(np.asarray(T, dtype=np.float64))
    inertia = np.asarray(physics_q.inertia, dtype=np.float64)
    return PhysicsSummary(np.linalg.eigvalsh((inertia + inertia.T) / 2), inertia,
                          np.asarray(physics_q.frequencies_hz, dtype=np.float64), float(physics_q.volume),
                          float(physics_n.volume))


@dataclass
class GroundTruth:
    """Result of the online computation on one query (picklable).

    ok : bool; reason : str, stage and error when not ok
    summary : PhysicsSummary or None
    timings : dict stage -> seconds (run_task's)
    online_seconds : float, sum over ONLINE_STAGES
    n_tets : int, n_pieces : int, collision_method : str
    """

    qid: str
    ok: bool
    reason: str = ""
    summary: PhysicsSummary | None = None
    timings: dict = field(default_factory=dict)
    online_seconds: float = float("nan")
    n_tets: int = 0
    n_pieces: int = 0
    collision_method: str = ""


def ground_truth(qid, vertices, faces, options):
    """Compute the physics of a query mesh with the builder's pipeline.

    Parameters
    ----------
    qid : str
    vertices : (n, 3) float64, faces : (m, 3) int64, the query in its own frame
    options : BuildOptions

    Returns
    -------
    GroundTruth
    """
    task = Task(0, "query", {}, qid, np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64))
    res = run_task(task, options)
    online = float(sum(res.timings.get(s, 0.0) for s in ONLINE_STAGES))
    if not res.ok:
        return GroundTruth(qid, False, f"{res.stage}: {res.reason}", timings=res.timings, online_seconds=online)
    blob = res.records[2]
    raw = msgpack.unpackb(blob, raw=False, strict_map_key=False)
    source_T = decode_array(raw["mass"]["source_T"], "source_T", "<f8", (4, 4))
    ph = decode_physics(raw)
    summary = summarize(ph, source_T)
    return GroundTruth(qid, True, "", summary, res.timings, online, int(len(ph.tets)), int(len(ph.pieces)),
                       ph.collision_method)


def _ground_truth_star(args):
    return ground_truth(*args)


def ground_truths(queries, options, workers=1):
    """Ground truths of many queries, in order, optionally in a process pool.

    Parameters
    ----------
    queries : list of bench.queries.Query
    options : BuildOptions
    workers : int

    Returns
    -------
    list of GroundTruth
    """
    args = [(q.qid, q.vertices, q.faces, options) for q in queries]
    if workers <= 1:
        return [ground_truth(*a) for a in args]
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(workers) as pool:
        return pool.map(_ground_truth_star, args, chunksize=1)


def lookup_summary(blob, T):
    """PhysicsSummary of an entry's payload blob adapted to a query of normalization T (4, 4)."""
    return summarize(decode_physics(blob), T)


def errors(got, gt):
    """Relative errors of a lookup against the ground truth: dict name -> float."""
    k = min(N_FREQ, len(got.freqs), len(gt.freqs))
    fe = np.abs(got.freqs[:k] - gt.freqs[:k]) / gt.freqs[:k]
    return {
        "inertia": float(np.max(np.abs(got.principal - gt.principal) / gt.principal)),
        "inertia_tensor": float(np.linalg.norm(got.inertia - gt.inertia) / np.linalg.norm(gt.inertia)),
        "freq": float(fe.mean()),
        "freq_max": float(fe.max()),
        "volume": float(abs(got.tet_volume_ratio - 1.0)),
        "volume_gt": float(abs(gt.tet_volume_ratio - 1.0)),
    }
