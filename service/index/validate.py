"""Input validation at the index's API boundary.

Every check raises :class:`~service.index.errors.IndexBuildError` (database
arrays) or :class:`~service.index.errors.IndexQueryError` (queries) with a
message naming the expected shape and dtype and what was received.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from numbers import Integral

import numpy as np

from shapedb.geometry.tolerances import GENUS_MAX
from store.columns import GENUS_UNKNOWN, genus_values

from . import bitops
from .errors import IndexBuildError, IndexQueryError

#: Allowed grid sides (docs/descriptors.md, section 4 "Grid").
GRID_MIN = 4
GRID_MAX = 32
#: A query carries at most this many admissible frames (docs section 3).
MAX_QUERY_FRAMES = 16
#: Centroids are cell-local in [0, 1]^3; values this far outside are accepted
#: as rounding of a boundary point, further ones are rejected.
CENTROID_RANGE_TOL = 1e-6
#: Query modes of :meth:`VoxelIndex.search`.
MODES = ("exact", "paper")
#: Float dtypes accepted for query centroids and moments.
_QUERY_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))
_U8, _F32, _F64 = np.dtype(np.uint8), np.dtype(np.float32), np.dtype(np.float64)


def _describe(x) -> str:
    if isinstance(x, np.ndarray):
        return f"{x.shape} {x.dtype}"
    return type(x).__name__


def _is_int(x) -> bool:
    if type(x) is int:  # the common case, without the ABC check
        return True
    return isinstance(x, Integral) and not isinstance(x, (bool, np.bool_))


def check_grid(grid, error: type[ValueError] = IndexBuildError) -> int:
    """Validate a grid side; return it as ``int``."""
    if not _is_int(grid) or not GRID_MIN <= int(grid) <= GRID_MAX:
        raise error(f"grid must be an integer in {GRID_MIN}..{GRID_MAX}, got {grid!r}")
    return int(grid)


def check_k(k) -> int:
    """Validate the number of neighbours requested."""
    if not _is_int(k) or int(k) < 1:
        raise IndexQueryError(f"k must be an integer >= 1, got {k!r}")
    return int(k)


def check_mode(mode) -> str:
    """Validate a search mode (one of :data:`MODES`)."""
    if mode not in MODES:
        raise IndexQueryError(f"mode must be one of {MODES}, got {mode!r}")
    return mode


def check_radius(radius) -> int:
    """Validate the paper mode's empty-cell radius ``r >= 0``."""
    if not _is_int(radius) or int(radius) < 0:
        raise IndexQueryError(f"radius must be an integer >= 0, got {radius!r}")
    return int(radius)


def _padding_mask(grid: int) -> int:
    """Bits of the last byte that lie past cell ``n^3 - 1`` (0 if none)."""
    used = bitops.n_cells(grid) % 8
    return 0 if used == 0 else (0xFF << used) & 0xFF


def check_db_bits(bits, grid: int) -> np.ndarray:
    """Validate database occupancy ``bits (N, B) uint8``, ``B = ceil(n^3/8)``."""
    nb = bitops.n_bytes(grid)
    if not isinstance(bits, np.ndarray) or bits.dtype != np.uint8 or bits.ndim != 2 or bits.shape[1] != nb:
        raise IndexBuildError(f"bits must be (N, {nb}) uint8 for grid {grid}, got {_describe(bits)}")
    pad = _padding_mask(grid)
    if pad and bits.shape[0] and np.any(bits[:, -1] & pad):
        row = int(np.flatnonzero(bits[:, -1] & pad)[0])
        raise IndexBuildError(f"bits row {row} sets padding bits past cell {bitops.n_cells(grid) - 1}")
    return np.ascontiguousarray(bits)


def _check_centroid_values(c: np.ndarray, what: str, error: type[ValueError]) -> None:
    if c.size == 0:
        return
    if not np.all(np.isfinite(c)):
        raise error(f"{what} must be finite")
    lo, hi = float(c.min()), float(c.max())
    if lo < -CENTROID_RANGE_TOL or hi > 1.0 + CENTROID_RANGE_TOL:
        raise error(f"{what} must be cell-local in [0, 1], got values in [{lo}, {hi}]")


