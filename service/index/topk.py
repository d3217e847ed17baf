"""The k best candidates under the ranking ``(distance, entry_id, frame_index)``.

This is exactly the order of a brute-force argmin over entries in id order
with the frames of each entry tried in order: the lowest distance wins, then
the lowest entry id, then the lowest frame.
"""

from __future__ import annotations

import numpy as np

from .result import Hit


def best_over_frames(dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per entry, the minimum over frames and the lowest frame achieving it.

    Parameters
    ----------
    dist : (F, M) float64
        Distance of each query frame to each entry.

    Returns
    -------
    best : (M,) float64
    frame : (M,) int64
    """
    frame = np.argmin(dist, axis=0)  # first occurrence = lowest frame on ties
    best = np.take_along_axis(dist, frame[None, :], axis=0)[0]
    return best, frame.astype(np.int64, copy=False)


def select(dist: np.ndarray, ids: np.ndarray, frames: np.ndarray, k: int):
    """The ``k`` best of a candidate set, sorted.

    Parameters
    ----------
    dist : (M,) float64
    ids : (M,) int64
        Distinct entry ids.
    frames : (M,) int64
    k : int
        ``>= 1``.

    Returns
    -------
    dist, ids, frames : (min(k, M),) arrays, sorted by ``(dist, ids, frames)``.
    """
    if dist.size > k:
        # Everything strictly above the k-th smallest distance is out; keep
        # the whole tie group at the k-th value so the id order decides.
        kth = np.partition(dist, k - 1)[k - 1]
        keep = dist <= kth
        dist, ids, frames = dist[keep], ids[keep], frames[keep]
    order = np.lexsort((frames, ids, dist))[:k]
    return dist[order], ids[order], frames[order]


class TopK:
    """Running k best over candidates offered in any order.

    Each entry id must be offered at most once (with its best frame already
    chosen, see :func:`best_over_frames`).
    """

    def __init__(self, k: int) -> None:
        self.k = k
        self.dist = np.empty(0, dtype=np.float64)
        self.ids = np.empty(0, dtype=np.int64)
        self.frames = np.empty(0, dtype=np.int64)

    @property
    def full(self) -> bool:
        """Whether ``k`` candidates are held."""
        return self.dist.size >= self.k

    @property
    def threshold(self) -> float:
        """The current k-th best distance, ``inf`` while fewer than ``k`` are held."""
        return float(self.dist[-1]) if self.full else float("inf")

    def offer(self, dist: np.ndarray, ids: np.ndarray, frames: np.ndarray) -> None:
        """Merge candidates ``dist (M,) float64``, ``ids (M,) int64``, ``frames (M,) int64``."""
        if dist.size == 0:
            return
        if self.k == 1:
            self._offer_one(dist, ids, frames)
            return
        if self.full:
            keep = dist <= self.threshold
            if not keep.any():
                return
            dist, ids, frames = dist[keep], ids[keep], frames[keep]
        self.dist, self.ids, self.frames = select(
            np.concatenate((self.dist, dist)),
            np.concatenate((self.ids, ids)),
            np.concatenate((self.frames, frames)),
            self.k,
        )

    def _offer_one(self, dist: np.ndarray, ids: np.ndarray, frames: np.ndarray) -> None:
        """:meth:`offer` for ``k = 1``: the lowest ``(dist, id, frame)`` without a sort."""
        i = int(np.argmin(dist))
        d = dist[i]
        if self.full and d > self.dist[0]:
            return
        tie = np.flatnonzero(dist == d)
        if tie.size > 1:  # lowest id, then lowest frame, among the equal distances
            i = int(tie[np.lexsort((frames[tie], ids[tie]))[0]])
        cand = (int(ids[i]), int(frames[i]))
        if self.full and d == self.dist[0] and (int(self.ids[0]), int(self.frames[0])) <= cand:
            return
        self.dist = np.array([d], dtype=np.float64)
        self.ids = np.array([cand[0]], dtype=np.int64)
        self.frames = np.array([cand[1]], dtype=np.int64)

    def hits(self) -> tuple[Hit, ...]:
        """The held candidates as sorted :class:`Hit` tuples."""
        return to_hits(self.dist, self.ids, self.frames)


def to_hits(dist: np.ndarray, ids: np.ndarray, frames: np.ndarray) -> tuple[Hit, ...]:
    """Ranked arrays ``(M,)`` as a tuple of :class:`Hit` with Python scalars."""
    return tuple(Hit(int(i), float(d), int(f)) for d, i, f in zip(dist, ids, frames))
