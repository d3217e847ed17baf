"""The descriptors in column form: one array per variant and field, rows in id order.

What the service's search indexes are built from (docs/database.md,
"Columns"). Two ways lead to the same arrays:

* :func:`arrays_from_records`: one pass over the descriptor records in blocks
  of :data:`BLOCK`. Each record's arrays are checked where they are (dtype,
  shape, byte length; a record that is not of the common well-formed form
  goes through :func:`shapedb.wire.decode_array`, which accepts it or names
  its fault) and their raw bytes kept; each block's bytes are then joined and
  converted by one numpy call per array kind, so no per-record array is made
  and the bytes held at once stay within a block (at a million entries the
  float64 centroids of the records are several GB). About 60 s at a million
  entries, most of it Python work per record.
* :func:`stored_arrays`: the ``columns`` sub-database that
  :meth:`store.DatabaseWriter.finish` writes beside the records: every array's
  raw bytes in chunks of at most :data:`CHUNK_BYTES`, each with its CRC32, and
  a header that names the content checksum they were derived from. Reading
  them is a copy and a CRC per chunk.

:func:`read_arrays` takes the stored columns when they are present, sound and
of the manifest's content checksum, else the records (saying why).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np

from shapedb.geometry.tolerances import GENUS_MAX, GRID_MAX, GRID_MIN
from shapedb.wire import decode_array
from store import layout
from store.errors import CorruptDatabaseError

#: Descriptor records per block of the read (their raw bytes are joined and converted per block; blocks of
#: a few hundred records keep the block's objects in the CPU caches: 1.3 to 1.7 times less CPU than 8192).
BLOCK = 256

#: Largest value of the ``columns`` sub-database (bytes): an array is stored in chunks of this size.
CHUNK_BYTES = 64 * 1024 * 1024

#: Key of the ``columns`` header record.
COLUMNS_HEADER = b"header"

#: Version of the ``columns`` layout (header, chunk keys, fields).
COLUMNS_VERSION = 1

#: Genus of an entry or query whose topology is unknown (a descriptor record without ``genus``).
GENUS_UNKNOWN = -1

#: The arrays of a variant's columns: field -> dtype, by descriptor kind.
FIELDS = {
    "moment": {"moments": "<f8", "genus": "<i8"},
    "voxel": {"bits": "|u1", "genus": "<i8"},
    "improved_voxel": {"bits": "|u1", "centroids": "<f4", "offsets": "<i8", "genus": "<i8"},
}


def genus_values(values: list, variant: str, error: type[ValueError] = ValueError) -> np.ndarray:
    """The ``genus`` values of records of one variant (-1 where a record has none), checked: ``(N,) int64``.

    Raises
    ------
    ``error`` (a ValueError)
        On a value that is not an integer in ``[-1, GENUS_MAX]``, naming it.
    """
    if all(type(g) is int for g in values):  # the common case: one vectorized range check
        try:
            arr = np.asarray(values, dtype=np.int64).reshape(-1)
        except OverflowError:  # beyond int64: the loop below names it
            arr = None
        if arr is not None and (not arr.size or (arr.min() >= GENUS_UNKNOWN and arr.max() <= GENUS_MAX)):
            return arr
    for g in values:
        if type(g) is not int or not GENUS_UNKNOWN <= g <= GENUS_MAX:
            raise error(f"{variant}.genus must be an integer in [0, {GENUS_MAX}], got {g!r}")
    return np.asarray(values, dtype=np.int64).reshape(-1)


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
        self.kind, _, self.occupancy = variant.partition("/")  # a kind of FIELDS (_check_manifest)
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
        self._genus.put(genus_values(genus, self.variant, CorruptDatabaseError))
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


def _check_manifest(path: str, manifest: dict) -> tuple[int, list[str]]:
    """The manifest's grid and descriptor variants, checked (CorruptDatabaseError naming ``path``)."""
    grid = manifest.get("grid")
    variants = list(manifest.get("variants") or [])
    if not variants:
        raise CorruptDatabaseError(f"{path}: the manifest lists no descriptor variant")
    if type(grid) is not int or not GRID_MIN <= grid <= GRID_MAX:
        raise CorruptDatabaseError(f"{path}: the manifest's grid must be an integer in {GRID_MIN}..{GRID_MAX}, "
                                   f"got {grid!r}")
    for v in variants:
        if not isinstance(v, str) or v.partition("/")[0] not in FIELDS:
            raise CorruptDatabaseError(f"unknown descriptor variant {v!r}")
    return grid, variants


