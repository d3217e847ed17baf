"""Nearest-neighbour search over voxel and improved-voxel descriptors.

Entries are grouped into buckets of equal occupied-cell count ``b`` (the
paper's empty-cell count ``n^3 - b``, section 5 "Database Search
Optimization"), each bucket stored contiguously and the buckets in increasing
count.

Two modes:

- ``"paper"``: scan the buckets whose empty-cell count lies within ``radius``
  of the query's (of any query frame), as the paper does. Fast, may miss the
  best entry.
- ``"exact"``: visit buckets in increasing order of a lower bound on the
  distance that depends on the counts only (voxel: ``|a - b| / max(a, b)``,
  improved: ``|a - b| / (a + b)``; the minimum over the query frames), and
  stop when the next bound exceeds the current k-th best. Equal to brute
  force, ties included (lowest entry id, then lowest frame).

Within a bucket, each entry's ``|A and Q_f|`` is a popcount over its packed
64-bit words; for the improved kind the centroid term of eq. 6 is evaluated
only for the (frame, entry) pairs whose occupancy-only bound
``|A xor B| / (a + b)`` can still beat the k-th best.

The scan is compiled (:mod:`service.index._scan`, ``_scan.c``): one call per
query, without the GIL, so that a small index answers in microseconds rather
than in the tens of numpy calls a vectorized round costs. Its arithmetic is
the fixed evaluation order of :mod:`service.index.distance` (``S`` the
left-to-right sum in increasing cell order), so its distances are
bit-identical to :class:`service.index.BruteForceVoxel`'s.
"""

from __future__ import annotations

import numpy as np

from . import bitops
from ._scan import VoxelScan
from .distance import BOUND_SLACK, SQRT3
from .errors import IndexBuildError, IndexQueryError
from .result import Hit, SearchResult, SearchStats
from .validate import (
    check_db_bits,
    check_db_centroids,
    check_db_genus,
    check_grid,
    check_k,
    check_mode,
    check_query_genus,
    check_query_structure,
    check_radius,
)

#: The paper's empty-cell radius (``r = 6`` "led to get always the best entry").
PAPER_RADIUS = 6
#: Entries per block when the centroid rows are re-laid in bucket order (bounds the temporaries).
_RELAYOUT_BLOCK = 1 << 16

KIND_VOXEL = "voxel"
KIND_IMPROVED = "improved_voxel"


