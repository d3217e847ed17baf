"""Closed prisms from simple polygons (ear clipping; no shapely needed)."""

from __future__ import annotations

import numpy as np


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _in_triangle(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``(k,) bool``: points ``p (k, 2)`` inside or on the CCW triangle ``abc``."""
    def side(u, v, w):
        return (v[0] - u[0]) * (w[:, 1] - u[1]) - (v[1] - u[1]) * (w[:, 0] - u[0])
    return (side(a, b, p) >= 0) & (side(b, c, p) >= 0) & (side(c, a, p) >= 0)


def ear_clip(poly) -> np.ndarray:
    """Triangulate a simple polygon by ear clipping.

    Parameters
    ----------
    poly : (k, 2) float, vertices in order (either orientation), no repeats

    Returns
    -------
    (k - 2, 3) int64, CCW triangles indexing ``poly``
    """
    poly = np.asarray(poly, dtype=np.float64)
    order = list(range(len(poly)))
    if _signed_area(poly) < 0:
        order.reverse()
    tris = []
    while len(order) > 3:
        for i in range(len(order)):
            ia, ib, ic = order[i - 1], order[i], order[(i + 1) % len(order)]
            a, b, c = poly[ia], poly[ib], poly[ic]
            if (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) <= 0:
                continue  # reflex or flat corner
            rest = [j for j in order if j not in (ia, ib, ic)]
            if rest and np.any(_in_triangle(poly[rest], a, b, c)):
                continue
            tris.append((ia, ib, ic))
            order.pop(i)
            break
        else:
            raise ValueError("ear clipping found no ear: the polygon is not simple")
    tris.append(tuple(order))
    return np.asarray(tris, dtype=np.int64)


def extrude(poly, height) -> tuple[np.ndarray, np.ndarray]:
    """Closed, outward prism over a simple polygon, from z = 0 to z = height.

    Parameters
    ----------
    poly : (k, 2) float
    height : float > 0

    Returns
    -------
    vertices : (2k, 3) float64
    faces : (4k - 4, 3) int64
    """
    poly = np.asarray(poly, dtype=np.float64)
    if _signed_area(poly) < 0:
        poly = poly[::-1]
    k = len(poly)
    tri = ear_clip(poly)
    v = np.vstack([np.c_[poly, np.zeros(k)], np.c_[poly, np.full(k, float(height))]])
    faces = [tri[:, ::-1], tri + k]
    for i in range(k):
        j = (i + 1) % k
        faces.append(np.array([[i, j, j + k], [i, j + k, i + k]]))
    return v, np.vstack(faces).astype(np.int64)