def arrays_from_records(path: str, manifest: dict, n: int, records) -> tuple[np.ndarray, dict[str, VariantArrays]]:
    """The entry ids ``(N,) int64`` and each variant's arrays, from the descriptor records.

    Parameters
    ----------
    path : str, the database (for messages)
    manifest : dict, its manifest (grid, variants)
    n : int, the records expected (the arrays grow past it if there are more)
    records : iterable of ``(entry_id, record dict)`` in id order

    Raises
    ------
    CorruptDatabaseError
        When the manifest lists no variant or an unknown one, or its grid is not
        one, a record lacks a variant, or a variant's arrays are malformed
        (naming the entry or the variant).
    """
    grid, variants = _check_manifest(path, manifest)
    cols = [_Column(v, grid, n) for v in variants]
    ids = _Rows(n, (), np.int64)
    block: list[int] = []
    for entry_id, rec in records:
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
            raise CorruptDatabaseError(f"{path}: variant {col.variant}: {exc}") from None
    return ids.result(), out


# ------------------------------------------------------------------ stored columns

def _chunk_key(name: str, i: int) -> bytes:
    return f"{name}#{i:06d}".encode()


def _named(ids: np.ndarray, arrays: dict[str, VariantArrays]) -> list[tuple[str, str, np.ndarray]]:
    """``(name, dtype, array)`` of every stored array: ``ids``, then ``<variant>/<field>`` in FIELDS order."""
    out = [("ids", "<i8", ids)]
    for v, arr in arrays.items():
        for name, dtype in FIELDS[v.partition("/")[0]].items():
            a = getattr(arr, name)
            if a is not None:
                out.append((f"{v}/{name}", dtype, a))
    return out


def column_records(ids: np.ndarray, arrays: dict[str, VariantArrays], grid: int, of: str):
    """Yield the ``(key, value)`` records of the ``columns`` sub-database for these arrays, the
    header last (one chunk at a time: at a million entries the arrays hold about 3.5 GB).

    ``of``: the content checksum (``sha256:<hex>``) of the records they were derived from; a
    reader takes the columns only when the manifest's checksum is the same.
    """
    header = {"version": COLUMNS_VERSION, "of": of, "entries": int(ids.size), "grid": int(grid),
              "variants": list(arrays), "chunk_bytes": CHUNK_BYTES, "arrays": []}
    for name, dtype, a in _named(ids, arrays):
        raw = memoryview(np.ascontiguousarray(a, dtype=np.dtype(dtype))).cast("B")
        crcs = []
        for i, start in enumerate(range(0, max(len(raw), 1), CHUNK_BYTES)):
            chunk = raw[start:start + CHUNK_BYTES]
            crcs.append(zlib.crc32(chunk))
            yield _chunk_key(name, i), chunk
        header["arrays"].append({"name": name, "dtype": dtype, "shape": list(a.shape), "crc32": crcs})
    yield COLUMNS_HEADER, layout.pack(header)


def decode_header(raw) -> dict | None:
    """The ``columns`` header record (bytes or a buffer) as a map, or None when absent or garbled."""
    try:
        header = None if raw is None else layout.unpack(raw)
    except layout.DECODE_ERRORS:
        return None
    return header if isinstance(header, dict) else None


def is_current(header: dict | None, manifest: dict) -> bool:
    """Whether a header describes columns of this layout derived from the complete manifest's content."""
    return (header is not None and header.get("version") == COLUMNS_VERSION and bool(manifest.get("complete"))
            and header.get("of") == manifest.get("checksum"))


class ColumnsUnusable(Exception):
    """Why the stored columns are not taken (:func:`stored_arrays`)."""


