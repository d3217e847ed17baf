"""The in-RAM search indexes of one database: one per descriptor variant.

:func:`build_indexes` reads the descriptors of a :class:`store.DatabaseReader`
in column form (:func:`store.columns.read_arrays`: the stored columns when the
database has sound ones, else one pass over the records) and builds a
:class:`VariantIndex` per variant of the manifest (``kind/occupancy``,
:func:`indexes_of`). Index rows are ``0..N-1`` in id order; ``row_ids`` maps
them back to the database's entry ids, which may have gaps (failed shapes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.index import MomentIndex, VoxelIndex
from store import DatabaseReader
from store.columns import VariantArrays, read_arrays
from store.errors import CorruptDatabaseError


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


def build_indexes(reader: DatabaseReader) -> dict[str, VariantIndex]:
    """The indexes of the database ``reader`` reads: :func:`indexes_of` its column arrays
    (:func:`store.columns.read_arrays`, which says where it read them)."""
    row_ids, arrays, _ = read_arrays(reader)
    return indexes_of(reader.path, row_ids, arrays)


def index_of(arr: VariantArrays) -> MomentIndex | VoxelIndex:
    """The index of one variant's column arrays (ValueError when they do not make one)."""
    if arr.moments is not None:
        return MomentIndex(arr.moments, arr.genus)
    return VoxelIndex(arr.bits, arr.grid, arr.centroids, arr.offsets, arr.genus)


def indexes_of(path: str, row_ids: np.ndarray, arrays: dict[str, VariantArrays]) -> dict[str, VariantIndex]:
    """One index per variant of the column arrays ``arrays`` (emptied as it goes: each variant's
    arrays are released once its index is built). Each :class:`VariantIndex` keeps the entries'
    genus by row (for the adaptation's topology guard), one array shared by the variants that agree.

    Raises
    ------
    CorruptDatabaseError
        When a variant's arrays do not make an index (e.g. a centroid count that is not the
        popcount of its bits), naming the database ``path`` and the variant.
    """
    out = {}
    for v in list(arrays):
        kind, _, occ = v.partition("/")
        arr = arrays.pop(v)
        try:
            index = index_of(arr)
        except ValueError as exc:
            raise CorruptDatabaseError(f"{path}: variant {v}: {exc}") from None
        genus = None if arr.genus is None else arr.genus.astype(np.int32)  # GENUS_MAX is 2^31 - 1
        del arr
        shared = next((x.genus for x in out.values() if x.genus is not None and np.array_equal(x.genus, genus)), None)
        genus = genus if shared is None else shared  # one surface, one genus: the variants share the array
        out[v] = VariantIndex(v, kind, occ, index, row_ids, genus)
    return out
