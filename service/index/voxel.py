"""Nearest-neighbour search over voxel and improved-voxel descriptors.

Entries are grouped into buckets of equal occupied-cell count ``b`` (the
paper's empty-cell count ``n^3 - b``, section 5 "Database Search
Optimization"), each bucket stored contiguously and the buckets in increasing
count, so that any set of adjacent buckets is one contiguous slice of entries.

Two modes:

- ``"paper"``: scan the buckets whose empty-cell count lies within ``radius``
  of the query's (of any query frame), as the paper does. Fast, may miss the
  best entry.
- ``"exact"``: visit buckets in increasing order of a lower bound on the
  distance that depends on the counts only (voxel: ``|a - b| / max(a, b)``,
  improved: ``|a - b| / (a + b)``; the minimum over the query frames), and
  stop when the next bound exceeds the current k-th best. Equal to brute
  force, ties included (lowest entry id, then lowest frame).

A search proceeds in *rounds*: each takes the next buckets in visiting order
(up to an entry budget that grows per round; in exact mode only those whose
bound does not exceed the current k-th best), splits them into runs of
adjacent buckets (at most a few: a prefix of the bound order is a union of
one count interval per query frame) and evaluates all their entries against
all query frames at once: the AND-popcount as one ``(F, W, M)`` numpy pass,
the distances as ``(F, M)`` arrays. The number of numpy calls per round does
not depend on the number of buckets or frames; a small index is answered in
one round.

For the improved kind the centroid term of eq. 6 is evaluated only for the
(frame, entry) pairs whose occupancy-only bound ``|A xor B| / (a + b)`` does
not exceed a threshold (see :meth:`VoxelIndex._improved_distances`), for all
selected pairs in one gather over the entries' flat cell/centroid rows and one
``np.bincount``. ``bincount`` adds the weights of each bin in input order, so
each pair's sum is the left-to-right sum in increasing cell order that
:mod:`service.index.distance` fixes (``np.add.reduce`` / ``reduceat`` may use
pairwise summation and would not be bit-identical).
"""

from __future__ import annotations

import numpy as np

from . import bitops
from .distance import (
    BOUND_SLACK,
    UPPER_MARGIN,
    improved_count_bound,
    improved_distance,
    voxel_count_bound,
    voxel_distance,
)
from .errors import IndexBuildError
from .result import SearchResult, SearchStats
from .topk import TopK
from .validate import (
    PreparedQuery,
    check_db_bits,
    check_db_centroids,
    check_grid,
    check_k,
    check_mode,
    check_radius,
    prepare_query,
)

