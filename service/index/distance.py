"""Descriptor distances from set counts, and their count-only lower bounds.

With ``a = |A|``, ``b = |B|``, ``c = |A and B|``: ``|A xor B| = a + b - 2c``,
``|A union B| = a + b - c``.

- voxel (paper eq. 5): ``v = (a + b - 2c) / (a + b - c)``; from counts alone
  ``v >= |a - b| / max(a, b)`` (``v`` decreases in ``c <= min(a, b)``).
- improved voxel (paper eq. 6): ``v = (a + b - 2c + S / sqrt(3)) / (a + b)``
  with ``S`` the sum over common cells of the centroid distances; since
  ``S >= 0`` and ``c <= min(a, b)``: ``v >= |a - b| / (a + b)``, and, once
  ``c`` is known, ``v >= (a + b - 2c) / (a + b)``.

Both shapes empty: ``v = 0`` (the denominators are clamped to 1, the
numerators are then 0). One empty: ``v = 1``.

Evaluation order is fixed so that mathematically equal distances are equal in
floating point, which makes ties (lowest id wins) reproducible:
``S`` is the left-to-right float64 sum, in increasing cell order, of
``sqrt(dx*dx + dy*dy + dz*dz)`` over common cells; then
``v = (xor + S / SQRT3) / (a + b)``. Rounding is monotone, so every bound
computed here is ``<=`` the distance computed here, also in floating point.
"""

from __future__ import annotations

import math

import numpy as np

#: Length of the cell diagonal in cell units (the paper's ``l_diag``).
SQRT3 = math.sqrt(3.0)
#: Slack when comparing a lower bound to the current k-th best distance: a
#: bucket (or entry) is skipped only if ``bound > best + BOUND_SLACK``. Bounds
#: are exact in floating point (see above); the slack only guards the
#: comparison, and it keeps buckets whose bound *equals* the best, which may
#: hold a tie with a lower id.
BOUND_SLACK = 1e-12


def voxel_distance(a, b, common) -> np.ndarray:
    """Eq. 5, ``|A xor B| / |A union B|``, from int counts (broadcasting) -> float64."""
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    common = np.asarray(common, dtype=np.int64)
    xor = a + b - 2 * common
    union = np.maximum(a + b - common, 1)
    return xor / union


def improved_distance(a, b, common, centroid_sum) -> np.ndarray:
    """Eq. 6 from int counts and the centroid sum ``S`` (float64) -> float64."""
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    common = np.asarray(common, dtype=np.int64)
    xor = (a + b - 2 * common).astype(np.float64)
    return (xor + centroid_sum / SQRT3) / np.maximum(a + b, 1)


def improved_occupancy_bound(a, b, common) -> np.ndarray:
    """``(a + b - 2c) / (a + b) <=`` eq. 6, i.e. eq. 6 with ``S = 0``."""
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    common = np.asarray(common, dtype=np.int64)
    xor = (a + b - 2 * common).astype(np.float64)
    return (xor + 0.0 / SQRT3) / np.maximum(a + b, 1)


def voxel_count_bound(a, b) -> np.ndarray:
    """``|a - b| / max(a, b) <=`` eq. 5 for any sets of sizes ``a``, ``b``."""
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    return np.abs(a - b) / np.maximum(np.maximum(a, b), 1)


def improved_count_bound(a, b) -> np.ndarray:
    """``|a - b| / (a + b) <=`` eq. 6 for any sets of sizes ``a``, ``b``."""
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    return np.abs(a - b) / np.maximum(a + b, 1)
