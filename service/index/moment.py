"""Exact nearest-neighbour search over moment descriptors (paper eq. 4).

The paper sorts the database "enabling dichotomous efficient search". Here the
entries are sorted by their first (smallest) principal moment; a query's
position is found by binary search and the scan expands outward in both
directions, always on the side of the smaller gap. Since
``v = |d1 - d2|^2 >= (x1 - x2)^2`` with ``x`` the first component, the scan
stops once both next entries' ``(x - x_q)^2`` exceed the current k-th best
distance. Rounding is monotone, so the bound also holds for the computed
values, and the result equals brute force, ties included (lowest entry id,
then lowest frame). The scan is compiled (:mod:`service.index._scan`,
``MomentScan``), one call per query.
"""

from __future__ import annotations

import numpy as np

from ._scan import MomentScan
from .distance import BOUND_SLACK
from .errors import IndexQueryError
from .result import Hit, SearchResult, SearchStats
from .validate import check_db_genus, check_db_moments, check_k, check_query_genus, check_query_moments


class MomentIndex:
    """Sorted moment descriptors with an outward-expanding exact search.

    Parameters
    ----------
    moments : (N, 3) float64
        Principal moments of each entry, ascending within a row (the
        protocol's ``l1 <= l2 <= l3``); entry ids are row numbers.
    genus : (N,) int, optional
        Each entry's surface genus, -1 unknown (as for
        :class:`service.index.VoxelIndex`).

    Raises
    ------
    IndexBuildError
        On a wrong shape / dtype, non-finite or unsorted rows.
    """

    def __init__(self, moments: np.ndarray, genus: np.ndarray | None = None) -> None:
        moments = check_db_moments(moments)
        genus = check_db_genus(genus, moments.shape[0])
        order = np.argsort(moments[:, 0], kind="stable").astype(np.int64)
        self._ids = order
        self._m = np.ascontiguousarray(moments[order])
        self._x = np.ascontiguousarray(self._m[:, 0])
        self._genus = None if genus is None else np.ascontiguousarray(genus[order])
        self._scan = MomentScan(self._m, self._x, self._ids, BOUND_SLACK, self._genus)

    def __len__(self) -> int:
        return int(self._ids.size)

    @property
    def scan(self) -> MomentScan:
        """The compiled scan over this index's sorted arrays (service/index/_scan.c; FastMatch calls it)."""
        return self._scan

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays held."""
        return int(self._ids.nbytes + self._m.nbytes + self._x.nbytes
                   + (0 if self._genus is None else self._genus.nbytes))

    def search(self, query: np.ndarray, k: int = 1, genus: int | None = None) -> SearchResult:
        """The ``k`` entries nearest to a moment query.

        Parameters
        ----------
        query : (3,) or (F, 3) float64
            Sorted moments, one row per query frame (the moments do not depend
            on the frame, but the API accepts several for uniformity).
        k : int
            ``>= 1``.
        genus : int, optional
            The query's genus; ranking by ``(mismatch, distance, entry_id)``
            as in :meth:`service.index.VoxelIndex.search`.

        Returns
        -------
        SearchResult
            Hits sorted by ``(mismatch, distance, entry_id)``; ``stats.buckets_visited``
            is the number of query frames, ``buckets_total`` is 0 (there are
            no buckets), ``entries_scanned`` the entries evaluated.

        Raises
        ------
        IndexQueryError
        """
        k = check_k(k)
        q = check_query_moments(query)
        qgenus = check_query_genus(genus)
        try:
            hits, scanned = self._scan.search(np.ascontiguousarray(q), k, qgenus)
        except ValueError as exc:
            raise IndexQueryError(str(exc)) from None
        return SearchResult(tuple(Hit(*h) for h in hits), SearchStats(q.shape[0], 0, scanned))
