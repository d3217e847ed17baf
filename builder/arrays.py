"""Input validation of the builder's mesh arrays (points + index cells), in one place."""

from __future__ import annotations

import numpy as np


def check_cells(points, cells, corners, points_name, cells_name, min_cells=1):
    """Validate a point array and an index array; return them as float64 / int64.

    Parameters
    ----------
    points : array_like (n, 3) real, n >= 4
    cells : array_like (m, corners) int, m >= min_cells, indices in [0, n)
    corners : int, 3 for triangles, 4 for tetrahedra
    points_name, cells_name : str, used in the error messages

    Returns
    -------
    points : (n, 3) float64, C-contiguous (a copy)
    cells : (m, corners) int64, C-contiguous (a copy)

    Raises
    ------
    ValueError naming the array and the expected shape or dtype.
    """
    v = np.asarray(points)
    c = np.asarray(cells)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 4:
        raise ValueError(f"{points_name} must have shape (n>=4, 3), got {v.shape}")
    if not np.issubdtype(v.dtype, np.number) or np.iscomplexobj(v):
        raise ValueError(f"{points_name} must be real numbers, got dtype {v.dtype}")
    v = np.array(v, dtype=np.float64, order="C")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{points_name} contain NaN or infinite coordinates")
    if c.ndim != 2 or c.shape[1] != corners or c.shape[0] < min_cells:
        raise ValueError(f"{cells_name} must have shape (m>={min_cells}, {corners}), got {c.shape}")
    if not np.issubdtype(c.dtype, np.integer):
        raise ValueError(f"{cells_name} must be integer indices, got dtype {c.dtype}")
    c = np.array(c, dtype=np.int64, order="C")
    if c.min() < 0 or c.max() >= v.shape[0]:
        raise ValueError(f"{cells_name} index {points_name} out of range [0, {v.shape[0]}): "
                         f"min {c.min()}, max {c.max()}")
    return v, c
