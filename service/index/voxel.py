"""Nearest-neighbour search over voxel and improved-voxel descriptors.

Entries are grouped into buckets of equal occupied-cell count ``b`` (the
paper's empty-cell count ``n^3 - b``, section 5 "Database Search
Optimization"), each bucket stored contiguously, so a bucket is scanned with a
few vectorized numpy operations.

Two modes:

- ``"paper"``: scan the buckets whose empty-cell count lies within ``radius``
  of the query's (of any query frame), as the paper does. Fast, may miss the
  best entry.
- ``"exact"``: visit buckets in increasing order of a lower bound on the
  distance that depends on the counts only (voxel: ``|a - b| / max(a, b)``,
  improved: ``|a - b| / (a + b)``; the minimum over the query frames), and
  stop when the next bound exceeds the current k-th best. Equal to brute
  force, ties included (lowest entry id, then lowest frame).

For the improved kind the centroid term is evaluated only for the (entry,
frame) pairs whose occupancy-only bound ``|A xor B| / (a + b)`` does not
already exceed the k-th best known before the bucket; the result is the same.
"""

from __future__ import annotations

import numpy as np

from . import bitops
from .distance import (
    BOUND_SLACK,
    improved_count_bound,
    improved_distance,
    improved_occupancy_bound,
    voxel_count_bound,
    voxel_distance,
)
from .errors import IndexBuildError
from .result import SearchResult, SearchStats
from .topk import TopK, best_over_frames
from .validate import (
    QueryFrame,
    check_db_bits,
    check_db_centroids,
    check_grid,
    check_k,
    check_mode,
    check_query_frames,
    check_radius,
)

#: The paper's empty-cell radius (``r = 6`` "led to get always the best entry").
PAPER_RADIUS = 6
#: Dtype of stored cell indices (``n^3 - 1 <= 32767``).
_CELL_DTYPE = np.dtype(np.uint16)

KIND_VOXEL = "voxel"
KIND_IMPROVED = "improved_voxel"


