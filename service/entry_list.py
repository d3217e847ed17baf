"""``GET /v1/entries``: the served database's entries in id order, a page at a time, of every
family or of one.

The sorted entry ids of a loaded database, and the family of each (one pass over the meta
records), are read at the first request that needs them and kept for the database's lifetime
(a ``weakref.WeakKeyDictionary`` keyed by the :class:`~service.state.LoadedDatabase`): a page
then costs its ``limit`` meta reads. The first request filtered by family reads every meta
record once (about 40 us each: 25 ms for 642 entries).
"""

from __future__ import annotations

import threading
import weakref

import numpy as np

from service.errors import InvalidRequest
from service.state import LoadedDatabase

#: Largest page (``limit``) of one request.
MAX_LIMIT = 1000
#: Page size when the request gives none.
DEFAULT_LIMIT = 50

_ids: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_families: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_lock = threading.Lock()


def _sorted_ids(db: LoadedDatabase) -> np.ndarray:
    """``(N,) int64``: the database's entry ids, ascending (the ids of its first index)."""
    with _lock:
        ids = _ids.get(db)
        if ids is None:
            ids = _ids[db] = np.sort(next(iter(db.indexes.values())).row_ids).astype(np.int64)
        return ids


def _family_of_each(db: LoadedDatabase, ids: np.ndarray) -> tuple[list[str], np.ndarray]:
    """``(names, codes)``: the family names, and ``(N,) int32`` the index in ``names`` of each entry of ``ids``."""
    with _lock:
        got = _families.get(db)
        if got is None:
            names: dict[str, int] = {}
            codes = np.empty(len(ids), dtype=np.int32)
            for i, entry_id in enumerate(ids.tolist()):
                family = str(db.reader.meta(entry_id).get("family"))
                codes[i] = names.setdefault(family, len(names))
            got = _families[db] = (list(names), codes)
        return got


def _summary(entry_id: int, meta: dict) -> dict:
    """The fields of an entry's meta record a listing shows (docs/api.md, "GET /v1/entries")."""
    return {"entry_id": entry_id, "name": meta.get("name"), "family": meta.get("family"),
            "params": meta.get("params") or {}, "counts": meta.get("counts") or {},
            "frequencies_hz": meta.get("frequencies_hz")}


def list_entries(db: LoadedDatabase, family: str | None, limit: int, offset: int) -> dict:
    """The page ``[offset, offset + limit)`` of the entries (id order) of ``family``, or of all.

    Returns ``{"database", "family", "total", "offset", "limit", "entries": [summary, ...]}``,
    ``total`` the number of entries of the filter; a summary's ``frequencies_hz`` is the meta
    record's typed array ``<f8 (k,)>``.

    Raises
    ------
    InvalidRequest (422) for a family the database's manifest does not name.
    """
    ids = _sorted_ids(db)
    if family is not None:
        known = sorted((db.manifest.get("families") or {}).keys())
        if family not in known:
            raise InvalidRequest(f"unknown family {family!r}; the database holds {', '.join(known)}")
        names, codes = _family_of_each(db, ids)
        ids = ids[codes == names.index(family)] if family in names else ids[:0]
    page = ids[offset:offset + limit].tolist()
    return {"database": {"name": db.name, "version": db.version}, "family": family, "total": int(len(ids)),
            "offset": offset, "limit": limit, "entries": [_summary(i, db.reader.meta(i)) for i in page]}
