"""Descriptor distances, paper equations (4), (5) and (6), and their count bounds."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from shapedb.errors import DescriptorError
from shapedb.geometry.grid import unpack
from shapedb.geometry.tolerances import FRAME_TIE

if TYPE_CHECKING:
    from shapedb.geometry.descriptor import Descriptor, Frame

SQRT3 = float(np.sqrt(3.0))


def moment_distance(d1: ArrayLike, d2: ArrayLike) -> float:
    """Equation (4): squared Euclidean distance of two (3,) sorted moment triples."""
    d = np.asarray(d1, dtype=np.float64) - np.asarray(d2, dtype=np.float64)
    return float(d @ d)


def voxel_distance(bits1: np.ndarray, bits2: np.ndarray, grid: int) -> float:
    """Equation (5): |A xor B| / |A union B| for packed occupancies, (ceil(n^3/8),) uint8 each."""
    a, b = unpack(bits1, grid), unpack(bits2, grid)
    union = int(np.sum(a | b))
    if union == 0:
        raise DescriptorError("two empty occupancies have no distance")
    return int(np.sum(a ^ b)) / union


def improved_voxel_distance(bits1: np.ndarray, cent1: np.ndarray, bits2: np.ndarray, cent2: np.ndarray,
                            grid: int) -> float:
    """Equation (6): (|A xor B| + sum_{A and B} |u1 - u2| / sqrt 3) / (|A union B| + |A and B|).

    Parameters
    ----------
    bits1, bits2 : (ceil(n^3/8),) uint8
    cent1, cent2 : (a, 3), (b, 3) float64, cell-local centroids in cell order
    grid : int
    """
    a, b = unpack(bits1, grid), unpack(bits2, grid)
    if len(cent1) != a.sum() or len(cent2) != b.sum():
        raise DescriptorError("centroid count must equal occupied-cell count")
    full1 = np.zeros((grid**3, 3))
    full2 = np.zeros((grid**3, 3))
    full1[a] = cent1
    full2[b] = cent2
    both = a & b
    denom = int(a.sum() + b.sum())
    if denom == 0:
        raise DescriptorError("two empty occupancies have no distance")
    diff = np.linalg.norm(full1[both] - full2[both], axis=1).sum() / SQRT3
    return (int(np.sum(a ^ b)) + float(diff)) / denom


def voxel_bound(a: int, b: int) -> float:
    """Lower bound of equation (5) from the two occupied-cell counts."""
    return abs(a - b) / max(a, b)


def improved_voxel_bound(a: int, b: int) -> float:
    """Lower bound of equation (6) from the two occupied-cell counts."""
    return abs(a - b) / (a + b)


def frame_distance(kind: str, grid: int, frame1: Frame, frame2: Frame, moments1: ArrayLike | None = None,
                   moments2: ArrayLike | None = None) -> float:
    """Distance between two frames (of descriptors of the same kind and grid).

    The moment kind compares ``moments1`` and ``moments2`` ((3,) float64 each), the
    voxel kinds the frames' occupancies (and, for improved voxel, their centroids).
    """
    if kind == "moment":
        if moments1 is None or moments2 is None:
            raise DescriptorError("the moment distance needs both moment triples")
        return moment_distance(moments1, moments2)
    if frame1.bits is None or frame2.bits is None:
        raise DescriptorError(f"a {kind} distance needs both frames' occupancies")
    if kind == "voxel":
        return voxel_distance(frame1.bits, frame2.bits, grid)
    if frame1.centroids is None or frame2.centroids is None:
        raise DescriptorError("an improved_voxel distance needs both frames' centroids")
    return improved_voxel_distance(frame1.bits, frame1.centroids, frame2.bits, frame2.centroids, grid)


def distance(query: Descriptor, entry: Descriptor) -> tuple[float, int]:
    """Distance of a query Descriptor to an entry Descriptor: min over the query's frames.

    Returns
    -------
    (distance, frame_index) : (float, int)
    """
    if query.kind != entry.kind or query.grid != entry.grid or query.occupancy != entry.occupancy:
        raise DescriptorError(
            f"cannot compare {query.kind}/{query.grid}/{query.occupancy} "
            f"with {entry.kind}/{entry.grid}/{entry.occupancy}")
    dists = [frame_distance(query.kind, query.grid, f, entry.frames[0], query.moments, entry.moments)
             for f in query.frames]
    best = min(dists)
    # Frames related by a symmetry of the shape tie in exact arithmetic: the lowest index within
    # FRAME_TIE of the minimum wins, so that rounding does not pick the reported frame.
    best_i = next(i for i, d in enumerate(dists) if d <= best + FRAME_TIE)
    return float(best), best_i
