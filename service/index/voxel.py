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
    improved_upper_bound,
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
#: Both modes take the next buckets in visiting order in batches of up to this
#: many entries (at least one bucket), one vectorized pass per contiguous run
#: of buckets; the budget doubles per batch up to the maximum. A Python round
#: trip costs about as much as scanning the bits of a thousand entries, so
#: batching wins even though it scans a few more entries than a strict
#: bucket-by-bucket visit would.
BATCH_START = 4096
BATCH_MAX = 1 << 16
#: Improved kind: entries of a run whose centroid term is evaluated first
#: (smallest occupancy bounds), to tighten the threshold for the others.
CENTROID_PROBE = 16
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
    batch_start : int
        Entries in the first scan batch (see :data:`BATCH_START`); 1 scans
        bucket by bucket at first. Affects speed and statistics, not results.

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
                 offsets: np.ndarray | None = None, batch_start: int = BATCH_START) -> None:
        self.grid = check_grid(grid)
        if not isinstance(batch_start, int) or not 1 <= batch_start <= BATCH_MAX:
            raise IndexBuildError(f"batch_start must be an integer in 1..{BATCH_MAX}, got {batch_start!r}")
        self._batch_start = batch_start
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
        self._bucket_sizes = np.diff(self._bucket_starts)
        self._ids = order
        self._entry_counts = sorted_counts.astype(np.int32)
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
        """Entries per bucket: ``(K,) int64`` (a copy)."""
        return self._bucket_sizes.copy()

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays this index holds (descriptors, ids, bucket tables)."""
        held = [self._words_t, self._ids, self._entry_counts, self._bucket_counts, self._bucket_starts,
                self._bucket_sizes, *self._cells, *self._cents]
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
            visit_bounds = bounds[visit]  # non-decreasing
        else:
            in_window = np.abs(self._bucket_counts[None, :] - qa[:, None]) <= radius
            visit = np.flatnonzero(in_window.any(axis=0))
        sizes = self._bucket_sizes[visit]
        visit_end = np.cumsum(sizes)  # entries before the end of each visited bucket
        visit_begin = visit_end - sizes

        dense = [_DenseFrame(f, self._cells_total) for f in frames] if self.improved else None
        top = TopK(k)
        visited = scanned = terms = 0
        pos, budget = 0, self._batch_start
        while pos < visit.size:
            thr = top.threshold + BOUND_SLACK
            # The next buckets in visiting order, as many as the entry budget
            # allows (at least one); in exact mode only those whose bound does
            # not exceed the current k-th best: the visited buckets are always
            # a prefix of the bound order, and the search stops at the first
            # bucket whose bound exceeds the k-th best.
            end = int(np.searchsorted(visit_end, visit_begin[pos] + budget, "right"))
            end = max(end, pos + 1)
            if exact and top.full:
                stop = int(np.searchsorted(visit_bounds, thr, "right"))
                if stop <= pos:
                    break
                end = min(end, stop)
            batch = visit[pos:end]
            pos = end
            budget = min(2 * budget, BATCH_MAX)
            # Runs of adjacent buckets, most promising first; in exact mode
            # each is trimmed to the buckets still under the k-th best, which
            # the runs scanned before it may have tightened.
            runs = _runs(np.sort(batch))
            if exact:
                runs.sort(key=lambda r: float(bounds[r].min()))
            for run in runs:
                if exact and top.full:
                    run = run[bounds[run] <= top.threshold + BOUND_SLACK]
                for sub in _runs(run):
                    b0, b1 = int(sub[0]), int(sub[-1]) + 1
                    terms += self._scan_run(b0, b1, frames, qa, frame_bounds, dense, top)
                    visited += b1 - b0
                    scanned += int(self._bucket_starts[b1] - self._bucket_starts[b0])
        stats = SearchStats(visited, self.n_buckets, scanned, terms)
        return SearchResult(top.hits(), stats)

    def _scan_run(self, b0: int, b1: int, frames: list[QueryFrame], qa: np.ndarray, frame_bounds: np.ndarray,
                  dense: list[_DenseFrame] | None, top: TopK) -> int:
        """Scan the contiguous buckets ``b0:b1`` and offer their entries to ``top``.

        Returns the number of (entry, frame) centroid terms evaluated.
        """
        s, e = int(self._bucket_starts[b0]), int(self._bucket_starts[b1])
        thr = top.threshold + BOUND_SLACK
        # Frames whose count bound exceeds the k-th best in every bucket of
        # the run cannot improve it here (possible only once the top is full).
        active = np.flatnonzero(frame_bounds[:, b0:b1].min(axis=1) <= thr)
        words_t = self._words_t[:, s:e]
        counts = self._entry_counts[s:e]
        n_frames, m = len(frames), e - s
        common = np.zeros((n_frames, m), dtype=np.int64)
        for f in active:
            common[f] = bitops.and_count_wordmajor(words_t, frames[f].words)
        dist = np.full((n_frames, m), np.inf)
        if not self.improved:
            dist[active] = voxel_distance(qa[active, None], counts[None, :], common[active])
            n_terms = 0
        else:
            n_terms = self._improved_distances(b0, b1, s, qa, active, common, dense, top, dist)
        best, frame = best_over_frames(dist)
        keep = np.isfinite(best)
        top.offer(best[keep], self._ids[s:e][keep], frame[keep])
        return n_terms

    def _improved_distances(self, b0: int, b1: int, s: int, qa: np.ndarray, active: np.ndarray,
                            common: np.ndarray, dense: list[_DenseFrame], top: TopK, dist: np.ndarray) -> int:
        """Fill ``dist (F, m)`` for the run ``b0:b1`` (first entry ``s``) where needed.

        The centroid term of a (frame, entry) pair is evaluated only if its
        occupancy bound ``|A xor B| / (a + b)`` does not exceed a threshold
        ``t``, the k-th smallest among the current top's distances and upper
        bounds of this run's entries (each bounds a distinct entry's distance
        from above). First the ``CENTROID_PROBE`` entries with the smallest
        occupancy bounds are evaluated, which tightens ``t`` with their exact
        distances; then the remaining pairs still under ``t``. Returns the
        number of pairs evaluated.
        """
        m = dist.shape[1]
        counts = self._entry_counts[s:s + m]
        lower = np.full(dist.shape, np.inf)
        upper = np.full(dist.shape, np.inf)
        lower[active] = improved_occupancy_bound(qa[active, None], counts[None, :], common[active])
        upper[active] = improved_upper_bound(qa[active, None], counts[None, :], common[active])
        need = lower <= _kth(np.concatenate((top.dist, upper.min(axis=0))), top.k) + BOUND_SLACK
        n_terms = 0
        if m > CENTROID_PROBE:
            entry_lower = np.where(need, lower, np.inf).min(axis=0)
            probe = np.argpartition(entry_lower, CENTROID_PROBE - 1)[:CENTROID_PROBE]
            first = np.zeros_like(need)
            first[:, probe] = need[:, probe]
            n_terms += self._fill_centroid_terms(b0, s, qa, common, dense, first, dist)
            need &= ~first
            # Exact distances of the probed entries, upper bounds of the others.
            bound = np.where(first.any(axis=0), dist.min(axis=0), upper.min(axis=0))
            need &= lower <= _kth(np.concatenate((top.dist, bound)), top.k) + BOUND_SLACK
        n_terms += self._fill_centroid_terms(b0, s, qa, common, dense, need, dist)
        return n_terms

    def _fill_centroid_terms(self, b0: int, s: int, qa: np.ndarray, common: np.ndarray,
                             dense: list[_DenseFrame], need: np.ndarray, dist: np.ndarray) -> int:
        """Set ``dist[f, p]`` to eq. 6 for every ``need[f, p]`` of the run starting at bucket ``b0``."""
        cols_any = np.flatnonzero(need.any(axis=0))
        if cols_any.size == 0:
            return 0
        counts = self._entry_counts[s:s + dist.shape[1]]
        local = self._bucket_starts[b0:] - s
        buckets = np.unique(np.searchsorted(local, cols_any, "right") - 1)
        n_terms = 0
        for lb in buckets:
            lo, hi = int(local[lb]), int(local[lb + 1])
            for f in np.flatnonzero(need[:, lo:hi].any(axis=1)):
                cols = np.flatnonzero(need[f, lo:hi])
                sums = self._centroid_sums(b0 + int(lb), dense[f], None if cols.size == hi - lo else cols)
                at = lo + cols
                dist[f, at] = improved_distance(qa[f], counts[at], common[f, at], sums)
                n_terms += cols.size
        return n_terms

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


def _kth(values: np.ndarray, k: int) -> float:
    """The k-th smallest of ``values (M,)``, ``inf`` if ``M < k``."""
    if values.size < k:
        return float("inf")
    return float(np.partition(values, k - 1)[k - 1])


def _runs(buckets: np.ndarray) -> list[np.ndarray]:
    """Split increasing bucket indices ``(n,)`` into runs of consecutive ones."""
    if buckets.size == 0:
        return []
    return np.split(buckets, np.flatnonzero(np.diff(buckets) != 1) + 1)
