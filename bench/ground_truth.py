"""Converged physics of a query mesh, computed independently of the database's build settings.

The evaluation (``bench/evaluate.py``) judges what a lookup hands back
against this ground truth, never against the builder's own pipeline run on
the query (that would share the builder's discretization error).

Method
------
Inertia
    Exact: surface integrals of the query's closed triangle mesh
    (``trimesh``'s divergence-theorem integrals, independent of the SDK's
    :mod:`shapedb.geometry.mass`), at the material density, in the query's
    own frame.
Frequencies
    fTetWild (:func:`builder.tetra.tetrahedralize`) at an envelope of
    :attr:`GTSettings.epsilon` and a ladder of target edge lengths
    :attr:`GTSettings.levels`, all smaller than the builder's (its
    ``BuildOptions.edge_length_fac``, checked at construction); quadratic
    tetrahedra (:func:`builder.modal.modal_analysis` with ``order=2``), free
    boundary, the database's material. The first two levels are solved; the
    answer is *converged* when their first :attr:`GTSettings.n_freq`
    frequencies agree within :attr:`GTSettings.tol` (max over the modes of
    ``|f_coarse - f_fine| / f_fine``). Otherwise the next level is solved and
    compared with the previous one, once. The frequencies of the finest level
    solved are the ground truth; a query whose last comparison fails is
    reported as unconverged (and counted apart by the report).

Cache
-----
Every level of every query is stored as one small JSON file in a cache
directory (default ``~/.cache/shapedb-eval``; ``$SHAPEDB_EVAL_CACHE``),
under the SHA-256 of the query's vertex and face bytes and every setting
that changes the result (:func:`level_key`). A run that is stopped resumes
at the first level not stored; fTetWild is not bit-reproducible, so the
cache is also what makes two evaluations of the same queries agree.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from builder.materials import STEEL, Material

GT_VERSION = 2
"""Bump when the computation changes in a way the settings do not capture (invalidates the cache).

2: ``builder.tetra.tetrahedralize`` keeps only the face-connected body (edge-joined tets added hinge modes)."""
DEFAULT_CACHE = os.path.join(os.path.expanduser("~"), ".cache", "shapedb-eval")
CONVERGENCE_TOL = 0.01
"""Two resolutions agree when their first ``n_freq`` frequencies differ by at most this (relative)."""


def default_cache_dir():
    """``$SHAPEDB_EVAL_CACHE`` or ``~/.cache/shapedb-eval``."""
    return os.environ.get("SHAPEDB_EVAL_CACHE") or DEFAULT_CACHE


@dataclass(frozen=True)
class GTSettings:
    """What determines a ground truth besides the query mesh.

    levels : tuple of float, fTetWild target edge lengths relative to the bounding-box diagonal,
        coarse to fine (>= 2); every one below ``builder_edge_length_fac``
    epsilon : float, fTetWild envelope relative to the bounding-box diagonal
    order : int, element order of the modal analysis (2: quadratic tetrahedra)
    n_freq : int, frequencies compared and kept
    tol : float, relative agreement of two levels (:data:`CONVERGENCE_TOL`)
    material : Material
    builder_edge_length_fac : float, the database's edge length (``BuildOptions.edge_length_fac``)
    """

    levels: tuple = (0.07, 0.05, 0.035)
    epsilon: float = 1e-3
    order: int = 2
    n_freq: int = 6
    tol: float = CONVERGENCE_TOL
    material: Material = STEEL
    builder_edge_length_fac: float = 0.1

    def __post_init__(self):
        levels = tuple(float(x) for x in self.levels)
        object.__setattr__(self, "levels", levels)
        if len(levels) < 2:
            raise ValueError(f"levels must hold at least 2 edge lengths, got {levels}")
        if any(not 0.0 < x < self.builder_edge_length_fac for x in levels):
            raise ValueError(f"every level must be in (0, {self.builder_edge_length_fac}) (finer than the "
                             f"builder's edge length), got {levels}")
        if any(b >= a for a, b in zip(levels, levels[1:])):
            raise ValueError(f"levels must decrease (coarse to fine), got {levels}")
        if self.order not in (1, 2):
            raise ValueError(f"order must be 1 or 2, got {self.order!r}")
        if not 0.0 < self.epsilon < 1.0 or not 0.0 < self.tol < 1.0 or int(self.n_freq) < 1:
            raise ValueError(f"bad epsilon/tol/n_freq: {self.epsilon}, {self.tol}, {self.n_freq}")

    def key_dict(self, edge_length_fac):
        """The settings that change one level's result (JSON-able dict)."""
        m = self.material
        return {"v": GT_VERSION, "fac": float(edge_length_fac), "epsilon": float(self.epsilon),
                "order": int(self.order), "n_freq": int(self.n_freq),
                "material": [m.name, float(m.young), float(m.poisson), float(m.density)]}


