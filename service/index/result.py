"""What a search returns: ranked hits plus scan statistics."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple


class Hit(NamedTuple):
    """One ranked database entry.

    Attributes
    ----------
    entry_id : int
        Row number of the entry in the arrays the index was built from.
    distance : float
        Minimum over the query's frames of the descriptor distance.
    frame_index : int
        The query frame achieving that minimum (the lowest one on ties).
    """

    entry_id: int
    distance: float
    frame_index: int


@dataclass(frozen=True)
class SearchStats:
    """How much of the index one search touched.

    Attributes
    ----------
    buckets_visited : int
        Voxel indexes: count buckets scanned. Moment index: blocks of the
        sorted order scanned. Brute force: 1.
    buckets_total : int
        Buckets available (1 for the brute force, 0 for the moment index).
    entries_scanned : int
        Entries whose occupancy (or moment) distance was evaluated, summed
        over the buckets visited (each entry once, for all frames at once).
    centroid_terms : int
        Improved-voxel only: (entry, frame) pairs for which the centroid term
        was evaluated; the others were skipped because their occupancy-only
        lower bound already exceeded the current k-th best.
    """

    buckets_visited: int
    buckets_total: int
    entries_scanned: int
    centroid_terms: int = 0


@dataclass(frozen=True)
class SearchResult:
    """Hits sorted by ``(distance, entry_id)`` and the statistics of the scan.

    Behaves as a read-only sequence of :class:`Hit` (``len``, iteration,
    indexing), so ``list(result)`` is the list of ``(entry_id, distance,
    frame_index)`` tuples.
    """

    hits: tuple[Hit, ...]
    stats: SearchStats

    def __len__(self) -> int:
        return len(self.hits)

    def __iter__(self) -> Iterator[Hit]:
        return iter(self.hits)

    def __getitem__(self, i: int) -> Hit:
        return self.hits[i]
