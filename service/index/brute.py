"""Brute-force references: every entry, every frame, then the k best.

No buckets, no bounds, no pruning: the numpy baseline that the indexes are
measured against (``bench/bench_search.py``) and checked against
(``tests/service/test_index.py``, which also checks these against a plain
Python set-logic reference). Entries are held in id order; the centroid sum of
eq. 6 is accumulated per entry with ``np.bincount`` over the CSR rows, a
sequential sum in increasing cell order, the evaluation order fixed in
:mod:`service.index.distance`.
"""

from __future__ import annotations

import numpy as np

from . import bitops
from .distance import improved_distance, voxel_distance
from .errors import IndexBuildError
from .result import SearchResult, SearchStats
from .topk import best_over_frames, mismatch, select_combined, to_hits
from .validate import (
    check_db_bits,
    check_db_centroids,
    check_db_genus,
    check_db_moments,
    check_grid,
    check_k,
    check_query_frames,
    check_query_genus,
    check_query_moments,
)

#: Entries per vectorized block of the occupancy scan (bounds temporaries).
SCAN_BLOCK = 1 << 16
#: CSR rows per block of the centroid scan (cut at entry boundaries).
CENTROID_BLOCK_ROWS = 1 << 21


class BruteForceVoxel:
    """Exhaustive search over voxel / improved-voxel descriptors.

    Parameters
    ----------
    bits : (N, B) uint8
    grid : int
    centroids : (T, 3) float32, optional
    offsets : (N + 1,) int64, optional
    genus : (N,) int, optional
        As for :class:`service.index.voxel.VoxelIndex`.
    """

    def __init__(self, bits: np.ndarray, grid: int = 10, centroids: np.ndarray | None = None,
                 offsets: np.ndarray | None = None, genus: np.ndarray | None = None) -> None:
        self.grid = check_grid(grid)
        bits = check_db_bits(bits, self.grid)
        self._genus = check_db_genus(genus, bits.shape[0])
        if (centroids is None) != (offsets is None):
            raise IndexBuildError("centroids and offsets must be given together (improved kind) or not at all")
        self.improved = centroids is not None
        words = bitops.pack_words(bits)
        self._counts = bitops.popcount(words)
        self._words_t = bitops.to_wordmajor(words)
        if self.improved:
            centroids, self._offsets = check_db_centroids(centroids, offsets, self._counts)
            self._cents = centroids
            self._rows = np.repeat(np.arange(self._counts.size, dtype=np.int64), self._counts)
            self._cells = bitops.unpack_cells_rows(bits, bitops.n_cells(self.grid))[1]

    def __len__(self) -> int:
        return int(self._counts.size)

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays held."""
        held = [self._counts, self._words_t]
        if self.improved:
            held += [self._cents, self._offsets, self._rows, self._cells]
        return int(sum(x.nbytes for x in held))

    def distances(self, query_frames) -> np.ndarray:
        """Distance of every frame to every entry: ``(F, N) float64``."""
        frames = check_query_frames(query_frames, self.grid, self.improved)
        n = len(self)
        out = np.empty((len(frames), n), dtype=np.float64)
        for f, frame in enumerate(frames):
            common = np.empty(n, dtype=np.int64)
            for s in range(0, n, SCAN_BLOCK):
                common[s:s + SCAN_BLOCK] = bitops.and_count_wordmajor(self._words_t[:, s:s + SCAN_BLOCK], frame.words)
            if self.improved:
                out[f] = improved_distance(frame.count, self._counts, common, self._centroid_sums(frame))
            else:
                out[f] = voxel_distance(frame.count, self._counts, common)
        return out

    def _centroid_sums(self, frame) -> np.ndarray:
        """``S`` of eq. 6 for every entry: ``(N,) float64``."""
        n = len(self)
        cells = bitops.n_cells(self.grid)
        mask = np.zeros(cells, dtype=bool)
        mask[frame.cells] = True
        coords = np.zeros((cells, 3), dtype=np.float64)
        coords[frame.cells] = frame.centroids
        sums = np.zeros(n, dtype=np.float64)
        # Cut the CSR at entry boundaries so each entry's sum stays sequential.
        cuts = np.searchsorted(self._offsets, np.arange(0, self._offsets[-1], CENTROID_BLOCK_ROWS), side="right") - 1
        cuts = np.unique(np.concatenate(([0], cuts, [n])))
        for j0, j1 in zip(cuts[:-1], cuts[1:]):
            r0, r1 = self._offsets[j0], self._offsets[j1]
            c = self._cells[r0:r1]
            d = coords[c] - self._cents[r0:r1]
            term = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
            term[~mask[c]] = 0.0
            sums[j0:j1] = np.bincount(self._rows[r0:r1] - j0, weights=term, minlength=j1 - j0)
        return sums

    def search(self, query_frames, k: int = 1, genus: int | None = None) -> SearchResult:
        """The ``k`` nearest entries; same contract as ``VoxelIndex.search`` (exact mode)."""
        k = check_k(k)
        miss = mismatch(self._genus, check_query_genus(genus))
        best, frame = best_over_frames(self.distances(query_frames))
        d, ids, fr = select_combined(best, np.arange(best.size, dtype=np.int64), frame, k, miss)
        return SearchResult(to_hits(d, ids, fr), SearchStats(1, 1, len(self)))


class BruteForceMoment:
    """Exhaustive search over moment descriptors ``(N, 3) float64``."""

    def __init__(self, moments: np.ndarray, genus: np.ndarray | None = None) -> None:
        self._m = check_db_moments(moments)
        self._genus = check_db_genus(genus, self._m.shape[0])

    def __len__(self) -> int:
        return int(self._m.shape[0])

    def distances(self, query: np.ndarray) -> np.ndarray:
        """Squared Euclidean distance of every frame to every entry: ``(F, N) float64``."""
        q = check_query_moments(query)
        d = self._m[None, :, :] - q[:, None, :]
        return d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]

    def search(self, query: np.ndarray, k: int = 1, genus: int | None = None) -> SearchResult:
        """The ``k`` nearest entries; same contract as ``MomentIndex.search``."""
        k = check_k(k)
        miss = mismatch(self._genus, check_query_genus(genus))
        best, frame = best_over_frames(self.distances(query))
        d, ids, fr = select_combined(best, np.arange(best.size, dtype=np.int64), frame, k, miss)
        return SearchResult(to_hits(d, ids, fr), SearchStats(1, 1, len(self)))