def mesh_digest(vertices, faces):
    """SHA-256 hex digest of a mesh's ``(n, 3) float64`` vertex and ``(m, 3) int64`` face bytes."""
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"vertices must be (n, 3) and faces (m, 3), got {v.shape} and {f.shape}")
    h = hashlib.sha256()
    h.update(str(v.shape).encode() + v.tobytes() + str(f.shape).encode() + f.tobytes())
    return h.hexdigest()


def level_key(digest, settings, edge_length_fac):
    """Cache key (hex str) of one level of one mesh."""
    blob = json.dumps({"mesh": digest, **settings.key_dict(edge_length_fac)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


class GTCache:
    """One JSON file per solved level, ``<dir>/<key[:2]>/<key>.json``; ``directory=None`` keeps nothing."""

    def __init__(self, directory):
        self.directory = directory

    def _path(self, key):
        return os.path.join(self.directory, key[:2], key + ".json")

    def get(self, key):
        """The stored dict, or None."""
        if not self.directory:
            return None
        try:
            with open(self._path(key)) as fh:
                return json.load(fh)
        except (FileNotFoundError, json.JSONDecodeError):
            return None

    def put(self, key, value):
        if not self.directory:
            return
        path = self._path(key)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w") as fh:
            json.dump(value, fh)
        os.replace(tmp, path)


def exact_mass(vertices, faces, density):
    """Exact rigid-body properties of a closed mesh at ``density``, in its own frame.

    Parameters
    ----------
    vertices : (n, 3) float64, faces : (m, 3) int64, closed and outward
    density : float

    Returns
    -------
    dict: ``volume`` (float), ``mass`` (float), ``center`` (3,) float64, ``inertia`` (3, 3) float64
    about the centre of mass
    """
    import trimesh

    m = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64), process=False)
    mp = m.mass_properties
    volume = float(mp["volume"])
    if not volume > 0.0:
        raise ValueError(f"the mesh encloses no positive volume ({volume}); is it closed and outward?")
    # trimesh's inertia is about the centre of mass at density 1.
    return {"volume": volume, "mass": volume * density, "center": np.asarray(mp["center_mass"], dtype=np.float64),
            "inertia": np.asarray(mp["inertia"], dtype=np.float64) * density}


def solve_level(vertices, faces, settings, edge_length_fac):
    """Tets and the first frequencies of one mesh at one resolution: dict (JSON-able).

    Keys: ``fac``, ``tet_vertices``, ``tets``, ``tet_volume``, ``freqs`` (list of n_freq Hz),
    ``seconds`` (wall), ``ok``, ``reason``.
    """
    from builder.errors import BuilderError
    from builder.modal import modal_analysis
    from builder.tetra import tetrahedralize

    t0 = time.perf_counter()
    out = {"fac": float(edge_length_fac), "ok": False, "reason": "", "freqs": [], "tet_vertices": 0, "tets": 0,
           "tet_volume": float("nan")}
    v = np.asarray(vertices, dtype=np.float64)
    centre = v.mean(axis=0)  # conditioning only: frequencies do not depend on the position
    try:
        tv, tt = tetrahedralize(v - centre, faces, edge_length_fac=edge_length_fac, epsilon=settings.epsilon)
        out["tet_vertices"], out["tets"] = int(len(tv)), int(len(tt))
        a, b, c, d = (tv[tt[:, i]] for i in range(4))
        out["tet_volume"] = float(np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)).sum() / 6.0)
        res = modal_analysis(tv, tt, settings.material, n_modes=settings.n_freq, order=settings.order)
        out["freqs"] = [float(x) for x in res.frequencies_hz[: settings.n_freq]]
        out["ok"] = True
    except (BuilderError, ValueError, MemoryError) as exc:
        out["reason"] = f"{type(exc).__name__}: {exc}"
    out["seconds"] = time.perf_counter() - t0
    return out


def cached_level(vertices, faces, digest, settings, edge_length_fac, cache):
    """One level from the cache, or solved and stored: ``(solve_level dict, solved_now bool)``.

    digest : str, :func:`mesh_digest` of the mesh
    """
    key = level_key(digest, settings, edge_length_fac)
    rec = cache.get(key)
    if rec is not None:
        return rec, False
    rec = solve_level(vertices, faces, settings, edge_length_fac)
    cache.put(key, rec)
    return rec, True