#: The paper's empty-cell radius (``r = 6`` "led to get always the best entry").
PAPER_RADIUS = 6
#: Entries of the first round; the budget grows by :data:`BATCH_GROWTH` per
#: round up to :data:`BATCH_MAX`. A round costs a fixed few dozen numpy calls
#: (tens of microseconds) plus its entries; a small first round gives a good
#: k-th best early, so that exact mode stops at the buckets whose bound exceeds
#: it, and a fast-growing budget takes the rest in one or two more rounds.
BATCH_START = 512
BATCH_GROWTH = 4
BATCH_MAX = 1 << 16
#: Largest ``(F, W, m)`` AND temporary of one numpy call, in 64-bit words.
AND_BLOCK = 1 << 18
#: Largest number of cell rows gathered in one centroid pass.
GATHER_BLOCK = 1 << 17
#: Dtype of stored cell indices (``n^3 - 1 <= 32767``).
_CELL_DTYPE = np.dtype(np.uint16)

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
    batch_start : int
        Entries in the first scan round (see :data:`BATCH_START`); 1 scans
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
    the CSR rows re-laid in that order, entry-major: ``(T,) uint16`` cell
    indices and ``(T, 3) float32`` centroids, each entry's rows contiguous and
    in increasing cell order, with ``(N + 1,) int64`` row offsets.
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
        self._entry_counts = sorted_counts.astype(np.int64)
        self._words_t = bitops.to_wordmajor(words[order])
        self._row_off = np.zeros(counts.size + 1, dtype=np.int64)
        np.cumsum(self._entry_counts, out=self._row_off[1:])
        self._cells = np.zeros(0, dtype=_CELL_DTYPE)
        self._cents = np.zeros((0, 3), dtype=np.float32)
        if self.improved:
            total = int(self._row_off[-1])
            shift = offsets[order] - self._row_off[:-1]
            rows = np.arange(total, dtype=np.int64) + np.repeat(shift, self._entry_counts)
            self._cents = np.ascontiguousarray(centroids[rows])
            _, idx = bitops.unpack_cells_rows(bits[order], self._cells_total)
            self._cells = idx.astype(_CELL_DTYPE)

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
                self._bucket_sizes]
        if self.improved:
            held += [self._row_off, self._cells, self._cents]
        return int(sum(x.nbytes for x in held))

    # ---------------------------------------------------------------- search

    def search(self, query_frames, k: int = 1, mode: str = "exact", radius: int = PAPER_RADIUS, *,
               validated: bool = False) -> SearchResult:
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
        validated : bool
            The frames' values were already validated upstream (no padding
            bits; finite centroids in ``[0, 1]``), e.g. by
            :func:`shapedb.wire.descriptor_from_wire`: skip those scans. Types,
            dtypes and shapes are still checked. Wrong values passed as
            validated give wrong distances, not an error.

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
        q = prepare_query(query_frames, self.grid, self.improved, trusted=validated)
        qa = q.counts
        dense = self._dense_query(q) if self.improved else None

        exact = mode == "exact"
        n = self._ids.size
        if exact and 0 < n <= self._batch_start:
            # The first round would take every bucket: skip the visiting order.
            top = TopK(k)
            terms = self._scan([(0, n)], q, dense, top)
            return SearchResult(top.hits(), SearchStats(self.n_buckets, self.n_buckets, n, terms))
        if exact:
            bound_fn = improved_count_bound if self.improved else voxel_count_bound
            bounds = bound_fn(qa[:, None], self._bucket_counts[None, :]).min(axis=0)  # (K,)
            visit = np.argsort(bounds, kind="stable")
            visit_bounds = bounds[visit]  # non-decreasing
        else:
            in_window = np.abs(self._bucket_counts[None, :] - qa[:, None]) <= radius
            visit = np.flatnonzero(in_window.any(axis=0))
        visit_end = np.cumsum(self._bucket_sizes[visit])  # entries up to the end of each visited bucket

        top = TopK(k)
        visited = scanned = terms = 0
        pos, budget, n_visit = 0, self._batch_start, int(visit.size)
        while pos < n_visit:
            begin = int(visit_end[pos - 1]) if pos else 0
            # The next buckets in visiting order, as many as the entry budget
            # allows (at least one); in exact mode only those whose bound does
            # not exceed the current k-th best: the visited buckets are always
            # a prefix of the bound order, and the search stops at the first
            # bucket whose bound exceeds the k-th best.
            end = max(int(np.searchsorted(visit_end, begin + budget, "right")), pos + 1)
            if exact and top.full:
                stop = int(np.searchsorted(visit_bounds, top.threshold + BOUND_SLACK, "right"))
                if stop <= pos:
                    break
                end = min(end, stop)
            batch = visit[pos:end]
            pos = end
            budget = min(BATCH_GROWTH * budget, BATCH_MAX)
            terms += self._scan(self._ranges(batch), q, dense, top)
            visited += batch.size
            scanned += int(visit_end[end - 1]) - begin
        stats = SearchStats(visited, self.n_buckets, scanned, terms)
        return SearchResult(top.hits(), stats)

    def _dense_query(self, q: PreparedQuery) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The query frames as a map from ``f * n^3 + cell`` to centroid rows.

        Returns ``row (F * n^3,) intp``: the row of frame ``f``'s centroid at
        ``cell`` in ``coords (S + 1, 3) float64`` (all frames' centroids, then
        one zero row that the unoccupied cells map to), and ``occupied
        (S + 1,) float64``: 1.0, and 0.0 for the last row.
        """
        n_frames, cells = q.flags.shape
        total = int(q.counts.sum())
        coords = np.empty((total + 1, 3), dtype=np.float64)
        o = 0
        for c in q.centroids:
            coords[o:o + c.shape[0]] = c
            o += c.shape[0]
        coords[total] = 0.0
        occupied = np.ones(total + 1, dtype=np.float64)
        occupied[total] = 0.0
        row = np.full(n_frames * cells, total, dtype=np.intp)
        row[np.flatnonzero(q.flags)] = np.arange(total)
        return row, coords, occupied

    def _ranges(self, buckets: np.ndarray) -> list[tuple[int, int]]:
        """Entry ranges ``[s, e)`` of the runs of adjacent buckets among ``buckets``."""
        b = np.sort(buckets)
        if int(b[-1]) - int(b[0]) == b.size - 1:
            first, last = b[:1], b[-1:]
        else:
            brk = np.flatnonzero(np.diff(b) != 1)
            first = np.concatenate((b[:1], b[brk + 1]))
            last = np.concatenate((b[brk], b[-1:]))
        return list(zip(self._bucket_starts[first].tolist(), self._bucket_starts[last + 1].tolist()))

    def _common(self, ranges: list[tuple[int, int]], qwords: np.ndarray, m: int) -> np.ndarray:
        """``|A and Q_f|`` for every frame ``f`` and every entry of ``ranges``: ``(F, m) int64``."""
        n_frames, n_words = qwords.shape
        out = np.empty((n_frames, m), dtype=np.int64)
        q3 = qwords[:, :, None]
        step = max(1, AND_BLOCK // (n_frames * n_words))
        o = 0
        for s, e in ranges:
            for c in range(s, e, step):
                d = min(e, c + step)
                masked = np.bitwise_and(self._words_t[None, :, c:d], q3)
                out[:, o:o + d - c] = np.add.reduce(np.bitwise_count(masked), axis=1, dtype=np.uint16)
                o += d - c
        return out

    def _scan(self, ranges: list[tuple[int, int]], q: PreparedQuery, dense: tuple | None, top: TopK) -> int:
        """Evaluate the entries of ``ranges`` against all frames and offer them to ``top``.

        Returns the number of (frame, entry) centroid terms evaluated.
        """
        if len(ranges) == 1:
            s, e = ranges[0]
            pos = np.arange(s, e) if self.improved else None
            counts, ids = self._entry_counts[s:e], self._ids[s:e]
        else:
            pos = np.concatenate([np.arange(s, e) for s, e in ranges])
            counts, ids = self._entry_counts[pos], self._ids[pos]
        common = self._common(ranges, q.words, counts.size)
        qa = q.counts
        if not self.improved:
            dist = voxel_distance(qa[:, None], counts, common)
            best, frame = _best_over_frames(dist)
            top.offer(best, ids, frame)
            return 0
        dist, n_terms = self._improved_distances(qa, counts, common, pos, dense, top)
        best, frame = _best_over_frames(dist)
        keep = np.flatnonzero(best != np.inf)
        top.offer(best[keep], ids[keep], frame[keep])
        return n_terms

    def _improved_distances(self, qa: np.ndarray, counts: np.ndarray, common: np.ndarray, pos: np.ndarray,
                            dense: tuple, top: TopK) -> tuple[np.ndarray, int]:
        """Distances ``(F, m)`` of a round's entries (positions ``pos``), ``inf`` where not needed.

        The centroid term of a (frame, entry) pair is evaluated only if its
        occupancy bound ``|A xor B| / (a + b)`` does not exceed a threshold
        ``t``, the k-th smallest among the current top's distances and upper
        bounds of this round's entries (each bounds a distinct entry's
        distance from above). First the ``k`` entries with the smallest
        occupancy bounds are evaluated (their pairs under ``t``), which
        tightens ``t`` with their exact distances; then the remaining pairs
        still under ``t``. Also returns the number of pairs evaluated.
        """
        # improved_occupancy_bound and improved_upper_bound, sharing the
        # integer parts (same operations, so the same floats).
        ab = qa[:, None] + counts
        xor = ab - 2 * common
        denom = np.maximum(ab, 1)
        lower = xor / denom
        bound = ((xor + common * (1.0 + UPPER_MARGIN)) / denom).min(axis=0)  # per entry, from above
        dist = np.full(lower.shape, np.inf)
        m, k = counts.size, top.k
        need = lower <= _kth_merged(top, bound) + BOUND_SLACK
        n_terms = 0
        if m > k:
            probe = np.argpartition(lower.min(axis=0), k - 1)[:k] if k > 1 else np.argmin(lower.min(axis=0))[None]
            fi, pj = np.nonzero(need[:, probe])
            n_terms += self._fill(fi, probe[pj], qa, counts, common, pos, dense, dist)
            need[:, probe] = False
            # Exact distances of the probed entries, upper bounds of the others.
            bound[probe] = np.minimum(bound[probe], dist[:, probe].min(axis=0))
            need &= lower <= _kth_merged(top, bound) + BOUND_SLACK
        fi, ci = np.nonzero(need)
        n_terms += self._fill(fi, ci, qa, counts, common, pos, dense, dist)
        return dist, n_terms

    def _fill(self, fi: np.ndarray, ci: np.ndarray, qa: np.ndarray, counts: np.ndarray, common: np.ndarray,
              pos: np.ndarray, dense: tuple, dist: np.ndarray) -> int:
        """Set ``dist[fi, ci]`` to eq. 6 (pairs of frame, round column); return how many."""
        if fi.size == 0:
            return 0
        sums = self._centroid_sums(dense, fi, pos[ci])
        dist[fi, ci] = improved_distance(qa[fi], counts[ci], common[fi, ci], sums)
        return int(fi.size)

    def _centroid_sums(self, dense: np.ndarray, frames: np.ndarray, entries: np.ndarray) -> np.ndarray:
        """``S`` of eq. 6 for the pairs ``(frames[i], entries[i])`` (entry positions): ``(P,) float64``.

        The pairs' cell rows are gathered back to back (each entry's rows in
        increasing cell order), the per-cell terms computed elementwise
        (non-common cells exactly 0) and summed per pair with ``np.bincount``,
        a sequential left-to-right sum per bin. Pairs are processed in blocks
        of about :data:`GATHER_BLOCK` rows (each pair whole).
        """
        lens = self._entry_counts[entries]
        ends = np.cumsum(lens)
        n = entries.size
        if int(ends[-1]) <= GATHER_BLOCK:
            return self._centroid_sums_block(dense, frames, entries, lens, ends)
        out = np.empty(n, dtype=np.float64)
        lo = 0
        while lo < n:
            base = int(ends[lo - 1]) if lo else 0
            hi = max(int(np.searchsorted(ends, base + GATHER_BLOCK, "right")), lo + 1)
            out[lo:hi] = self._centroid_sums_block(dense, frames[lo:hi], entries[lo:hi], lens[lo:hi],
                                                   ends[lo:hi] - base)
            lo = hi
        return out

    def _centroid_sums_block(self, dense, frames, entries, lens, ends) -> np.ndarray:
        p = entries.size
        total = int(ends[-1])
        if total == 0:
            return np.zeros(p, dtype=np.float64)
        pair = np.repeat(np.arange(p), lens)
        rows = np.arange(total, dtype=np.int64)
        rows += (self._row_off[entries] - (ends - lens))[pair]
        qrow, coords, occupied = dense
        r = np.take(qrow, np.take(self._cells, rows) + (frames * self._cells_total)[pair])
        # Fancy indexing of 2-D rows is much slower than np.take along axis 0.
        d = np.take(coords, r, axis=0)  # (E, 3) float64
        d -= np.take(self._cents, rows, axis=0)  # float32 -> float64, exact
        d *= d
        term = np.sqrt(d[:, 0] + d[:, 1] + d[:, 2])
        term *= np.take(occupied, r)  # non-common cells: exactly 0
        return np.bincount(pair, weights=term, minlength=p)


def _best_over_frames(dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`service.index.topk.best_over_frames`, without its generic gather."""
    if dist.shape[0] == 1:
        return dist[0], np.zeros(dist.shape[1], dtype=np.int64)
    frame = np.argmin(dist, axis=0)  # first occurrence = lowest frame on ties
    return dist[frame, np.arange(dist.shape[1])], frame


def _kth_merged(top: TopK, values: np.ndarray) -> float:
    """The k-th smallest of the top's distances and ``values`` (distinct entries), ``inf`` if fewer."""
    if top.k == 1:
        return min(top.threshold, float(values.min())) if values.size else top.threshold
    return _kth(np.concatenate((top.dist, values)), top.k)


def _kth(values: np.ndarray, k: int) -> float:
    """The k-th smallest of ``values (M,)``, ``inf`` if ``M < k``."""
    if values.size < k:
        return float("inf")
    return float(np.partition(values, k - 1)[k - 1])
