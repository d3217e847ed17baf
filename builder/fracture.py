"""Procedural Voronoi fracture of a convex solid.

A convex solid (a box plate, a beam, a ball mesh, any convex hull) is cut
into the Voronoi cells of a set of seed points: cell ``i`` is the solid
intersected with the half-spaces ``{x : |x - s_i| <= |x - s_j|}`` for every
other seed ``j``. Each cell is the intersection of half-spaces, so it is
convex; the cells tile the solid without overlap (they share faces only), and
their volumes sum to the solid's volume up to rounding.

The intersection is computed with :class:`scipy.spatial.HalfspaceIntersection`
(the seed itself is a strictly interior point of its own cell), and each cell
surface is the :class:`scipy.spatial.ConvexHull` of the cell's corner points,
oriented outward. Corners where more than three planes meet are returned by
qhull several times with rounding differences; they are merged first
(:data:`MERGE_REL`), so the output surfaces are closed, without slivers.

Seeds are drawn from a seeded ``numpy.random.Generator``: uniformly in the
solid, or, given an ``impact`` point, from an isotropic Gaussian of standard
deviation ``spread`` around it (many small pieces near the impact, few large
ones far from it), rejecting points outside the solid.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from builder.errors import BuilderError

MERGE_REL = 1e-9
"""Cell corners closer than this times the solid's bounding-box diagonal are merged."""

SEED_MARGIN_REL = 1e-3
"""A seed must lie at least this times the bounding-box diagonal inside every face of the solid."""

SEED_MIN_SEPARATION_REL = 1e-3
"""Two seeds must be at least this times the bounding-box diagonal apart."""

MAX_DRAWS = 200
"""Seed draws give up after this many batches of candidates."""

DEFAULT_SPREAD_REL = 0.35
"""Default Gaussian spread around an impact point, relative to the bounding-box diagonal."""

IMPACT_DEPTH = 0.9
"""An impact point of :func:`impact_point` lies this fraction of the way from the centroid to the surface."""


class FractureError(BuilderError):
    """The solid cannot be fractured as asked (degenerate solid, seeds not found, qhull failure)."""