class VoxelIndex:
    """Bucketed exact search over voxel or improved-voxel descriptors.

    Parameters
    ----------
    bits : (N, B) uint8
        Packed occupancy of each entry, ``B = ceil(n^3 / 8)``; entry ids are
        the row numbers ``0..N-1``.
    grid : int
        Grid side ``n`` in 4..32.
    centroids : (T, 3) float32, optional
        Improved kind: the cell-local centroids of all entries, CSR rows;
        ``T`` is the total popcount.
    offsets : (N + 1,) int64, optional
        Improved kind: entry ``j`` owns ``centroids[offsets[j]:offsets[j+1]]``,
        in increasing cell order. Given together with ``centroids``.
    genus : (N,) int, optional
        Each entry's surface genus, -1 when unknown (None: all unknown). A
        query with a genus is answered by the entries of its genus (or of
        unknown genus) first; see :meth:`search`.

    Raises
    ------
    IndexBuildError
        On malformed arrays (wrong shape or dtype, padding bits set, offsets
        that disagree with the popcounts, non-finite or out-of-cell centroids).

    Notes
    -----
    Storage, in bucket order (entries sorted stably by count, so by id within
    a bucket): packed words word-major ``(W, N) uint64``; for the improved kind
    the CSR rows re-laid in that order, entry-major: ``(T, 3) float32``
    centroids, each entry's rows contiguous and in increasing cell order, with
    ``(N + 1,) int64`` row offsets. No cell index is stored: the ``i``-th row
    of an entry is the centroid of its ``i``-th occupied cell, which the scan
    reads off the entry's words (12 bytes per occupied cell, not 14).
    """

    def __init__(self, bits: np.ndarray, grid: int = 10, centroids: np.ndarray | None = None,
                 offsets: np.ndarray | None = None, genus: np.ndarray | None = None) -> None:
        self.grid = check_grid(grid)
        bits = check_db_bits(bits, self.grid)
        if (centroids is None) != (offsets is None):
            raise IndexBuildError("centroids and offsets must be given together (improved kind) or not at all")
        genus = check_db_genus(genus, bits.shape[0])
        self.improved = centroids is not None
        self.kind = KIND_IMPROVED if self.improved else KIND_VOXEL

        words = bitops.pack_words(bits)
        counts = bitops.popcount(words)
        if self.improved:
            centroids, offsets = check_db_centroids(centroids, offsets, counts)

        order = np.argsort(counts, kind="stable").astype(np.int64)
        sorted_counts = counts[order]
        bucket_counts, starts = np.unique(sorted_counts, return_index=True)
        self._bucket_counts = bucket_counts.astype(np.int64)
        self._bucket_starts = np.append(starts, counts.size).astype(np.int64)
        self._bucket_sizes = np.diff(self._bucket_starts)
        self._ids = order
        self._entry_counts = sorted_counts.astype(np.int64)
        self._words = np.ascontiguousarray(words[order], dtype=np.uint64)
        self._row_off = np.zeros(1, dtype=np.int64)  # the voxel kind holds no rows
        self._cents = np.zeros((0, 3), dtype=np.float32)
        if self.improved:
            self._row_off = np.zeros(counts.size + 1, dtype=np.int64)
            np.cumsum(self._entry_counts, out=self._row_off[1:])
            self._cents = _relaid_rows(centroids, offsets, order, self._row_off)
        self._genus = None if genus is None else np.ascontiguousarray(genus[order])
        self._scan = VoxelScan(self.grid, self._words, self._entry_counts, self._ids, self._bucket_counts,
                               self._bucket_starts, self._cents if self.improved else None, self._row_off, SQRT3,
                               BOUND_SLACK, self._genus)

    # ------------------------------------------------------------------ info

    def __len__(self) -> int:
        return int(self._ids.size)

    @property
    def n_buckets(self) -> int:
        """Number of distinct occupied-cell counts."""
        return int(self._bucket_counts.size)

    @property
    def bucket_counts(self) -> np.ndarray:
        """Occupied-cell count of each bucket, increasing: ``(K,) int64`` (a copy)."""
        return self._bucket_counts.copy()

    @property
    def bucket_sizes(self) -> np.ndarray:
        """Entries per bucket: ``(K,) int64`` (a copy)."""
        return self._bucket_sizes.copy()

    @property
    def scan(self) -> VoxelScan:
        """The compiled scan over this index's arrays (service/index/_scan.c; FastMatch calls it)."""
        return self._scan

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays this index holds (descriptors, ids, bucket tables)."""
        held = [self._words, self._ids, self._entry_counts, self._bucket_counts, self._bucket_starts,
                self._bucket_sizes]
        if self.improved:
            held += [self._row_off, self._cents]
        if self._genus is not None:
            held.append(self._genus)
        return int(sum(x.nbytes for x in held))

    # ---------------------------------------------------------------- search

    def search(self, query_frames, k: int = 1, mode: str = "exact", radius: int = PAPER_RADIUS, *,
               validated: bool = False, genus: int | None = None) -> SearchResult:
        """The ``k`` entries nearest to a query.

        Parameters
        ----------
        query_frames : list of (bits, centroids)
            One pair per admissible frame of the query (1..16): ``bits (B,)
            uint8`` and, for the improved kind, ``centroids (a, 3)`` float64
            (or float32), ``a`` the popcount of ``bits``; ``None`` (or a bare
            ``bits`` array) for the voxel kind.
        k : int
            Number of neighbours, ``>= 1``. Fewer are returned if the index
            (or, in paper mode, the scanned window) holds fewer.
        mode : {"exact", "paper"}
        radius : int
            Paper mode only: the empty-cell window half-width ``r``.
        validated : bool
            The frames' centroid values were already validated upstream
            (finite, in ``[0, 1]``), e.g. by
            :func:`shapedb.wire.descriptor_from_wire`: skip that scan. Types,
            dtypes, shapes, padding bits and row counts are always checked.
            Wrong values passed as validated give wrong distances, not an
            error.
        genus : int, optional
            The query's surface genus (None: unknown). Ranking is then by
            ``(mismatch, distance, entry_id)``, mismatch meaning the entry's
            genus is known and differs: the ``k`` best entries of the
            query's genus (or of unknown genus), followed, only if fewer than
            ``k`` exist (in paper mode: in the window), by the best of the
            others. Without a genus (query or index) every entry matches.

        Returns
        -------
        SearchResult
            Hits ``(entry_id, distance, frame_index)`` in that order (by
            ``(distance, entry_id)`` within each group), plus scan
            statistics: buckets and entries scanned (both groups), and
            (improved) the centroid terms evaluated.

        Raises
        ------
        IndexQueryError
            On a malformed query or parameter.
        """
        k = check_k(k)
        exact = check_mode(mode) == "exact"
        radius = check_radius(radius)
        bits, cents = check_query_structure(query_frames, self.grid, self.improved, trusted=validated)
        qgenus = check_query_genus(genus)
        try:
            hits, visited, scanned, terms = self._scan.search(bits, cents, k, exact, radius, qgenus)
        except ValueError as exc:  # the compiled scan's checks (sizes, padding bits, row counts)
            raise IndexQueryError(str(exc)) from None
        return SearchResult(tuple(Hit(*h) for h in hits), SearchStats(visited, self.n_buckets, scanned, terms))


def _relaid_rows(values: np.ndarray, offsets: np.ndarray, order: np.ndarray, new_off: np.ndarray) -> np.ndarray:
    """CSR rows in a new entry order: ``(T, 3)``, entry ``order[p]``'s rows at ``new_off[p]:new_off[p + 1]``.

    ``values (T, 3)`` with ``offsets (N + 1,) int64`` (entry ``j`` owns rows
    ``offsets[j]:offsets[j + 1]``); done in blocks of entries so that the row
    index temporaries stay small at millions of entries.
    """
    values = np.ascontiguousarray(values)
    out = np.empty_like(values)
    row = np.dtype((np.void, values.itemsize * int(np.prod(values.shape[1:]))))  # one row as one item
    src, dst = values.view(row).reshape(-1), out.view(row).reshape(-1)
    for s in range(0, order.size, _RELAYOUT_BLOCK):
        sel = order[s:s + _RELAYOUT_BLOCK]
        starts = offsets[sel]
        lens = offsets[sel + 1] - starts
        o0, o1 = int(new_off[s]), int(new_off[s + sel.size])
        rows = np.arange(o0, o1, dtype=np.int64) + np.repeat(starts - new_off[s:s + sel.size], lens)
        np.take(src, rows, out=dst[o0:o1])
    return out
