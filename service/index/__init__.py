"""Nearest-neighbour search over shape descriptors (Glondu et al. 2011, sec. 4-5).

- :class:`VoxelIndex`: voxel and improved-voxel descriptors, bucketed by
  occupied-cell count; ``mode="exact"`` (bound-ordered, equal to brute force)
  or ``mode="paper"`` (the paper's empty-cell window).
- :class:`MomentIndex`: moment descriptors, sorted for dichotomous search.
- :class:`BruteForceVoxel`, :class:`BruteForceMoment`: the exhaustive numpy
  references.

Every search returns a :class:`SearchResult`: a sequence of
:class:`Hit` ``(entry_id, distance, frame_index)`` sorted by
``(distance, entry_id)``, plus :class:`SearchStats`.
"""

from .brute import BruteForceMoment, BruteForceVoxel
from .errors import IndexBuildError, IndexQueryError
from .moment import MomentIndex
from .result import Hit, SearchResult, SearchStats
from .validate import GENUS_UNKNOWN, record_genus
from .voxel import KIND_IMPROVED, KIND_VOXEL, PAPER_RADIUS, VoxelIndex

__all__ = [
    "BruteForceMoment",
    "BruteForceVoxel",
    "Hit",
    "IndexBuildError",
    "IndexQueryError",
    "KIND_IMPROVED",
    "KIND_VOXEL",
    "MomentIndex",
    "PAPER_RADIUS",
    "SearchResult",
    "SearchStats",
    "VoxelIndex",
    "GENUS_UNKNOWN",
    "record_genus",
]