def check_db_centroids(centroids, offsets, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate improved-voxel CSR data against the entries' cell counts.

    Parameters
    ----------
    centroids : (T, 3) float32
        ``T = counts.sum()``.
    offsets : (N + 1,) integer
        Entry ``j`` owns rows ``offsets[j]:offsets[j + 1]``.
    counts : (N,) int64
        Popcount of each entry's bits.

    Returns
    -------
    centroids : (T, 3) float32, offsets : (N + 1,) int64
    """
    n = counts.shape[0]
    total = int(counts.sum())
    if not isinstance(centroids, np.ndarray) or centroids.dtype != np.float32 or centroids.shape != (total, 3):
        raise IndexBuildError(
            f"centroids must be ({total}, 3) float32 (one row per occupied cell), got {_describe(centroids)}"
        )
    if (
        not isinstance(offsets, np.ndarray)
        or offsets.dtype.kind not in "iu"
        or offsets.shape != (n + 1,)
    ):
        raise IndexBuildError(f"offsets must be ({n + 1},) int64, got {_describe(offsets)}")
    offsets = offsets.astype(np.int64)
    if offsets[0] != 0 or not np.array_equal(np.diff(offsets), counts):
        bad = np.flatnonzero(np.diff(offsets) != counts)
        where = f"entry {int(bad[0])}" if bad.size else "offsets[0]"
        raise IndexBuildError(
            f"offsets must start at 0 and step by each entry's popcount; mismatch at {where}"
        )
    _check_centroid_values(centroids, "centroids", IndexBuildError)
    return np.ascontiguousarray(centroids), offsets


@dataclass(frozen=True)
class QueryFrame:
    """One validated query frame.

    Attributes
    ----------
    words : (W,) uint64
        Packed occupancy.
    count : int
        Occupied cells ``a``.
    cells : (a,) int64
        Occupied cell indices, increasing.
    centroids : (a, 3) float64 or None
        Improved kind only.
    """

    words: np.ndarray
    count: int
    cells: np.ndarray
    centroids: np.ndarray | None


def _frame_pairs(frames) -> list[tuple]:
    """``(bits, centroids)`` of each frame, checked for structure only."""
    if type(frames) not in (list, tuple) and (isinstance(frames, np.ndarray) or not isinstance(frames, Sequence)):
        raise IndexQueryError(
            f"query_frames must be a list of (bits, centroids) pairs, got {type(frames).__name__}"
        )
    if not 1 <= len(frames) <= MAX_QUERY_FRAMES:
        raise IndexQueryError(f"a query must carry 1..{MAX_QUERY_FRAMES} frames, got {len(frames)}")
    out = []
    for f, frame in enumerate(frames):
        t = type(frame)
        if t is np.ndarray:
            out.append((frame, None))
        elif (t is tuple or t is list) and len(frame) == 2:
            out.append((frame[0], frame[1]))
        elif isinstance(frame, np.ndarray):
            out.append((frame, None))
        elif isinstance(frame, Sequence) and len(frame) == 2:
            out.append((frame[0], frame[1]))
        else:
            raise IndexQueryError(f"frame {f} must be a (bits, centroids) pair, got {type(frame).__name__}")
    return out


@dataclass(frozen=True)
class PreparedQuery:
    """A validated query, all frames stacked.

    Attributes
    ----------
    words : (F, W) uint64
        Packed occupancy of each frame.
    counts : (F,) int64
        Occupied cells ``a`` of each frame.
    flags : (F, n^3) bool
        Occupied cells of each frame.
    centroids : list of (a_f, 3) float arrays, or None
        Improved kind only: each frame's centroids as given (float32 or
        float64), in increasing cell order.
    """

    words: np.ndarray
    counts: np.ndarray
    flags: np.ndarray
    centroids: list | None


def _is_array(x, dtype: np.dtype) -> bool:
    """``x`` is an ndarray of ``dtype`` (identity first: builtin dtypes are singletons)."""
    return (type(x) is np.ndarray or isinstance(x, np.ndarray)) and (x.dtype is dtype or x.dtype == dtype)


def prepare_query(frames, grid: int, improved: bool, trusted: bool = False) -> PreparedQuery:
    """Validate a query's frames and stack them (see :func:`check_query_frames`).

    ``trusted=True`` skips the value scans (padding bits, finite and
    cell-local centroids) for frames already validated upstream, e.g. by
    :func:`shapedb.wire.descriptor_from_wire`; the structure (types, dtypes,
    shapes, frame count) is still checked, with the same errors.
    """
    pairs = _frame_pairs(frames)
    nb = bitops.n_bytes(grid)
    cells_total = bitops.n_cells(grid)
    shape = (nb,)
    for f, (bits, cents) in enumerate(pairs):
        if not _is_array(bits, _U8) or bits.shape != shape:
            raise IndexQueryError(f"frame {f}: bits must be ({nb},) uint8 for grid {grid}, got {_describe(bits)}")
        if cents is not None and not improved:
            raise IndexQueryError(f"frame {f}: a voxel index takes no centroids (pass None)")
    n = len(pairs)
    stack = np.concatenate([b for b, _ in pairs]).reshape(n, nb) if n > 1 else pairs[0][0][None, :]
    pad = _padding_mask(grid)
    if pad and not trusted and np.any(stack[:, -1] & pad):
        f = int(np.flatnonzero(stack[:, -1] & pad)[0])
        raise IndexQueryError(f"frame {f}: bits set padding bits past cell {cells_total - 1}")
    flags = np.unpackbits(stack, axis=1, count=cells_total, bitorder="little").view(bool)
    counts = np.count_nonzero(flags, axis=1).astype(np.int64)
    cents_out = None
    if improved:
        cents_out = []
        for f, a in enumerate(counts.tolist()):
            cents = pairs[f][1]
            if (
                not (_is_array(cents, _F64) or _is_array(cents, _F32))
                or cents.shape != (a, 3)
            ):
                raise IndexQueryError(
                    f"frame {f}: centroids must be ({a}, 3) float64 (one row per occupied cell), "
                    f"got {_describe(cents)}"
                )
            cents_out.append(cents)
        if not trusted:
            _check_query_centroids(cents_out)
    return PreparedQuery(bitops.pack_words(stack), counts, flags, cents_out)


def check_query_structure(frames, grid: int, improved: bool, trusted: bool = False) -> tuple[list, list | None]:
    """A query's per-frame arrays for the compiled scan, checked for structure.

    Checks types, dtypes and shapes (the same errors as :func:`prepare_query`)
    and, unless ``trusted``, that centroid values are finite and cell-local.
    The compiled scan checks the rest: padding bits, and that each frame has
    one centroid row per occupied cell.

    Returns
    -------
    bits : list of (B,) uint8, C-contiguous
    centroids : list of (a_f, 3) float64 or float32, C-contiguous; None for the voxel kind
    """
    pairs = _frame_pairs(frames)
    nb = bitops.n_bytes(grid)
    shape = (nb,)
    bits: list = []
    cents: list | None = [] if improved else None
    for f, (b, c) in enumerate(pairs):
        if not _is_array(b, _U8) or b.shape != shape:
            raise IndexQueryError(f"frame {f}: bits must be ({nb},) uint8 for grid {grid}, got {_describe(b)}")
        bits.append(b if b.flags.c_contiguous else np.ascontiguousarray(b))
        if cents is None:
            if c is not None:
                raise IndexQueryError(f"frame {f}: a voxel index takes no centroids (pass None)")
            continue
        if not (_is_array(c, _F64) or _is_array(c, _F32)) or c.ndim != 2 or c.shape[1] != 3:
            a = int(np.bitwise_count(b).sum())
            raise IndexQueryError(f"frame {f}: centroids must be ({a}, 3) float64 (one row per occupied cell), "
                                  f"got {_describe(c)}")
        cents.append(c if c.flags.c_contiguous else np.ascontiguousarray(c))
    if cents and not trusted:
        _check_query_centroids(cents)
    return bits, cents


def _check_query_centroids(cents: list[np.ndarray]) -> None:
    """One finite / range scan over all frames; on failure, name the first bad frame."""
    allc = np.concatenate(cents) if len(cents) > 1 else cents[0]
    if allc.size == 0:
        return
    lo, hi = allc.min(), allc.max()  # NaN propagates
    if np.isfinite(lo) and np.isfinite(hi) and lo >= -CENTROID_RANGE_TOL and hi <= 1.0 + CENTROID_RANGE_TOL:
        return
    for f, c in enumerate(cents):
        _check_centroid_values(c.astype(np.float64), f"frame {f}: centroids", IndexQueryError)
    raise IndexQueryError("query centroids must be finite and cell-local in [0, 1]")  # not reached


def check_query_frames(frames, grid: int, improved: bool) -> list[QueryFrame]:
    """Validate a query's frames.

    Parameters
    ----------
    frames : sequence of (bits, centroids) pairs, or of bare ``bits`` arrays
        ``bits (B,) uint8``; ``centroids (a, 3)`` float32/float64 with ``a`` the
        popcount of ``bits`` for the improved kind, ``None`` for the voxel kind.
    grid : int
    improved : bool

    Returns
    -------
    list of QueryFrame
    """
    q = prepare_query(frames, grid, improved)
    out = []
    for f in range(q.counts.size):
        cents = None if q.centroids is None else q.centroids[f].astype(np.float64)
        out.append(QueryFrame(q.words[f], int(q.counts[f]), np.flatnonzero(q.flags[f]), cents))
    return out


def check_db_moments(triples) -> np.ndarray:
    """Validate database moment descriptors ``(N, 3) float64``, finite, rows ascending."""
    if not isinstance(triples, np.ndarray) or triples.dtype != np.float64 or triples.ndim != 2 or triples.shape[1] != 3:
        raise IndexBuildError(f"moments must be (N, 3) float64, got {_describe(triples)}")
    if not np.all(np.isfinite(triples)):
        raise IndexBuildError("moments must be finite")
    unsorted = np.flatnonzero(np.any(np.diff(triples, axis=1) < 0, axis=1))
    if unsorted.size:
        raise IndexBuildError(f"moments must be sorted ascending per row; row {int(unsorted[0])} is not")
    return np.ascontiguousarray(triples)


def check_query_moments(query) -> np.ndarray:
    """Validate a moment query: ``(3,)`` or ``(F, 3)`` float, finite, rows ascending.

    Returns
    -------
    (F, 3) float64
    """
    if (
        not isinstance(query, np.ndarray)
        or query.dtype not in _QUERY_FLOATS
        or query.ndim not in (1, 2)
        or query.shape[-1] != 3
    ):
        raise IndexQueryError(f"a moment query must be (3,) or (F, 3) float64, got {_describe(query)}")
    q = query.reshape(-1, 3).astype(np.float64)
    if q.shape[0] == 1:  # the common case, checked on three Python floats
        a, b, c = q[0].tolist()
        if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
            raise IndexQueryError("moment query must be finite")
        if not a <= b <= c:
            raise IndexQueryError("moment query must be sorted ascending")
        return q
    if not 1 <= q.shape[0] <= MAX_QUERY_FRAMES:
        raise IndexQueryError(f"a query must carry 1..{MAX_QUERY_FRAMES} frames, got {q.shape[0]}")
    if not np.all(np.isfinite(q)):
        raise IndexQueryError("moment query must be finite")
    if np.any(np.diff(q, axis=1) < 0):
        raise IndexQueryError("moment query must be sorted ascending")
    return q




def check_db_genus(genus, n: int) -> np.ndarray | None:
    """Validate the entries' genus: None (all unknown) or ``(N,)`` integers in ``[-1, 2^31 - 1]`` -> int32."""
    if genus is None:
        return None
    if not isinstance(genus, np.ndarray) or genus.dtype.kind not in "iu" or genus.shape != (n,):
        raise IndexBuildError(f"genus must be ({n},) integers (-1 unknown), got {_describe(genus)}")
    if n and (genus.min() < GENUS_UNKNOWN or genus.max() > GENUS_MAX):
        raise IndexBuildError(f"genus must lie in [-1, {GENUS_MAX}], got [{int(genus.min())}, {int(genus.max())}]")
    return np.ascontiguousarray(genus, dtype=np.int32)


def check_query_genus(genus) -> int:
    """A query's genus: None (unknown) or an integer in ``[0, 2^31 - 1]`` -> int (-1 for unknown)."""
    if genus is None:
        return GENUS_UNKNOWN
    if not _is_int(genus) or not 0 <= genus <= GENUS_MAX:
        raise IndexQueryError(f"genus must be None or an integer in [0, {GENUS_MAX}], got {genus!r}")
    return int(genus)


def record_genus(recs: list, variant: str) -> np.ndarray | None:
    """The entries' genus ``(N,) int64`` from their descriptor records of one variant.

    -1 where a record has none (a database built before records carried the
    genus: no filtering for those entries); None when no record has one.
    """
    return genus_array([r.get("genus", GENUS_UNKNOWN) if isinstance(r, dict) else GENUS_UNKNOWN for r in recs],
                       variant)


def genus_array(values: list, variant: str) -> np.ndarray | None:
    """:func:`genus_values`, or None when every one is unknown (see :func:`record_genus`)."""
    arr = genus_values(values, variant, IndexBuildError)
    return None if np.all(arr == GENUS_UNKNOWN) else arr


