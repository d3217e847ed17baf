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


def mismatch(entry_genus: np.ndarray | None, query_genus: int) -> np.ndarray | None:
    """Topology mismatch per entry, ``(M,) int64`` (1: both genera known and different), or None (none)."""
    if entry_genus is None or query_genus < 0:
        return None
    g = np.asarray(entry_genus, dtype=np.int64)
    return ((g >= 0) & (g != query_genus)).astype(np.int64)


def select_combined(dist: np.ndarray, ids: np.ndarray, frames: np.ndarray, k: int, miss: np.ndarray | None):
    """The ``k`` best under the combined ranking ``(mismatch, distance, id, frame)``, sorted.

    ``miss`` (M,) int64 from :func:`mismatch`, or None (plain :func:`select`).
    The brute-force reference: one sort over every candidate.
    """
    if miss is None:
        return select(dist, ids, frames, k)
    order = np.lexsort((frames, ids, dist, miss))[:k]
    return dist[order], ids[order], frames[order]


def to_hits(dist: np.ndarray, ids: np.ndarray, frames: np.ndarray) -> tuple[Hit, ...]:
    """Ranked arrays ``(M,)`` as a tuple of :class:`Hit` with Python scalars."""
    return tuple(Hit(int(i), float(d), int(f)) for d, i, f in zip(dist, ids, frames))