def solid_halfspaces(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half-spaces of the convex hull of a point set.

    Parameters
    ----------
    vertices : (n, 3) float64

    Returns
    -------
    normals : (k, 3) float64, outward unit normals of the hull facets
    offsets : (k,) float64, the solid is ``{x : normals @ x + offsets <= 0}``
    """
    try:
        hull = ConvexHull(vertices)
    except QhullError as exc:
        raise FractureError(f"the solid has no 3D convex hull: {exc}") from None
    # Coplanar triangles share one plane: keep one original row per plane.
    _, first = np.unique(np.round(hull.equations, 12), axis=0, return_index=True)
    eq = hull.equations[np.sort(first)]
    return eq[:, :3].copy(), eq[:, 3].copy()


def _inside(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray, margin: float) -> np.ndarray:
    """``(p,) bool``: points at least ``margin`` inside every half-space."""
    return np.all(points @ normals.T + offsets <= -margin, axis=1)


def fracture_seeds(vertices: np.ndarray, n_pieces: int, seed: int = 0, impact=None, spread=None) -> np.ndarray:
    """Seed points of a Voronoi fracture, strictly inside the convex hull of ``vertices``.

    Parameters
    ----------
    vertices : (n, 3) float64, the solid's vertices (its convex hull is used)
    n_pieces : int, number of seeds (>= 1)
    seed : int, seed of the ``numpy.random.default_rng``
    impact : (3,) float or None, centre of the seed cluster (uniform seeds when None)
    spread : float or None, standard deviation of the cluster (default
        ``DEFAULT_SPREAD_REL`` x bounding-box diagonal); ignored without ``impact``

    Returns
    -------
    (n_pieces, 3) float64

    Raises
    ------
    FractureError if not enough admissible seeds are found.
    """
    v = np.asarray(vertices, dtype=np.float64)
    n_pieces = int(n_pieces)
    if n_pieces < 1:
        raise ValueError(f"n_pieces must be >= 1, got {n_pieces}")
    normals, offsets = solid_halfspaces(v)
    lo, hi = v.min(axis=0), v.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    margin = SEED_MARGIN_REL * diag
    min_sep = SEED_MIN_SEPARATION_REL * diag
    rng = np.random.default_rng(seed)
    if impact is not None:
        impact = np.asarray(impact, dtype=np.float64).reshape(3)
        spread = DEFAULT_SPREAD_REL * diag if spread is None else float(spread)
        if not spread > 0:
            raise ValueError(f"spread must be positive, got {spread}")
    chosen: list[np.ndarray] = []
    for _ in range(MAX_DRAWS):
        batch = 4 * n_pieces
        if impact is None:
            cand = lo + rng.random((batch, 3)) * (hi - lo)
        else:
            cand = impact + spread * rng.standard_normal((batch, 3))
        for p in cand[_inside(cand, normals, offsets, margin)]:
            if chosen and np.min(np.linalg.norm(np.asarray(chosen) - p, axis=1)) < min_sep:
                continue
            chosen.append(p)
            if len(chosen) == n_pieces:
                return np.asarray(chosen)
    raise FractureError(f"found only {len(chosen)} of {n_pieces} seeds inside the solid "
                        f"(impact {impact}, spread {spread})")


def impact_point(vertices: np.ndarray, seed: int, depth: float = IMPACT_DEPTH) -> np.ndarray:
    """A seeded point just under the surface of the convex hull of ``vertices``.

    A direction is drawn uniformly on the sphere from ``numpy.random.default_rng(seed)``;
    the point is ``depth`` of the way from the vertices' centroid to the hull's
    boundary along it.

    Parameters
    ----------
    vertices : (n, 3) float64
    seed : int
    depth : float in (0, 1)

    Returns
    -------
    (3,) float64, strictly inside the hull
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must have shape (n, 3), got {v.shape}")
    if not 0.0 < depth < 1.0:
        raise ValueError(f"depth must be in (0, 1), got {depth}")
    normals, offsets = solid_halfspaces(v)
    centre = v.mean(axis=0)
    u = np.random.default_rng(seed).standard_normal(3)
    u /= np.linalg.norm(u)
    # distance from the centre to each facet plane along u (planes the ray leaves through)
    along = normals @ u
    gap = -(normals @ centre + offsets)
    reach = float(np.min(gap[along > 0] / along[along > 0]))
    return centre + depth * reach * u


def _merge_points(points: np.ndarray, tol: float) -> np.ndarray:
    """Points with near-duplicates (closer than ``tol``, greedy in order) removed: ``(p', 3)``."""
    keep: list[np.ndarray] = []
    for p in points:
        if keep and np.min(np.linalg.norm(np.asarray(keep) - p, axis=1)) < tol:
            continue
        keep.append(p)
    return np.asarray(keep)


def convex_surface(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed, outward-oriented triangle surface of the convex hull of ``points``.

    Parameters
    ----------
    points : (p, 3) float64

    Returns
    -------
    vertices : (n, 3) float64, only hull vertices
    faces : (m, 3) int64, counter-clockwise seen from outside
    """
    hull = ConvexHull(points)
    used = np.unique(hull.simplices)
    index = np.full(len(points), -1, dtype=np.int64)
    index[used] = np.arange(used.size)
    v = points[used]
    f = index[hull.simplices].astype(np.int64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) < 0
    f[flip] = f[flip][:, ::-1]
    return np.ascontiguousarray(v), np.ascontiguousarray(f)


def voronoi_cells(vertices: np.ndarray, seeds: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The Voronoi cells of ``seeds`` clipped to the convex hull of ``vertices``.

    Parameters
    ----------
    vertices : (n, 3) float64
    seeds : (k, 3) float64, distinct, strictly inside the hull

    Returns
    -------
    list of k (vertices (n_i, 3) float64, faces (m_i, 3) int64), in seed order
    """
    v = np.asarray(vertices, dtype=np.float64)
    seeds = np.asarray(seeds, dtype=np.float64)
    normals, offsets = solid_halfspaces(v)
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    tol = MERGE_REL * diag
    sq = np.einsum("ij,ij->i", seeds, seeds)
    cells = []
    for i, s in enumerate(seeds):
        others = np.arange(len(seeds)) != i
        # |x - s|^2 <= |x - t|^2  <=>  2 (t - s) . x + |s|^2 - |t|^2 <= 0
        bis_n = 2.0 * (seeds[others] - s)
        bis_o = sq[i] - sq[others]
        hs = np.vstack([np.c_[normals, offsets], np.c_[bis_n, bis_o]])
        try:
            corners = HalfspaceIntersection(hs, s).intersections
            cells.append(convex_surface(_merge_points(corners, tol)))
        except QhullError as exc:
            raise FractureError(f"cell {i} (seed {s}) could not be built: {exc}") from None
    return cells


def voronoi_fracture(vertices, faces, n_pieces, seed=0, impact=None, spread=None):
    """Break a convex solid into ``n_pieces`` convex Voronoi fragments.

    Parameters
    ----------
    vertices : (n, 3) float, the solid's surface vertices
    faces : (m, 3) int, its triangles (unused beyond validation: the solid is
        the convex hull of the vertices, so a non-convex mesh is fractured as
        its hull)
    n_pieces : int, >= 1
    seed : int, RNG seed (same seed, same fragments)
    impact : (3,) float or None, a point around which seeds cluster
    spread : float or None, the cluster's standard deviation (see :func:`fracture_seeds`)

    Returns
    -------
    list of n_pieces (vertices (n_i, 3) float64, faces (m_i, 3) int64): closed,
    outward, convex triangle meshes; their volumes sum to the hull's volume.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
        raise ValueError(f"vertices must have shape (n>=4, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must have shape (m, 3), got {f.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices contain NaN or infinite coordinates")
    seeds = fracture_seeds(v, n_pieces, seed=seed, impact=impact, spread=spread)
    return voronoi_cells(v, seeds)
