"""Descriptor distances, paper equations (4), (5) and (6), and their count bounds."""

import numpy as np

from shapedb.errors import DescriptorError
from shapedb.geometry.grid import unpack
from shapedb.geometry.tolerances import FRAME_TIE

SQRT3 = float(np.sqrt(3.0))


def moment_distance(d1, d2):
    """Equation (4): squared Euclidean distance of two (3,) sorted moment triples."""
    d = np.asarray(d1, dtype=np.float64) - np.asarray(d2, dtype=np.float64)
    return float(d @ d)


def voxel_distance(bits1, bits2, grid):
    """Equation (5): |A xor B| / |A union B| for packed occupancies."""
    a, b = unpack(bits1, grid), unpack(bits2, grid)
    union = int(np.sum(a | b))
    if union == 0:
        raise DescriptorError("two empty occupancies have no distance")
    return int(np.sum(a ^ b)) / union


def improved_voxel_distance(bits1, cent1, bits2, cent2, grid):
    """Equation (6): (|A xor B| + sum_{A and B} |u1 - u2| / sqrt 3) / (|A union B| + |A and B|).

    Parameters
    ----------
    bits1, bits2 : (ceil(n^3/8),) uint8
    cent1, cent2 : (a, 3), (b, 3) float, cell-local centroids in cell order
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


def voxel_bound(a, b):
    """Lower bound of equation (5) from the two occupied-cell counts."""
    return abs(a - b) / max(a, b)


def improved_voxel_bound(a, b):
    """Lower bound of equation (6) from the two occupied-cell counts."""
    return abs(a - b) / (a + b)


def frame_distance(kind, grid, frame1, frame2, moments1=None, moments2=None):
    """Distance between two frames (of descriptors of the same kind and grid)."""
    if kind == "moment":
        return moment_distance(moments1, moments2)
    if kind == "voxel":
        return voxel_distance(frame1.bits, frame2.bits, grid)
    return improved_voxel_distance(frame1.bits, frame1.centroids, frame2.bits, frame2.centroids, grid)


def distance(query, entry):
    """Distance of a query Descriptor to an entry Descriptor: min over the query's frames.

    Returns
    -------
    (distance, frame_index) : (float, int)
    """
    if query.kind != entry.kind or query.grid != entry.grid or query.occupancy != entry.occupancy:
        raise DescriptorError(
            f"cannot compare {query.kind}/{query.grid}/{query.occupancy} with {entry.kind}/{entry.grid}/{entry.occupancy}")
    dists = [frame_distance(query.kind, query.grid, f, entry.frames[0], query.moments, entry.moments)
             for f in query.frames]
    best = min(dists)
    # Frames related by a symmetry of the shape tie in exact arithmetic: the lowest index within
    # FRAME_TIE of the minimum wins, so that rounding does not pick the reported frame.
    best_i = next(i for i, d in enumerate(dists) if d <= best + FRAME_TIE)
    return float(best), best_i
