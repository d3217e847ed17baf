"""The in-RAM search indexes of one database: one per descriptor variant.

:func:`build_indexes` reads every descriptor record of a
:class:`store.DatabaseReader` once and builds a :class:`VariantIndex` per
variant of the manifest (``kind/occupancy``). Index rows are ``0..N-1`` in id
order; ``row_ids`` maps them back to the database's entry ids, which may have
gaps (failed shapes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.index import MomentIndex, VoxelIndex, record_genus
from shapedb.wire import decode_array
from store import DatabaseReader
from store.errors import CorruptDatabaseError


@dataclass
class VariantIndex:
    """The index of one descriptor variant (``kind/occupancy``)."""

    variant: str
    kind: str
    occupancy: str
    index: object  # VoxelIndex | MomentIndex
    row_ids: np.ndarray  # (N,) int64: index row -> entry id

    @property
    def nbytes(self) -> int:
        return int(self.index.nbytes + self.row_ids.nbytes)


def build_indexes(reader: DatabaseReader) -> dict[str, VariantIndex]:
    """Read every descriptor record once and build one index per variant."""
    m = reader.manifest
    grid = m.get("grid")
    variants = list(m.get("variants") or [])
    if not variants:
        raise CorruptDatabaseError(f"{reader.path}: the manifest lists no descriptor variant")
    ids: list[int] = []
    cols: dict[str, list] = {v: [] for v in variants}
    for entry_id, rec in reader.iter_descriptors():
        ids.append(entry_id)
        for v in variants:
            try:
                cols[v].append(rec[v])
            except (KeyError, TypeError):
                raise CorruptDatabaseError(f"descriptors {entry_id}: no variant {v}") from None
    row_ids = np.asarray(ids, dtype=np.int64)
    out = {}
    for v in variants:
        kind, _, occ = v.partition("/")
        recs = cols[v]
        try:
            genus = record_genus(recs, v)
            if kind == "moment":
                arr = np.array([decode_array(r["moments"], f"{v}.moments", "<f8", (3,)) for r in recs],
                               dtype=np.float64).reshape(-1, 3)
                index = MomentIndex(arr, genus)
            elif kind in ("voxel", "improved_voxel"):
                bits = [decode_array(r["bits"], f"{v}.bits", "|u1", (None,)) for r in recs]
                nb = (grid ** 3 + 7) // 8
                bits_arr = np.array(bits, dtype=np.uint8).reshape(-1, nb)
                if kind == "voxel":
                    index = VoxelIndex(bits_arr, grid, genus=genus)
                else:
                    cents = [decode_array(r["centroids"], f"{v}.centroids", "<f8", (None, 3)) for r in recs]
                    offsets = np.zeros(len(cents) + 1, dtype=np.int64)
                    offsets[1:] = np.cumsum([len(c) for c in cents])
                    allc = (np.concatenate(cents) if cents else np.zeros((0, 3))).astype(np.float32)
                    index = VoxelIndex(bits_arr, grid, allc, offsets, genus)
            else:
                raise CorruptDatabaseError(f"unknown descriptor variant {v!r}")
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, CorruptDatabaseError):
                raise
            raise CorruptDatabaseError(f"{reader.path}: variant {v}: {exc}") from None
        out[v] = VariantIndex(v, kind, occ, index, row_ids)
    return out
