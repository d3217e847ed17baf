"""``GET /v1/entries``: the served database's entries in id order, a page at a time, all of them
or those of a filter (a family, a range of tet counts, a range of lowest frequencies).

The sorted entry ids of a loaded database are read at the first request; the columns the filters
test (each entry's family, tet count and lowest frequency: one pass over the meta records, about
40 us each, 25 ms for 642 entries) at the first filtered request. Both are kept for the
database's lifetime (``weakref.WeakKeyDictionary``, keyed by the
:class:`~service.state.LoadedDatabase`), so a page then costs its ``limit`` meta reads.
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass

import numpy as np

from service.errors import InvalidRequest
from service.state import LoadedDatabase
from shapedb.wire import decode_array

#: Largest page (``limit``) of one request.
MAX_LIMIT = 1000
#: Page size when the request gives none.
DEFAULT_LIMIT = 50

_ids: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_columns: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_lock = threading.Lock()


@dataclass(frozen=True)
class EntryFilter:
    """What an entry must be to be listed; ``None``: no condition. Ranges are inclusive."""

    family: str | None = None
    min_tets: int | None = None
    max_tets: int | None = None
    min_hz: float | None = None
    max_hz: float | None = None

    @property
    def empty(self) -> bool:
        return all(v is None for v in (self.family, self.min_tets, self.max_tets, self.min_hz, self.max_hz))


@dataclass(frozen=True)
class Columns:
    """The values the filters test, one row per entry of the sorted ids."""

    families: list[str]      # the family names, in order of first appearance
    family: np.ndarray       # (N,) int32: index in ``families``
    tets: np.ndarray         # (N,) int64: ``counts.tets``
    lowest_hz: np.ndarray    # (N,) float64: the first stored frequency, NaN when there is none


def _sorted_ids(db: LoadedDatabase) -> np.ndarray:
    """``(N,) int64``: the database's entry ids, ascending (the ids of its first index)."""
    with _lock:
        ids = _ids.get(db)
        if ids is None:
            ids = _ids[db] = np.sort(next(iter(db.indexes.values())).row_ids).astype(np.int64)
        return ids


def _columns_of(db: LoadedDatabase, ids: np.ndarray) -> Columns:
    """The filter columns of the entries ``ids`` (one pass over their meta records, once per database)."""
    with _lock:
        got = _columns.get(db)
        if got is None:
            names: dict[str, int] = {}
            family = np.empty(len(ids), dtype=np.int32)
            tets = np.empty(len(ids), dtype=np.int64)
            lowest = np.full(len(ids), np.nan)
            for i, entry_id in enumerate(ids.tolist()):
                meta = db.reader.meta(entry_id)
                family[i] = names.setdefault(str(meta.get("family")), len(names))
                tets[i] = int((meta.get("counts") or {}).get("tets", 0))
                if meta.get("frequencies_hz") is not None:
                    hz = decode_array(meta["frequencies_hz"], "frequencies_hz")
                    lowest[i] = hz[0] if hz.size else np.nan
            got = _columns[db] = Columns(list(names), family, tets, lowest)
        return got


def _mask(f: EntryFilter, cols: Columns, known_families: list[str]) -> np.ndarray:
    """``(N,) bool``: the entries that pass ``f``.

    Raises
    ------
    InvalidRequest (422): a family the manifest does not name; a range whose minimum exceeds its maximum.
    """
    if f.family is not None and f.family not in known_families:
        raise InvalidRequest(f"unknown family {f.family!r}; the database holds {', '.join(known_families)}")
    for name, lo, hi in (("tets", f.min_tets, f.max_tets), ("hz", f.min_hz, f.max_hz)):
        if lo is not None and hi is not None and lo > hi:
            raise InvalidRequest(f"min_{name} ({lo}) exceeds max_{name} ({hi})")
    keep = np.ones(len(cols.family), dtype=bool)
    if f.family is not None:
        keep &= cols.family == (cols.families.index(f.family) if f.family in cols.families else -1)
    if f.min_tets is not None:
        keep &= cols.tets >= f.min_tets
    if f.max_tets is not None:
        keep &= cols.tets <= f.max_tets
    if f.min_hz is not None:
        keep &= cols.lowest_hz >= f.min_hz  # NaN (no frequency) fails either bound
    if f.max_hz is not None:
        keep &= cols.lowest_hz <= f.max_hz
    return keep


def _summary(entry_id: int, meta: dict) -> dict:
    """The fields of an entry's meta record a listing shows (docs/api.md, "GET /v1/entries")."""
    return {"entry_id": entry_id, "name": meta.get("name"), "family": meta.get("family"),
            "params": meta.get("params") or {}, "counts": meta.get("counts") or {},
            "frequencies_hz": meta.get("frequencies_hz")}


def list_entries(db: LoadedDatabase, f: EntryFilter, limit: int, offset: int) -> dict:
    """The page ``[offset, offset + limit)`` of the entries (id order) that pass ``f``.

    Returns ``{"database", "family", "total", "offset", "limit", "entries": [summary, ...]}``,
    ``total`` the number of entries that pass; a summary's ``frequencies_hz`` is the meta
    record's typed array ``<f8 (k,)>``.

    Raises
    ------
    InvalidRequest (422) for a family the database's manifest does not name, or a range whose
    minimum exceeds its maximum.
    """
    ids = _sorted_ids(db)
    if not f.empty:
        known = sorted((db.manifest.get("families") or {}).keys())
        ids = ids[_mask(f, _columns_of(db, ids), known)]
    page = ids[offset:offset + limit].tolist()
    return {"database": {"name": db.name, "version": db.version}, "family": f.family, "total": int(len(ids)),
            "offset": offset, "limit": limit, "entries": [_summary(i, db.reader.meta(i)) for i in page]}