class _DenseFrame:
    """A query frame spread over the grid, for gathers by cell index.

    Attributes
    ----------
    mask : (n^3,) bool
        Occupied cells.
    coords : (3, n^3) float64
        Centroid components at occupied cells, 0 elsewhere.
    """

    def __init__(self, frame: QueryFrame, cells: int) -> None:
        self.mask = np.zeros(cells, dtype=bool)
        self.mask[frame.cells] = True
        self.coords = np.zeros((3, cells), dtype=np.float64)
        if frame.centroids is not None:
            self.coords[:, frame.cells] = frame.centroids.T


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

    Raises
    ------
    IndexBuildError
        On malformed arrays (wrong shape or dtype, padding bits set, offsets
        that disagree with the popcounts, non-finite or out-of-cell centroids).

    Notes
    -----
    Storage, in bucket order (entries sorted stably by count, so by id within
    a bucket): packed words word-major ``(W, N) uint64``; for the improved kind
    one ``(a, m) uint16`` block of cell indices and one ``(3, a, m) float32``
    block of centroids per bucket of ``m`` entries with ``a`` cells each
    (cell-major, so that the per-entry centroid sum is a sequential
    accumulation over axis 0; see :mod:`service.index.distance` on evaluation
    order).
    """

    def __init__(self, bits: np.ndarray, grid: int = 10, centroids: np.ndarray | None = None,
                 offsets: np.ndarray | None = None) -> None:
        self.grid = check_grid(grid)
        bits = check_db_bits(bits, self.grid)
        if (centroids is None) != (offsets is None):
            raise IndexBuildError("centroids and offsets must be given together (improved kind) or not at all")
        self.improved = centroids is not None
        self.kind = KIND_IMPROVED if self.improved else KIND_VOXEL
        self._cells_total = bitops.n_cells(self.grid)

        words = bitops.pack_words(bits)
        counts = bitops.popcount(words)
        if self.improved:
            centroids, offsets = check_db_centroids(centroids, offsets, counts)

        order = np.argsort(counts, kind="stable").astype(np.int64)
        sorted_counts = counts[order]
        bucket_counts, starts = np.unique(sorted_counts, return_index=True)
        self._bucket_counts = bucket_counts.astype(np.int64)
        self._bucket_starts = np.append(starts, counts.size).astype(np.int64)
        self._ids = order
        self._words_t = bitops.to_wordmajor(words[order])
        self._cells: list[np.ndarray] = []
        self._cents: list[np.ndarray] = []
        if self.improved:
            for b, a in enumerate(self._bucket_counts):
                rows = order[self._bucket_starts[b]:self._bucket_starts[b + 1]]
                self._cells.append(self._bucket_cells(bits[rows], int(a)))
                self._cents.append(self._bucket_centroids(centroids, offsets[rows], int(a)))

    def _bucket_cells(self, bits: np.ndarray, a: int) -> np.ndarray:
        """Cell indices ``(a, m) uint16`` of the ``m`` entries of a bucket."""
        _, idx = bitops.unpack_cells_rows(bits, self._cells_total)
        return np.ascontiguousarray(idx.reshape(bits.shape[0], a).T.astype(_CELL_DTYPE))

    @staticmethod
    def _bucket_centroids(centroids: np.ndarray, starts: np.ndarray, a: int) -> np.ndarray:
        """Centroids ``(3, a, m) float32`` of entries whose CSR rows begin at ``starts (m,)``."""
        rows = starts[:, None] + np.arange(a, dtype=np.int64)[None, :]
        block = centroids[rows.ravel()].reshape(starts.size, a, 3)
        return np.ascontiguousarray(block.transpose(2, 1, 0))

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
        """Entries per bucket: ``(K,) int64``."""
        return np.diff(self._bucket_starts)

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays this index holds (descriptors, ids, bucket tables)."""
        held = [self._words_t, self._ids, self._bucket_counts, self._bucket_starts, *self._cells, *self._cents]
        return int(sum(x.nbytes for x in held))

    # ---------------------------------------------------------------- search

    def search(self, query_frames, k: int = 1, mode: str = "exact", radius: int = PAPER_RADIUS) -> SearchResult:
        """The ``k`` entries nearest to a query.

        Parameters
        ----------
        query_frames : list of (bits, centroids)
            One pair per admissible frame of the query: ``bits (B,) uint8`` and,
            for the improved kind, ``centroids (a, 3)`` float64 (or float32),
            ``a`` the popcount of ``bits``; ``None`` (or a bare ``bits`` array)
            for the voxel kind.
        k : int
            Number of neighbours, ``>= 1``. Fewer are returned if the index
            (or, in paper mode, the scanned window) holds fewer.
        mode : {"exact", "paper"}
        radius : int
            Paper mode only: the empty-cell window half-width ``r``.

        Returns
        -------
        SearchResult
            Hits ``(entry_id, distance, frame_index)`` sorted by
            ``(distance, entry_id)``, plus scan statistics.

        Raises
        ------
        IndexQueryError
            On a malformed query or parameter.
        """
        k = check_k(k)
        mode = check_mode(mode)
        radius = check_radius(radius)
        frames = check_query_frames(query_frames, self.grid, self.improved)
        qa = np.array([f.count for f in frames], dtype=np.int64)

        bound_fn = improved_count_bound if self.improved else voxel_count_bound
        frame_bounds = bound_fn(qa[:, None], self._bucket_counts[None, :])  # (F, K)
        exact = mode == "exact"
        if exact:
            bounds = frame_bounds.min(axis=0)
            visit = np.argsort(bounds, kind="stable")
        else:
            in_window = np.abs(self._bucket_counts[None, :] - qa[:, None]) <= radius
            visit = np.flatnonzero(in_window.any(axis=0))

        dense = [_DenseFrame(f, self._cells_total) for f in frames] if self.improved else None
        top = TopK(k)
        visited = scanned = terms = 0
        for b in visit:
            thr = top.threshold + BOUND_SLACK
            if exact and top.full and bounds[b] > thr:
                break
            # Frames whose count bound already exceeds the k-th best cannot
            # improve it in this bucket (only possible once the top is full).
            active = np.flatnonzero(frame_bounds[:, b] <= thr) if top.full else np.arange(len(frames))
            if active.size == 0:
                continue
            s, e = int(self._bucket_starts[b]), int(self._bucket_starts[b + 1])
            dist, n_terms = self._scan_bucket(b, s, e, frames, qa, active, dense, thr)
            best, frame = best_over_frames(dist)
            keep = np.isfinite(best)
            top.offer(best[keep], self._ids[s:e][keep], frame[keep])
            visited += 1
            scanned += e - s
            terms += n_terms
        stats = SearchStats(visited, self.n_buckets, scanned, terms)
        return SearchResult(top.hits(), stats)

    def _scan_bucket(self, b: int, s: int, e: int, frames: list[QueryFrame], qa: np.ndarray,
                     active: np.ndarray, dense: list[_DenseFrame] | None, thr: float) -> tuple[np.ndarray, int]:
        """Distances ``(F, m) float64`` of the query frames to bucket ``b``.

        Frames not in ``active``, and for the improved kind (entry, frame) pairs
        whose occupancy bound exceeds ``thr``, are left at ``inf``. Also
        returns the number of centroid terms evaluated.
        """
        m = e - s
        bcount = int(self._bucket_counts[b])
        words_t = self._words_t[:, s:e]
        dist = np.full((len(frames), m), np.inf)
        n_terms = 0
        for f in active:
            common = bitops.and_count_wordmajor(words_t, frames[f].words)
            if not self.improved:
                dist[f] = voxel_distance(qa[f], bcount, common)
                continue
            need = np.flatnonzero(improved_occupancy_bound(qa[f], bcount, common) <= thr)
            if need.size == 0:
                continue
            cols = None if need.size == m else need
            sums = self._centroid_sums(b, dense[f], cols)
            dist[f, need] = improved_distance(qa[f], bcount, common[need], sums)
            n_terms += need.size
        return dist, n_terms

    def _centroid_sums(self, b: int, frame: _DenseFrame, cols: np.ndarray | None) -> np.ndarray:
        """``S`` of eq. 6 for the entries ``cols`` of bucket ``b`` (all if None): ``(m',) float64``.

        Left-to-right sum in increasing cell order: the per-cell terms form an
        ``(a, m')`` array (non-common cells exactly 0) accumulated over axis 0.
        ``np.add.accumulate`` is sequential by definition, whereas
        ``np.add.reduce`` / ``reduceat`` may switch to pairwise summation
        (they do when the reduced axis is contiguous, e.g. ``m' = 1``), which
        would make equal distances differ in the last bit.
        """
        cells = self._cells[b]
        cents = self._cents[b]
        if cols is not None:
            cells = cells[:, cols]
            cents = cents[:, :, cols]
        common = frame.mask[cells]
        dx = frame.coords[0][cells] - cents[0]
        dy = frame.coords[1][cells] - cents[1]
        dz = frame.coords[2][cells] - cents[2]
        term = np.sqrt(dx * dx + dy * dy + dz * dz)
        term = np.where(common, term, 0.0)
        if term.shape[0] == 0:
            return np.zeros(term.shape[1], dtype=np.float64)
        return np.add.accumulate(term, axis=0)[-1]
