"""Barycentric link of surface points to a tetrahedral mesh (paper, equation 7).

Each point is expressed as a weighted sum of the four vertices of the
tetrahedron that contains it, or, when no tetrahedron contains it, of the
nearest one (weights clamped to the tetrahedron and renormalized, so they
are non-negative and sum to 1).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

#: Barycentric weights down to this are "inside" (absorbs rounding on faces).
INSIDE_TOL = 1e-9
#: Points processed per block (bounds memory to block x tets).
BLOCK = 256


class SurfaceLink(NamedTuple):
    """The barycentric link of n points (a surface's vertices) to a tet mesh.

    tets : (n,) int64, the tetrahedron of each point
    weights : (n, 4) float64, its barycentric weights (non-negative, rows sum to 1)

    Barycentric weights do not change under affine maps, so a link computed in one frame holds in
    every frame the tet mesh and the points are mapped to together (similarity, axis stretch).
    It unpacks as the pair ``(tets, weights)``.
    """

    tets: np.ndarray
    weights: np.ndarray


def link_points(points: ArrayLike, tet_vertices: ArrayLike,
                tets: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tetrahedron index and barycentric weights of every point.

    Parameters
    ----------
    points : (s, 3) float64, in the tet mesh's frame
    tet_vertices : (p, 3) float64
    tets : (q, 4) int

    Returns
    -------
    tet_index : (s,) int64
    weights : (s, 4) float64, non-negative, rows sum to 1
    inside : (s,) bool, whether the point lies in its tetrahedron
    """
    pts = np.asarray(points, dtype=np.float64)
    tv = np.asarray(tet_vertices, dtype=np.float64)
    tt = np.asarray(tets, dtype=np.int64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be (s, 3), got {pts.shape}")
    corners = tv[tt]  # (q, 4, 3)
    p0 = corners[:, 0]
    m = np.stack([corners[:, 1] - p0, corners[:, 2] - p0, corners[:, 3] - p0], axis=2)
    minv = np.linalg.inv(m)  # (q, 3, 3)
    index = np.empty(len(pts), dtype=np.int64)
    weights = np.empty((len(pts), 4))
    inside = np.empty(len(pts), dtype=bool)
    for start in range(0, len(pts), BLOCK):
        p = pts[start:start + BLOCK]
        lam = np.einsum("qij,sqj->sqi", minv, p[:, None, :] - p0[None, :, :])  # (s, q, 3)
        bary = np.concatenate([1.0 - lam.sum(axis=2, keepdims=True), lam], axis=2)
        worst = bary.min(axis=2)  # > -tol means inside
        best = np.argmax(worst, axis=1)
        ok = worst[np.arange(len(p)), best] >= -INSIDE_TOL
        # Outside every tet: the tet whose clamped-barycentric point is nearest.
        far = np.flatnonzero(~ok)
        if len(far):
            wc = np.clip(bary[far], 0.0, None)
            wc /= wc.sum(axis=2, keepdims=True)
            proj = np.einsum("sqk,qkd->sqd", wc, corners)
            best[far] = np.argmin(np.linalg.norm(proj - p[far][:, None, :], axis=2), axis=1)
        w = bary[np.arange(len(p)), best]
        w = np.clip(w, 0.0, None)
        w /= w.sum(axis=1, keepdims=True)
        index[start:start + BLOCK] = best
        weights[start:start + BLOCK] = w
        inside[start:start + BLOCK] = ok
    return index, weights, inside
