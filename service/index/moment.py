"""Exact nearest-neighbour search over moment descriptors (paper eq. 4).

The paper sorts the database "enabling dichotomous efficient search". Here the
entries are sorted by their first (smallest) principal moment; a query's
position is found by binary search and the scan expands outward in both
directions in blocks of growing size. Since ``v = |d1 - d2|^2 >= (x1 - x2)^2``
with ``x`` the first component, a direction stops once its next entry's
``(x - x_q)^2`` exceeds the current k-th best distance. Rounding is monotone,
so the bound also holds for the computed values, and the result equals brute
force, ties included (lowest entry id, then lowest frame).
"""

from __future__ import annotations

import numpy as np

from .distance import BOUND_SLACK
from .errors import IndexBuildError
from .result import SearchResult, SearchStats
from .topk import TopK, best_over_frames, select, to_hits
from .validate import check_db_moments, check_k, check_query_moments

#: First block size of the outward scan; blocks double up to the maximum.
BLOCK_START = 64
BLOCK_MAX = 1 << 16


class MomentIndex:
    """Sorted moment descriptors with an outward-expanding exact search.

    Parameters
    ----------
    moments : (N, 3) float64
        Principal moments of each entry, ascending within a row (the
        protocol's ``l1 <= l2 <= l3``); entry ids are row numbers.
    block_start : int
        Entries per direction in the first block of the outward scan.

    Raises
    ------
    IndexBuildError
        On a wrong shape / dtype, non-finite or unsorted rows.
    """

    def __init__(self, moments: np.ndarray, block_start: int = BLOCK_START) -> None:
        moments = check_db_moments(moments)
        if not isinstance(block_start, int) or not 1 <= block_start <= BLOCK_MAX:
            raise IndexBuildError(f"block_start must be an integer in 1..{BLOCK_MAX}, got {block_start!r}")
        self._block_start = block_start
        order = np.argsort(moments[:, 0], kind="stable").astype(np.int64)
        self._ids = order
        self._m = np.ascontiguousarray(moments[order])
        self._x = np.ascontiguousarray(self._m[:, 0])

    def __len__(self) -> int:
        return int(self._ids.size)

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays held."""
        return int(self._ids.nbytes + self._m.nbytes + self._x.nbytes)

    def search(self, query: np.ndarray, k: int = 1) -> SearchResult:
        """The ``k`` entries nearest to a moment query.

        Parameters
        ----------
        query : (3,) or (F, 3) float64
            Sorted moments, one row per query frame (the moments do not depend
            on the frame, but the API accepts several for uniformity).
        k : int
            ``>= 1``.

        Returns
        -------
        SearchResult
            Hits sorted by ``(distance, entry_id)``; ``stats.buckets_visited``
            counts the blocks scanned (summed over frames), ``buckets_total``
            is 0 (there are no buckets).

        Raises
        ------
        IndexQueryError
        """
        k = check_k(k)
        q = check_query_moments(query)
        n = self._x.size
        if n <= 2 * self._block_start:
            # The first block of the outward scan would hold every entry
            # anyway: one pass over all entries and frames.
            d = self._m[None, :, :] - q[:, None, :]
            dist = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]  # (F, N)
            if q.shape[0] == 1:
                best, frame = dist[0], np.zeros(n, dtype=np.int64)
            else:
                best, frame = best_over_frames(dist)
            top = TopK(k)
            top.offer(best, self._ids, frame)
            return SearchResult(top.hits(), SearchStats(q.shape[0], 0, n * q.shape[0]))
        parts = []
        blocks = scanned = 0
        for f, qf in enumerate(q):
            top, nb, ns = self._search_frame(qf, k)
            parts.append((top.dist, top.ids, np.full(top.ids.size, f, dtype=np.int64)))
            blocks += nb
            scanned += ns
        dist, ids, frames = (np.concatenate(x) for x in zip(*parts))
        # Per entry, keep its best frame (lowest distance, then lowest frame):
        # the union of the per-frame top-k holds the global top-k.
        order = np.lexsort((frames, dist, ids))
        first = np.ones(order.size, dtype=bool)
        first[1:] = ids[order][1:] != ids[order][:-1]
        keep = order[first]
        hits = to_hits(*select(dist[keep], ids[keep], frames[keep], k))
        return SearchResult(hits, SearchStats(blocks, 0, scanned))

    def _search_frame(self, q: np.ndarray, k: int) -> tuple[TopK, int, int]:
        """Top-k for one frame ``q (3,) float64``; also blocks and entries scanned."""
        n = self._x.size
        qx = float(q[0])
        lo = hi = int(np.searchsorted(self._x, qx))  # x[:lo] < qx <= x[hi:]
        top = TopK(k)
        block = self._block_start
        blocks = scanned = 0
        while True:
            thr = top.threshold + BOUND_SLACK
            go_left = lo > 0 and _sq(self._x[lo - 1] - qx) <= thr
            go_right = hi < n and _sq(self._x[hi] - qx) <= thr
            if not (go_left or go_right):
                break
            new_lo = max(0, lo - block) if go_left else lo
            new_hi = min(n, hi + block) if go_right else hi
            idx = np.r_[new_lo:lo, hi:new_hi]
            d = self._m[idx] - q
            dist = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
            top.offer(dist, self._ids[idx], np.zeros(idx.size, dtype=np.int64))
            lo, hi = new_lo, new_hi
            blocks += 1
            scanned += idx.size
            block = min(2 * block, BLOCK_MAX)
        return top, blocks, scanned


def _sq(x) -> float:
    x = float(x)
    return x * x
