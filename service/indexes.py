"""The in-RAM search indexes of one database: one per descriptor variant.

:func:`build_indexes` reads every descriptor record of a
:class:`store.DatabaseReader` once and builds a :class:`VariantIndex` per
variant of the manifest (``kind/occupancy``). Index rows are ``0..N-1`` in id
order; ``row_ids`` maps them back to the database's entry ids, which may have
gaps (failed shapes).

The read is one pass in blocks of :data:`BLOCK` records: each record's arrays
are checked where they are (dtype, shape, byte length; a record that is not
of the common well-formed form goes through :func:`shapedb.wire.decode_array`,
which accepts it or names its fault) and their raw bytes kept; each block's
bytes are then joined and converted by one numpy call per array kind, so no
per-record array is made and the bytes held at once stay within a block (at a
million entries the float64 centroids of the records are several GB).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.index import MomentIndex, VoxelIndex
from service.index.validate import GENUS_UNKNOWN, GRID_MAX, GRID_MIN, genus_values
from shapedb.wire import decode_array
from store import DatabaseReader, layout
from store.errors import CorruptDatabaseError

#: Descriptor records per block of the read (their raw bytes are joined and converted per block; blocks of
#: a few hundred records keep the block's objects in the CPU caches: 1.3 to 1.7 times less CPU than 8192).
BLOCK = 256


@dataclass
class VariantIndex:
    """The index of one descriptor variant (``kind/occupancy``)."""

    variant: str
    kind: str
    occupancy: str
    index: object  # VoxelIndex | MomentIndex
    row_ids: np.ndarray  # (N,) int64: index row -> entry id
    genus: np.ndarray | None = None  # (N,) int32: index row -> the entry's genus (-1 unknown), or None

    @property
    def nbytes(self) -> int:
        return int(self.index.nbytes + self.row_ids.nbytes + (0 if self.genus is None else self.genus.nbytes))

    def genus_of(self, row: int) -> int | None:
        """The genus of the entry at index row ``row`` (its descriptor record's), None when unknown."""
        if self.genus is None:
            return None
        g = int(self.genus[row])
        return None if g < 0 else g


def _common_form(objs: list, dtype: str, length: int | None) -> list[bytes] | None:
    """The data bytes of typed-array maps all in the common form, or None if one is not.

    Common form: a dict of exactly dtype, shape and data, of ``dtype``, shape
    ``[length]`` (``length`` given) or ``[a, 3]`` (``length`` None) and data
    ``bytes`` of that size. One pass per test over the block, no call per map.
    """
    item = np.dtype(dtype).itemsize
    if not all(type(o) is dict and len(o) == 3 and o.get("dtype") == dtype for o in objs):
        return None
    shapes = [o.get("shape") for o in objs]
    datas = [o.get("data") for o in objs]
    if not all(type(d) is bytes for d in datas):
        return None
    if length is not None:
        want = [length]
        ok = all(sh == want for sh in shapes) and all(len(d) == length * item for d in datas)
    else:
        ok = (all(type(sh) is list and len(sh) == 2 and type(sh[0]) is int and type(sh[1]) is int and sh[1] == 3
                  for sh in shapes)
              and all(len(d) == 3 * item * sh[0] for d, sh in zip(datas, shapes)))
    return datas if ok else None


class _Rows:
    """An array filled block by block: preallocated, grown by doubling and trimmed at the end with
    ``ndarray.resize`` (a reallocation of its pages, not a list of block arrays to concatenate: the
    blocks of a million entries would be heap allocations that the process keeps after their release).

    ``capacity``: rows to start with; ``row``: the shape of one row; ``dtype``.
    """

    def __init__(self, capacity: int, row: tuple, dtype) -> None:
        self._buf = np.empty((max(int(capacity), 1), *row), dtype=dtype)
        self.size = 0

    def put(self, block: np.ndarray) -> None:
        """Append the rows of ``block`` (converted to the dtype)."""
        n = block.shape[0]
        if self.size + n > self._buf.shape[0]:
            self._buf.resize((max(2 * self._buf.shape[0], self.size + n), *self._buf.shape[1:]), refcheck=False)
        self._buf[self.size:self.size + n] = block
        self.size += n

    def result(self) -> np.ndarray:
        """The rows put, ``(size, *row)``; the object is spent."""
        buf, self._buf = self._buf, None
        buf.resize((self.size, *buf.shape[1:]), refcheck=False)
        return buf


class _Column:
    """The arrays of one variant, gathered block by block from the records.

    ``recs`` holds the variant's part of each record of the current block;
    ``flush`` converts the block into the variant's arrays: moments ``(n, 3)
    float64``; bits ``(n, B) uint8``; centroids ``(rows, 3) float32`` with
    the row count of each entry; genus ``(n,) int64``. ``n``: the entries
    expected (the arrays grow past it if there are more).
    """

    def __init__(self, variant: str, grid: int, n: int) -> None:
        self.variant = variant
        self.kind, _, self.occupancy = variant.partition("/")
        if self.kind not in ("moment", "voxel", "improved_voxel"):
            raise CorruptDatabaseError(f"unknown descriptor variant {variant!r}")
        self.grid = grid
        self.n = n
        self.n_bytes = (grid ** 3 + 7) // 8
        self.recs: list = []
        self._genus = _Rows(n, (), np.int64)
        if self.kind == "moment":
            self._main = _Rows(n, (3,), np.float64)
        else:
            self._main = _Rows(n, (self.n_bytes,), np.uint8)
        self._cents: _Rows | None = None
        self._row_counts = _Rows(n, (), np.int64) if self.kind == "improved_voxel" else None

    def _field(self, ids: list[int], name: str) -> list:
        """Field ``name`` of every record of the block (a record lacking it is named)."""
        try:
            return [r[name] for r in self.recs]
        except (KeyError, TypeError):
            for entry_id, r in zip(ids, self.recs):
                if not isinstance(r, dict) or name not in r:
                    raise CorruptDatabaseError(f"descriptors {entry_id}: variant {self.variant}: no {name}") from None
            raise

    def _data(self, ids: list[int], name: str, dtype: str, length: int | None) -> tuple[bytes, list[int] | None]:
        """The joined data bytes of field ``name`` over the block (and, for ``(a, 3)`` arrays, each ``a``)."""
        objs = self._field(ids, name)
        datas = _common_form(objs, dtype, length)
        if datas is not None:
            return b"".join(datas), None if length is not None else [o["shape"][0] for o in objs]
        what = f"{self.variant}.{name}"
        out, rows = [], []
        for entry_id, o in zip(ids, objs):  # the uncommon forms, one by one: decode_array's checks
            try:
                if length is not None:
                    out.append(decode_array(o, what, dtype, (length,)).tobytes())
                else:
                    arr = decode_array(o, what, dtype, (None, 3))
                    out.append(arr.tobytes())
                    rows.append(int(arr.shape[0]))
            except ValueError as exc:
                raise CorruptDatabaseError(f"descriptors {entry_id}: {exc}") from None
        return b"".join(out), None if length is not None else rows

    def flush(self, ids: list[int]) -> None:
        """Convert the block of records ``recs`` (of the entries ``ids``) and start a new one."""
        if not self.recs:
            return
        try:
            genus = [r.get("genus", GENUS_UNKNOWN) for r in self.recs]
        except AttributeError:
            bad = next(i for i, r in zip(ids, self.recs) if not isinstance(r, dict))
            raise CorruptDatabaseError(f"descriptors {bad}: variant {self.variant} is not a map") from None
        try:
            self._genus.put(genus_values(genus, self.variant))
        except ValueError as exc:
            raise CorruptDatabaseError(f"{exc}") from None
        if self.kind == "moment":
            raw, _ = self._data(ids, "moments", "<f8", 3)
            self._main.put(np.frombuffer(raw, dtype="<f8").reshape(-1, 3))
            self.recs = []
            return
        raw, _ = self._data(ids, "bits", "|u1", self.n_bytes)
        bits = np.frombuffer(raw, dtype=np.uint8).reshape(-1, self.n_bytes)
        self._main.put(bits)
        if self.kind == "improved_voxel":
            raw, rows = self._data(ids, "centroids", "<f8", None)
            occupied = np.bitwise_count(bits).sum(axis=1, dtype=np.int64)
            counts = np.asarray(rows, dtype=np.int64)
            bad = np.flatnonzero(occupied != counts)
            if bad.size:
                j = int(bad[0])
                raise CorruptDatabaseError(f"descriptors {ids[j]}: {self.variant}.centroids: {rows[j]} rows for "
                                           f"{int(occupied[j])} occupied cells")
            if self._cents is None:  # room for the first block's rows per entry, and 10 % more
                self._cents = _Rows(int(1.1 * counts.sum() * self.n / len(rows)) + 1, (3,), np.float32)
            self._cents.put(np.frombuffer(raw, dtype="<f8").reshape(-1, 3))
            self._row_counts.put(counts)
        self.recs = []

    def arrays(self) -> VariantArrays:
        """The variant's arrays, once every block is flushed; the column is spent."""
        g = self._genus.result()
        genus = None if np.all(g == GENUS_UNKNOWN) else g
        if self.kind == "moment":
            return VariantArrays(self.variant, self.grid, moments=self._main.result(), genus=genus)
        bits = self._main.result()
        if self.kind == "voxel":
            return VariantArrays(self.variant, self.grid, bits=bits, genus=genus)
        cents = self._cents.result() if self._cents is not None else np.zeros((0, 3), dtype=np.float32)
        counts = self._row_counts.result()
        offsets = np.zeros(counts.size + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        return VariantArrays(self.variant, self.grid, bits=bits, centroids=cents, offsets=offsets, genus=genus)


@dataclass
class VariantArrays:
    """The descriptors of one variant as arrays, rows in id order (what its index is built from).

    moments : (N, 3) float64 (moment kind); bits : (N, B) uint8 (voxel kinds);
    centroids : (T, 3) float32 and offsets : (N + 1,) int64 (improved kind: CSR
    rows of each entry, increasing cell order); genus : (N,) int64 or None.
    """

    variant: str
    grid: int
    moments: np.ndarray | None = None
    bits: np.ndarray | None = None
    centroids: np.ndarray | None = None
    offsets: np.ndarray | None = None
    genus: np.ndarray | None = None

    def build(self) -> MomentIndex | VoxelIndex:
        """The variant's index."""
        if self.moments is not None:
            return MomentIndex(self.moments, self.genus)
        return VoxelIndex(self.bits, self.grid, self.centroids, self.offsets, self.genus)


def read_arrays(reader: DatabaseReader) -> tuple[np.ndarray, dict[str, VariantArrays]]:
    """Read every descriptor record once: the entry ids ``(N,) int64`` and each variant's arrays.

    Raises
    ------
    CorruptDatabaseError
        When the manifest lists no variant or an unknown one, or its grid is not
        one, a record lacks a variant, or a variant's arrays are malformed
        (naming the entry or the variant).
    """
    m = reader.manifest
    grid = m.get("grid")
    variants = list(m.get("variants") or [])
    if not variants:
        raise CorruptDatabaseError(f"{reader.path}: the manifest lists no descriptor variant")
    if type(grid) is not int or not GRID_MIN <= grid <= GRID_MAX:
        raise CorruptDatabaseError(f"{reader.path}: the manifest's grid must be an integer in {GRID_MIN}..{GRID_MAX}, "
                                   f"got {grid!r}")
    n = reader.count(layout.DB_DESCRIPTORS)
    cols = [_Column(v, grid, n) for v in variants]
    ids = _Rows(n, (), np.int64)
    block: list[int] = []
    for entry_id, rec in reader.iter_descriptors():
        block.append(entry_id)
        for col in cols:
            try:
                col.recs.append(rec[col.variant])
            except (KeyError, TypeError):
                raise CorruptDatabaseError(f"descriptors {entry_id}: no variant {col.variant}") from None
        if len(block) == BLOCK:
            for col in cols:
                col.flush(block)
            ids.put(np.asarray(block, dtype=np.int64))
            block = []
    for col in cols:
        col.flush(block)
    ids.put(np.asarray(block, dtype=np.int64))
    out = {}
    for col in cols:
        try:
            out[col.variant] = col.arrays()
        except ValueError as exc:
            raise CorruptDatabaseError(f"{reader.path}: variant {col.variant}: {exc}") from None
    return ids.result(), out


def build_indexes(reader: DatabaseReader) -> dict[str, VariantIndex]:
    """Read every descriptor record once (:func:`read_arrays`) and build one index per variant.

    Each variant's arrays are released once its index is built. Each :class:`VariantIndex`
    keeps the entries' genus by row (for the adaptation's topology guard), one array shared by
    the variants that agree.

    Raises
    ------
    CorruptDatabaseError
        As :func:`read_arrays`, and when a variant's arrays do not make an
        index (e.g. a centroid count that is not the popcount of its bits).
    """
    row_ids, arrays = read_arrays(reader)
    out = {}
    for v in list(arrays):
        kind, _, occ = v.partition("/")
        arr = arrays.pop(v)
        try:
            index = arr.build()
        except ValueError as exc:
            raise CorruptDatabaseError(f"{reader.path}: variant {v}: {exc}") from None
        genus = None if arr.genus is None else arr.genus.astype(np.int32)  # GENUS_MAX is 2^31 - 1
        del arr
        shared = next((x.genus for x in out.values() if x.genus is not None and np.array_equal(x.genus, genus)), None)
        genus = genus if shared is None else shared  # one surface, one genus: the variants share the array
        out[v] = VariantIndex(v, kind, occ, index, row_ids, genus)
    return out
