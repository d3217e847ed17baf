"""Bit-packing helpers for occupancy descriptors.

The protocol packs the occupancy of cell ``i`` as bit ``i % 8`` of byte
``i // 8`` (``numpy.packbits(..., bitorder="little")``). Reading those bytes as
little-endian 64-bit words puts cell ``i`` at bit ``i % 64`` of word
``i // 64``, so popcounts of AND / XOR over words are popcounts over cells.
The trailing bytes of the last word are zero-padded, which adds no bits.

Two word layouts are used:

- row-major ``(N, W)``: one row of words per descriptor (what :func:`pack_words`
  returns);
- word-major ``(W, N)``: one row per word position, a column per descriptor.
  The index stores this layout because a popcount reduced over axis 0 is an
  element-wise add of contiguous rows, which numpy vectorizes well.

All functions are pure; none validates its input beyond what numpy does (the
callers validate at the API boundary, see :mod:`service.index.validate`).
"""

from __future__ import annotations

import numpy as np

#: Bytes in one packed word.
WORD_BYTES = 8
#: Dtype of a packed word: little-endian so the cell order does not depend on
#: the host's byte order.
WORD_DTYPE = np.dtype("<u8")
#: Dtype of per-descriptor cell counts (``n^3 <= 32768`` fits easily).
COUNT_DTYPE = np.dtype(np.int64)
#: Accumulator of per-word popcounts; 32^3 = 32768 <= 65535.
_POPCOUNT_ACC = np.dtype(np.uint16)


def n_cells(grid: int) -> int:
    """Number of cells ``n^3`` of a grid of side ``grid``."""
    return grid * grid * grid


def n_bytes(grid: int) -> int:
    """Packed byte length ``ceil(n^3 / 8)`` of one descriptor."""
    return (n_cells(grid) + 7) // 8


def n_words(byte_length: int) -> int:
    """Number of 64-bit words ``ceil(byte_length / 8)`` holding ``byte_length`` bytes."""
    return (byte_length + WORD_BYTES - 1) // WORD_BYTES


def pack_words(bits: np.ndarray) -> np.ndarray:
    """Reinterpret packed bytes as little-endian 64-bit words, zero-padded.

    Parameters
    ----------
    bits : (N, B) or (B,) uint8
        Packed occupancy bytes.

    Returns
    -------
    words : (N, W) or (W,) uint64
        ``W = ceil(B / 8)``; bytes past ``B`` in the last word are zero.
    """
    bits = np.asarray(bits, dtype=np.uint8)
    one = bits.ndim == 1
    rows = bits.reshape(1, -1) if one else bits
    n, b = rows.shape
    w = n_words(b)
    padded = np.zeros((n, w * WORD_BYTES), dtype=np.uint8)
    padded[:, :b] = rows
    words = padded.view(WORD_DTYPE).astype(np.uint64, copy=False)
    return words[0] if one else words


def popcount(words: np.ndarray) -> np.ndarray:
    """Number of set bits of each row-major descriptor.

    Parameters
    ----------
    words : (N, W) or (W,) uint64

    Returns
    -------
    counts : (N,) int64, or a 0-d int64 for a single descriptor.
    """
    return np.bitwise_count(words).sum(axis=-1, dtype=COUNT_DTYPE)


def and_count(words: np.ndarray, query: np.ndarray) -> np.ndarray:
    """``|A and Q|`` for each row-major descriptor ``A`` and one query ``Q``.

    Parameters
    ----------
    words : (N, W) uint64
    query : (W,) uint64

    Returns
    -------
    counts : (N,) int64
    """
    return popcount(np.bitwise_and(words, query))


def xor_count(words: np.ndarray, query: np.ndarray) -> np.ndarray:
    """``|A xor Q|`` for each row-major descriptor ``A`` and one query ``Q``.

    Parameters
    ----------
    words : (N, W) uint64
    query : (W,) uint64

    Returns
    -------
    counts : (N,) int64
    """
    return popcount(np.bitwise_xor(words, query))


def and_count_wordmajor(words_t: np.ndarray, query: np.ndarray) -> np.ndarray:
    """``|A and Q|`` for each column of a word-major block.

    Parameters
    ----------
    words_t : (W, M) uint64
        Word-major block (may be a column slice of a larger array).
    query : (W,) uint64

    Returns
    -------
    counts : (M,) int64
    """
    masked = np.bitwise_and(words_t, query[:, None])
    counts = np.bitwise_count(masked)
    return np.add.reduce(counts, axis=0, dtype=_POPCOUNT_ACC).astype(COUNT_DTYPE)


def to_wordmajor(words: np.ndarray) -> np.ndarray:
    """Transpose row-major words ``(N, W)`` into a C-contiguous ``(W, N)`` block."""
    return np.ascontiguousarray(words.T)


def unpack_cells(bits: np.ndarray, cells: int) -> np.ndarray:
    """Indices of the occupied cells of one descriptor, increasing.

    Parameters
    ----------
    bits : (B,) uint8
        Packed occupancy bytes.
    cells : int
        ``n^3``; bits at or past this index are ignored.

    Returns
    -------
    idx : (a,) int64
    """
    flags = np.unpackbits(np.asarray(bits, dtype=np.uint8), bitorder="little")
    return np.flatnonzero(flags[:cells])


def unpack_cells_rows(bits: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Occupied cells of many descriptors, in (row, cell) increasing order.

    Parameters
    ----------
    bits : (N, B) uint8
    cells : int
        ``n^3``.

    Returns
    -------
    rows : (T,) int64
        Row of each occupied cell, non-decreasing.
    idx : (T,) int64
        Cell index, increasing within each row. ``T`` is the total popcount.
    """
    flags = np.unpackbits(np.asarray(bits, dtype=np.uint8), axis=1, bitorder="little")
    rows, idx = np.nonzero(flags[:, :cells])
    return rows.astype(np.int64, copy=False), idx.astype(np.int64, copy=False)
