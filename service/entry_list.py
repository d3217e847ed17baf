"""``GET /v1/entries``: the served database's entries in id order, a page at a time, all of them
or those of a filter (a family, a range of tet counts, a range of lowest frequencies, ranges of
named parameters).

The sorted entry ids of a loaded database are read at the first request; the columns the filters
test (each entry's family, tet count, lowest frequency and numeric parameters: one pass over the
meta records, about 40 us each, 25 ms for 642 entries) at the first filtered request. Both are kept for the
database's lifetime (``weakref.WeakKeyDictionary``, keyed by the
:class:`~service.state.LoadedDatabase`), so a page then costs its ``limit`` meta reads.
"""

from __future__ import annotations

import math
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
#: Most parameter ranges (``param=``) of one request, and the longest one.
MAX_PARAM_FILTERS = 32
MAX_PARAM_SPEC = 256

_ids: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_columns: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_lock = threading.Lock()


@dataclass(frozen=True)
class ParamRange:
    """An inclusive range of the parameter ``name`` (``params[name]`` of the meta record); ``None``: no bound."""

    name: str
    lo: float | None = None
    hi: float | None = None


def _bound(text: str, spec: str) -> float | None:
    """A bound of a ``param=`` spec: empty is ``None``, else a finite number."""
    if not text.strip():
        return None
    try:
        value = float(text)
    except ValueError:
        raise InvalidRequest(f"param {spec!r}: bound {text!r} is not a number") from None
    if not math.isfinite(value):
        raise InvalidRequest(f"param {spec!r}: bound {text!r} is not finite")
    return value


def parse_param(spec: str) -> ParamRange:
    """``name:min:max`` (either bound may be empty) as a :class:`ParamRange`.

    Raises
    ------
    InvalidRequest (422): not three fields, an empty name, a bound that is not a finite
    number, a minimum above the maximum.
    """
    parts = spec.rsplit(":", 2)
    if len(spec) > MAX_PARAM_SPEC or len(parts) != 3 or not parts[0]:
        raise InvalidRequest(f"param {spec[:MAX_PARAM_SPEC]!r} is not name:min:max (either bound may be empty)")
    got = ParamRange(parts[0], _bound(parts[1], spec), _bound(parts[2], spec))
    if got.lo is not None and got.hi is not None and got.lo > got.hi:
        raise InvalidRequest(f"param {spec!r}: the minimum ({got.lo}) exceeds the maximum ({got.hi})")
    return got


def parse_params(specs: list[str]) -> tuple[ParamRange, ...]:
    """The ``param=`` specs of a request, each through :func:`parse_param`; at most :data:`MAX_PARAM_FILTERS`."""
    if len(specs) > MAX_PARAM_FILTERS:
        raise InvalidRequest(f"{len(specs)} param filters; at most {MAX_PARAM_FILTERS}")
    return tuple(parse_param(s) for s in specs)


@dataclass(frozen=True)
class EntryFilter:
    """What an entry must be to be listed; ``None``: no condition. Ranges are inclusive."""

    family: str | None = None
    min_tets: int | None = None
    max_tets: int | None = None
    min_hz: float | None = None
    max_hz: float | None = None
    params: tuple[ParamRange, ...] = ()

    @property
    def empty(self) -> bool:
        return not self.params and all(
            v is None for v in (self.family, self.min_tets, self.max_tets, self.min_hz, self.max_hz))


@dataclass(frozen=True)
class Columns:
    """The values the filters test, one row per entry of the sorted ids."""

    families: list[str]      # the family names, in order of first appearance
    family: np.ndarray       # (N,) int32: index in ``families``
    tets: np.ndarray         # (N,) int64: ``counts.tets``
    lowest_hz: np.ndarray    # (N,) float64: the first stored frequency, NaN when there is none
    params: dict[str, np.ndarray]  # name -> (N,) float64: ``params[name]``, NaN when the entry has no such number

    def param_names(self, family: int | None) -> list[str]:
        """The parameters (sorted) that some entry has, of the family of index ``family`` or of any."""
        rows = slice(None) if family is None else self.family == family
        return sorted(n for n, v in self.params.items() if not np.isnan(v[rows]).all())


def _number(value) -> float:
    """A parameter's value as a float; NaN for what is not a number (a bool, a string, a list)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    return math.nan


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
            params: dict[str, np.ndarray] = {}
            for i, entry_id in enumerate(ids.tolist()):
                meta = db.reader.meta(entry_id)
                family[i] = names.setdefault(str(meta.get("family")), len(names))
                tets[i] = int((meta.get("counts") or {}).get("tets", 0))
                if meta.get("frequencies_hz") is not None:
                    hz = decode_array(meta["frequencies_hz"], "frequencies_hz")
                    lowest[i] = hz[0] if hz.size else np.nan
                for name, value in (meta.get("params") or {}).items():
                    column = params.get(str(name))
                    if column is None:
                        column = params[str(name)] = np.full(len(ids), np.nan)
                    column[i] = _number(value)
            got = _columns[db] = Columns(list(names), family, tets, lowest, params)
        return got


def _mask(f: EntryFilter, cols: Columns, known_families: list[str]) -> np.ndarray:
    """``(N,) bool``: the entries that pass ``f``.

    Raises
    ------
    InvalidRequest (422): a family the manifest does not name; a range whose minimum exceeds its
    maximum; a parameter that no entry (of ``f.family`` when it is given) has.
    """
    if f.family is not None and f.family not in known_families:
        raise InvalidRequest(f"unknown family {f.family!r}; the database holds {', '.join(known_families)}")
    for name, lo, hi in (("tets", f.min_tets, f.max_tets), ("hz", f.min_hz, f.max_hz)):
        if lo is not None and hi is not None and lo > hi:
            raise InvalidRequest(f"min_{name} ({lo}) exceeds max_{name} ({hi})")
    family = None if f.family is None else (cols.families.index(f.family) if f.family in cols.families else -1)
    if f.params:
        have = cols.param_names(family)
        for p in f.params:
            if p.name not in have:
                raise InvalidRequest(f"unknown parameter {p.name!r}"
                                     + (f" of family {f.family!r}" if f.family is not None else "")
                                     + f"; the entries have {', '.join(have) or 'none'}")
    keep = np.ones(len(cols.family), dtype=bool)
    if family is not None:
        keep &= cols.family == family
    if f.min_tets is not None:
        keep &= cols.tets >= f.min_tets
    if f.max_tets is not None:
        keep &= cols.tets <= f.max_tets
    if f.min_hz is not None:
        keep &= cols.lowest_hz >= f.min_hz  # NaN (no frequency) fails either bound
    if f.max_hz is not None:
        keep &= cols.lowest_hz <= f.max_hz
    for p in f.params:
        values = cols.params[p.name]
        keep &= ~np.isnan(values)  # an entry without the parameter does not pass
        if p.lo is not None:
            keep &= values >= p.lo
        if p.hi is not None:
            keep &= values <= p.hi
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
    InvalidRequest (422) for a family the database's manifest does not name, a range whose
    minimum exceeds its maximum, or a parameter that no entry (of the family, when one is given) has.
    """
    ids = _sorted_ids(db)
    if not f.empty:
        known = sorted((db.manifest.get("families") or {}).keys())
        ids = ids[_mask(f, _columns_of(db, ids), known)]
    page = ids[offset:offset + limit].tolist()
    return {"database": {"name": db.name, "version": db.version}, "family": f.family, "total": int(len(ids)),
            "offset": offset, "limit": limit, "entries": [_summary(i, db.reader.meta(i)) for i in page]}
