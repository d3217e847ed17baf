"""Occupancy grids and cell centroids (``docs/descriptors.md``, section 4)."""

from __future__ import annotations

import numpy as np

from shapedb.errors import DescriptorError
from shapedb.geometry.tolerances import GRID_MAX, GRID_MIN, QUANT_BITS

OCCUPANCY_RULES = ("surface", "nodes")


def check_grid(grid: int) -> int:
    """Validate a grid size; returns it as int."""
    if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)) or not GRID_MIN <= grid <= GRID_MAX:
        raise DescriptorError(f"grid must be an integer in [{GRID_MIN}, {GRID_MAX}], got {grid!r}")
    return int(grid)


def n_bytes(grid: int) -> int:
    """Bytes of a packed occupancy of grid n: ceil(n^3 / 8)."""
    return (grid**3 + 7) // 8


def half_side(vertices_frame: np.ndarray) -> float:
    """Grid half side: the largest |coordinate| of the vertices (v, 3) in the frame."""
    return float(np.max(np.abs(vertices_frame)))


def cell_coordinates(points: np.ndarray, half: float, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Continuous cell coordinates t (s, 3) float64 and cells (s, 3) int64."""
    t = (points / half + 1.0) * (grid / 2.0)
    tq = np.floor(t * float(1 << QUANT_BITS) + 0.5).astype(np.int64)
    cells = np.clip(tq >> QUANT_BITS, 0, grid - 1)
    return t, cells


def occupancy(points: np.ndarray, weights: np.ndarray | None, half: float, grid: int,
              ) -> tuple[np.ndarray, np.ndarray]:
    """Occupied cells and their centroids.

    Parameters
    ----------
    points : (s, 3) float64, in the normalized frame
    weights : (s,) float64, or None for a plain mean
    half : float, grid half side
    grid : int

    Returns
    -------
    bits : (ceil(n^3/8),) uint8, little-endian bit order
    centroids : (a, 3) float64, cell-local, for occupied cells in increasing index
    """
    t, cells = cell_coordinates(points, half, grid)
    linear = (cells[:, 0] * grid + cells[:, 1]) * grid + cells[:, 2]
    w = np.ones(len(points)) if weights is None else weights
    local = np.clip(t - cells, 0.0, 1.0)
    cells_total = grid**3
    hits = np.bincount(linear, minlength=cells_total)
    occupied = np.flatnonzero(hits)
    wsum = np.bincount(linear, weights=w, minlength=cells_total)[occupied]
    cent: np.ndarray = np.stack([np.bincount(linear, weights=w * local[:, d], minlength=cells_total)[occupied]
                     for d in range(3)], axis=1)
    # A cell reached only by zero-area faces has no weight: its centroid is the cell centre.
    empty = wsum <= 0.0
    cent[empty] = 0.5
    cent[~empty] /= wsum[~empty, None]
    return np.packbits(hits > 0, bitorder="little"), cent


def unpack(bits: np.ndarray, grid: int) -> np.ndarray:
    """Occupancy mask (n^3,) bool from packed bits (ceil(n^3/8),) uint8."""
    return np.unpackbits(np.asarray(bits, dtype=np.uint8), bitorder="little", count=grid**3).astype(bool)
