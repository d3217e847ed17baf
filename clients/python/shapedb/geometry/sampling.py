"""Deterministic area-weighted surface samples (``docs/descriptors.md``, section 3)."""

from __future__ import annotations

import numpy as np

from shapedb.geometry.tolerances import N_REF, SAMPLES_PER_CELL


def _lattice(k: int) -> np.ndarray:
    """Barycentric lattice of one triangle split k x k times.

    Returns (s, 2) float64 coefficients (alpha, beta) of (B - A, C - A), in the
    protocol's order: for i, for j: up sample, then down sample if it exists.
    """
    rows = []
    for i in range(k):
        for j in range(k - i):
            rows.append(((i + 1.0 / 3.0) / k, (j + 1.0 / 3.0) / k))
            if i + j <= k - 2:
                rows.append(((i + 2.0 / 3.0) / k, (j + 2.0 / 3.0) / k))
    return np.array(rows, dtype=np.float64)


_LATTICES: dict[int, np.ndarray] = {}


def lattice(k: int) -> np.ndarray:
    """Cached :func:`_lattice` (read-only)."""
    lat = _LATTICES.get(k)
    if lat is None:
        lat = _lattice(k)
        lat.setflags(write=False)
        if len(_LATTICES) < 4096:
            _LATTICES[k] = lat
    return lat


def spacing(r_max: float, grid: int) -> float:
    """Sample spacing delta for a grid of ``grid`` cells and vertex radius ``r_max``."""
    return 2.0 * r_max / (SAMPLES_PER_CELL * max(grid, N_REF))


def surface_samples(vertices: np.ndarray, faces: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted samples of a triangle surface.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    delta : float
        Maximum sub-triangle edge length.

    Returns
    -------
    points : (s, 3) float64
        In face order, then lattice order.
    weights : (s,) float64
        Sub-triangle areas.
    """
    a = vertices[faces[:, 0]]
    e1 = vertices[faces[:, 1]] - a
    e2 = vertices[faces[:, 2]] - a
    e3 = e2 - e1
    e_max = np.sqrt(np.maximum(np.maximum((e1 * e1).sum(1), (e2 * e2).sum(1)), (e3 * e3).sum(1)))
    k = np.maximum(1, np.ceil(e_max / delta)).astype(np.int64)
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    counts = k * k  # a k x k split has k^2 sub-triangles
    offsets = np.concatenate([[0], np.cumsum(counts)])
    points = np.empty((int(offsets[-1]), 3), dtype=np.float64)
    weights = np.empty(int(offsets[-1]), dtype=np.float64)
    order = np.argsort(k, kind="stable")
    boundaries = np.flatnonzero(np.diff(k[order])) + 1
    # Faces with the same k are sampled together, then written at their place.
    for group in np.split(order, boundaries):
        kk = int(k[group[0]])
        lat = lattice(kk)
        pts = (a[group][:, None, :] + lat[None, :, 0:1] * e1[group][:, None, :]
               + lat[None, :, 1:2] * e2[group][:, None, :])
        rows = (offsets[group][:, None] + np.arange(kk * kk)[None, :]).reshape(-1)
        points[rows] = pts.reshape(-1, 3)
        weights[rows] = np.repeat(area[group] / (kk * kk), kk * kk)
    return points, weights