def disagreement(coarse, fine):
    """``max_i |coarse_i - fine_i| / fine_i`` over the common modes (float; inf if none)."""
    c, f = np.asarray(coarse, dtype=np.float64), np.asarray(fine, dtype=np.float64)
    k = min(len(c), len(f))
    if k == 0:
        return float("inf")
    return float(np.max(np.abs(c[:k] - f[:k]) / f[:k]))


@dataclass
class GroundTruth:
    """Converged physics of one query (picklable, JSON-able through :meth:`to_dict`).

    qid : str
    ok : bool, frequencies available (the finest level solved succeeded)
    converged : bool, the last two levels agree within ``tol``
    reason : str, why not ok / not converged
    freqs : (n_freq,) float64, Hz, of the finest level solved
    mass : dict of :func:`exact_mass` (always available)
    levels : list of dict, one per level solved (:func:`solve_level` without the tets)
    disagreement : float, of the last comparison
    seconds : float, wall time of the levels solved in this process (0 when all came from the cache)
    """

    qid: str
    ok: bool
    converged: bool
    reason: str
    freqs: np.ndarray
    mass: dict
    levels: list = field(default_factory=list)
    disagreement: float = float("nan")
    seconds: float = 0.0

    def to_dict(self):
        d = asdict(self)
        d["freqs"] = [float(x) for x in self.freqs]
        d["mass"] = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.mass.items()}
        return d


def ground_truth(qid, vertices, faces, settings=GTSettings(), cache=None):
    """Converged ground truth of one query mesh (see the module docstring).

    Parameters
    ----------
    qid : str
    vertices : (n, 3) float64, faces : (m, 3) int64, closed and outward, in the query's frame
    settings : GTSettings
    cache : GTCache or None

    Returns
    -------
    GroundTruth
    """
    cache = cache or GTCache(None)
    mass = exact_mass(vertices, faces, settings.material.density)
    digest = mesh_digest(vertices, faces)
    solved, spent = [], 0.0

    def level(i):
        nonlocal spent
        rec, fresh = cached_level(vertices, faces, digest, settings, settings.levels[i], cache)
        spent += rec["seconds"] if fresh else 0.0
        solved.append(rec)
        return rec

    a, b = level(0), level(1)
    diff = disagreement(a["freqs"], b["freqs"]) if a["ok"] and b["ok"] else float("inf")
    if not diff <= settings.tol and len(settings.levels) > 2:
        a, b = b, level(2)
        diff = disagreement(a["freqs"], b["freqs"]) if a["ok"] and b["ok"] else float("inf")
    ok = bool(b["ok"])
    converged = ok and diff <= settings.tol
    if not ok:
        reason = f"level {b['fac']}: {b['reason']}"
    elif not converged:
        reason = (f"unconverged: levels {a['fac']} and {b['fac']} differ by {100 * diff:.2f}% "
                  f"(> {100 * settings.tol:g}%)" if a["ok"] else f"level {a['fac']}: {a['reason']}")
    else:
        reason = ""
    return GroundTruth(qid, ok, converged, reason, np.asarray(b["freqs"], dtype=np.float64), mass,
                       solved, diff if math.isfinite(diff) else float("nan"), spent)


def _star(args):
    qid, v, f, settings, directory = args
    return ground_truth(qid, v, f, settings, GTCache(directory))


def ground_truths(queries, settings=GTSettings(), cache_dir=None, workers=1, progress=None):
    """Ground truths of many queries, in order.

    Parameters
    ----------
    queries : list of bench.queries.Query
    settings : GTSettings
    cache_dir : str or None
    workers : int, processes (each solve is itself single-threaded)
    progress : callable(str) or None, called after each query

    Returns
    -------
    list of GroundTruth
    """
    jobs = [(q.qid, q.vertices, q.faces, settings, cache_dir) for q in queries]
    out = []
    if workers <= 1:
        for j in jobs:
            out.append(_star(j))
            if progress:
                progress(_line(out[-1], len(out), len(jobs)))
        return out
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(workers) as pool:
        for g in pool.imap(_star, jobs, chunksize=1):
            out.append(g)
            if progress:
                progress(_line(g, len(out), len(jobs)))
    return out


def _line(g, i, n):
    lv = ", ".join(f"{r['fac']}: {r['tets']} tets {r['seconds']:.0f} s" for r in g.levels)
    state = "converged" if g.converged else (g.reason or "failed")
    return f"  GT {i}/{n} {g.qid}: {state} ({100 * g.disagreement:.2f}%; {lv}; {g.seconds:.0f} s here)"
