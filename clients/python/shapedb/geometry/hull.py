"""Convex hull of a point set (numpy only), for the open-mesh fallback.

An incremental hull: deterministic for a given point order. It is used only
when a query mesh is not closed (``docs/descriptors.md``, section 1), so it
favours clarity over speed.
"""

from __future__ import annotations

import numpy as np

from shapedb.errors import DegenerateMeshError

#: Relative distance (over the point cloud's extent) below which a point is on a face plane.
HULL_EPS_REL = 1e-12


def _plane(points: np.ndarray, tri: tuple[int, int, int]) -> tuple[np.ndarray, float]:
    a, b, c = points[tri[0]], points[tri[1]], points[tri[2]]
    n = np.cross(b - a, c - a)
    return n, float(n @ a)


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Triangulated convex hull, faces oriented outward.

    Parameters
    ----------
    points : (n, 3) float64

    Returns
    -------
    faces : (m, 3) int64
        Indices into ``points``.

    Raises
    ------
    DegenerateMeshError
        If the points are coplanar (the hull has no volume).
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 4:
        raise DegenerateMeshError(f"convex hull needs (n>=4, 3) points, got {p.shape}")
    extent = float(np.max(p.max(axis=0) - p.min(axis=0)))
    eps = HULL_EPS_REL * max(extent, 1e-300) ** 2
    i0 = int(np.argmin(p[:, 0]))
    i1 = int(np.argmax(np.linalg.norm(p - p[i0], axis=1)))
    line = p[i1] - p[i0]
    i2 = int(np.argmax(np.linalg.norm(np.cross(p - p[i0], line), axis=1)))
    normal = np.cross(p[i1] - p[i0], p[i2] - p[i0])
    heights = (p - p[i0]) @ normal
    i3 = int(np.argmax(np.abs(heights)))
    if abs(heights[i3]) <= eps * extent or np.linalg.norm(normal) <= eps:
        raise DegenerateMeshError("the points are coplanar: their hull has no volume")
    if heights[i3] > 0:
        i1, i2 = i2, i1
    seed = [(i0, i1, i2), (i0, i3, i1), (i1, i3, i2), (i2, i3, i0)]
    planes = [_plane(p, f) for f in seed]
    normals = np.array([n for n, _ in planes])
    offsets = np.array([o for _, o in planes])
    alive = np.ones(4, dtype=bool)
    faces = np.array(seed, dtype=np.int64)
    scale = np.linalg.norm(normals, axis=1)
    for idx in range(len(p)):
        if idx in (i0, i1, i2, i3):
            continue
        dist = (normals @ p[idx] - offsets)
        visible = alive & (dist > eps * extent * scale)
        if not visible.any():
            continue
        vis_faces = faces[visible]
        edges = np.concatenate([vis_faces[:, [0, 1]], vis_faces[:, [1, 2]], vis_faces[:, [2, 0]]])
        edge_set = {(int(a), int(b)) for a, b in edges}
        horizon = [(a, b) for a, b in edge_set if (b, a) not in edge_set]
        alive[visible] = False
        new = np.array([(a, b, idx) for a, b in sorted(horizon)], dtype=np.int64)
        nn = np.cross(p[new[:, 1]] - p[new[:, 0]], p[new[:, 2]] - p[new[:, 0]])
        no = np.einsum("ij,ij->i", nn, p[new[:, 0]])
        faces = np.concatenate([faces, new])
        normals = np.concatenate([normals, nn])
        offsets = np.concatenate([offsets, no])
        scale = np.concatenate([scale, np.linalg.norm(nn, axis=1)])
        alive = np.concatenate([alive, np.ones(len(new), dtype=bool)])
    return faces[alive]