class ColumnsAbsent(ColumnsUnusable):
    """The database has no stored columns (built before they existed, or not finished)."""


class ColumnsStale(ColumnsUnusable):
    """The stored columns are sound but not of this content or layout (derived from other records,
    or of another columns version): they are not read, and nothing is wrong with the database."""


_DTYPES = {"<i8", "<f8", "<f4", "|u1"}
"""The dtypes a stored array may have (FIELDS' and the ids')."""


def _read_array(get, spec: dict, chunk: int) -> tuple[str, np.ndarray]:
    """One array of the header's ``spec``: its chunks checked (count, size, CRC32) and copied out."""
    try:
        name, dtype, shape, crcs = spec["name"], spec["dtype"], tuple(spec["shape"]), list(spec["crc32"])
        if dtype not in _DTYPES or not all(type(d) is int and d >= 0 for d in shape):
            raise ValueError(dtype, shape)
        dt = np.dtype(dtype)
        nbytes = math.prod(shape) * dt.itemsize
    except (KeyError, TypeError, ValueError):
        raise ColumnsUnusable("a malformed array entry in the header") from None
    if len(crcs) != max(1, -(-nbytes // chunk)):  # before the allocation: the header's CRCs bound its size
        raise ColumnsUnusable(f"{name}: {len(crcs)} chunks for {nbytes} bytes")
    out = np.empty(shape, dtype=dt.newbyteorder("="))
    flat = memoryview(out).cast("B") if out.size else memoryview(bytearray(0))
    for i, crc in enumerate(crcs):
        view = get(_chunk_key(name, i))
        start = i * chunk
        want = min(chunk, nbytes - start) if nbytes else 0
        if view is None or len(view) != want:
            raise ColumnsUnusable(f"{name}: chunk {i} is missing or of another size")
        if zlib.crc32(view) != crc:
            raise ColumnsUnusable(f"{name}: chunk {i} does not match its crc32")
        flat[start:start + want] = view
    return name, out


def stored_arrays(path: str, manifest: dict, get) -> tuple[np.ndarray, dict[str, VariantArrays]]:
    """The arrays of the stored columns (as :func:`arrays_from_records` gives them).

    Parameters
    ----------
    path : str, the database (for messages); manifest : dict, its manifest
    get : ``key (bytes) -> memoryview | None``, a lookup in the ``columns`` sub-database

    Raises
    ------
    ColumnsUnusable
        Naming why: no header, another content checksum, version, grid or variants, a chunk
        missing or not matching its CRC32, or arrays that do not fit together.
    """
    grid, variants = _check_manifest(path, manifest)
    raw = get(COLUMNS_HEADER)
    if raw is None:
        raise ColumnsAbsent("the database has no stored columns")
    header = decode_header(raw)
    if header is None:
        raise ColumnsUnusable("the header does not decode to a map")
    if header.get("version") != COLUMNS_VERSION:
        raise ColumnsStale(f"they are of columns version {header.get('version')!r}, this reader reads "
                           f"{COLUMNS_VERSION}")
    if header.get("of") != manifest.get("checksum") or not manifest.get("complete"):
        raise ColumnsStale("they were derived from other content (the manifest's checksum differs)")
    if header.get("grid") != grid or header.get("variants") != variants:
        raise ColumnsUnusable("another grid or other variants than the manifest's")
    chunk = header.get("chunk_bytes")
    if type(chunk) is not int or chunk < 1:
        raise ColumnsUnusable("a header without a valid chunk size")
    got = dict(_read_array(get, spec, chunk) for spec in header.get("arrays") or [])
    ids = got.get("ids")
    if ids is None or ids.ndim != 1 or ids.size != header.get("entries"):
        raise ColumnsUnusable("no entry ids of the header's count")
    n = ids.size
    out = {}
    for v in variants:
        kind = v.partition("/")[0]
        parts = {name: got.get(f"{v}/{name}") for name in FIELDS[kind]}
        arr = VariantArrays(v, grid, **parts)
        if kind == "moment":
            ok = arr.moments is not None and arr.moments.shape == (n, 3)
        else:
            ok = arr.bits is not None and arr.bits.shape == (n, (grid ** 3 + 7) // 8)
        if kind == "improved_voxel":
            off, cents = arr.offsets, arr.centroids
            ok = (ok and off is not None and cents is not None and off.shape == (n + 1,) and off[0] == 0
                  and off[-1] == len(cents) and cents.ndim == 2 and cents.shape[1] == 3
                  and np.array_equal(np.diff(off), np.bitwise_count(arr.bits).sum(axis=1, dtype=np.int64)))
        if arr.genus is not None:
            ok = ok and arr.genus.shape == (n,)
        if not ok:
            raise ColumnsUnusable(f"the arrays of {v} do not fit together")
        out[v] = arr
    return ids, out


@dataclass(frozen=True)
class ColumnsRead:
    """Where :func:`read_arrays` read the arrays: ``source`` "columns" or "records"; for records,
    ``why`` the stored columns were not taken and whether there were any (``unusable``: present but
    stale or damaged, which a reader reports; absent ones are a database built without them)."""

    source: str
    why: str | None = None
    unusable: bool = False


def read_arrays(reader) -> tuple[np.ndarray, dict[str, VariantArrays], ColumnsRead]:
    """The entry ids ``(N,) int64``, each variant's arrays and where they came from.

    From the stored columns (:func:`stored_arrays`) when they are usable, else from the
    descriptor records (:func:`arrays_from_records`); ``reader``: a :class:`store.DatabaseReader`.

    Raises
    ------
    CorruptDatabaseError
        As :func:`arrays_from_records`.
    """
    m = reader.manifest
    read = ColumnsRead("records", "the database has no stored columns")
    with reader.columns() as get:
        if get is not None:
            try:
                ids, arrays = stored_arrays(reader.path, m, get)
                return ids, arrays, ColumnsRead("columns")
            except ColumnsUnusable as exc:
                read = ColumnsRead("records", str(exc), unusable=not isinstance(exc, ColumnsAbsent))
    ids, arrays = arrays_from_records(reader.path, m, reader.count(layout.DB_DESCRIPTORS), reader.iter_descriptors())
    return ids, arrays, read


def problems(reader) -> list[str]:
    """What ``shapedb verify`` finds wrong with the stored columns of ``reader``'s database (list of
    str): damage (a chunk missing or failing its CRC32, a garbled header, arrays that do not fit
    together) or, for current ones, arrays that differ from the records'. Empty when they are sound
    and equal the records' arrays, when there are none, and when they are stale (of other content
    or another columns version: readers do not take them; a rerun of the build replaces them)."""
    m = reader.manifest
    with reader.columns() as get:
        if get is None:
            return []
        try:
            stored = stored_arrays(reader.path, m, get)
        except (ColumnsAbsent, ColumnsStale):  # not read, nothing damaged
            return []
        except ColumnsUnusable as exc:
            return [f"the stored columns are damaged: {exc}"]
    try:
        ids, arrays = arrays_from_records(reader.path, m, reader.count(layout.DB_DESCRIPTORS),
                                          reader.iter_descriptors())
    except CorruptDatabaseError as exc:
        return [f"the descriptor records do not make columns: {exc}"]
    out = []
    if not np.array_equal(stored[0], ids):
        out.append("the stored columns hold other entry ids than the records")
    for v, arr in arrays.items():
        for name in FIELDS[v.partition("/")[0]]:
            a, b = getattr(arr, name), getattr(stored[1][v], name)
            if (a is None) != (b is None) or (a is not None and not np.array_equal(a, b)):
                out.append(f"the stored columns' {v}/{name} differ from the records'")
    return out


def status(reader) -> dict:
    """A summary of the stored columns for ``shapedb inspect``: ``{"stored": bool, "current": bool,
    "arrays": int}`` (current: derived from the manifest's content checksum; CRCs are not checked here)."""
    with reader.columns() as get:
        raw = None if get is None else get(COLUMNS_HEADER)
        header = decode_header(raw)
    if header is None:
        return {"stored": raw is not None, "current": False, "arrays": 0}
    return {"stored": True, "current": is_current(header, reader.manifest), "arrays": len(header.get("arrays") or [])}
