"""GET /v1/entries (a page of the entries, filtered), GET /v1/entries/{id} (metadata),
GET /v1/entries/{id}/physics (raw payload, ETag) and GET /v1/entries/{id}/sound (one hit, audio/wav)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response

from service.codecs import MSGPACK, arrays_as_lists, encode_response, wants_msgpack
from service.deps import DbDep, EntryId, SettingsDep
from service.entry_list import DEFAULT_LIMIT, MAX_LIMIT, EntryFilter, list_entries, parse_params
from service.openapi import errors, msgpack_too
from service.schemas import ENTRY_LIST_ARRAYS, SUMMARY_LIST_ARRAYS, EntryListResponse, physics_ref
from service.sound import entry_sound
from shapedb.sound import DEFAULT_SAMPLE_RATE

router = APIRouter(prefix="/v1/entries", tags=["entries"])


def _etag_matches(header: str | None, etag: str) -> bool:
    """If-None-Match (weak comparison, RFC 9110 13.1.2): ``*`` or any listed tag."""
    if not header:
        return False
    if header.strip() == "*":
        return True
    want = etag.removeprefix("W/")
    return any(t.strip().removeprefix("W/") == want for t in header.split(","))


# Sync handlers: FastAPI runs them in the threadpool, so LMDB page faults do
# not stall the event loop.
@router.get("", response_model=EntryListResponse,
            responses={**msgpack_too(EntryListResponse), **errors(422, 503)})
def entries(db: DbDep, request: Request,
            family: Annotated[str | None, Query(min_length=1, max_length=128,
                                                description="a family of the manifest")] = None,
            min_tets: Annotated[int | None, Query(ge=0, le=2**63 - 1, description="fewest tets")] = None,
            max_tets: Annotated[int | None, Query(ge=0, le=2**63 - 1, description="most tets")] = None,
            min_hz: Annotated[float | None, Query(ge=0.0, le=1e12, description="lowest frequency, at least")] = None,
            max_hz: Annotated[float | None, Query(ge=0.0, le=1e12, description="lowest frequency, at most")] = None,
            param: Annotated[list[str] | None, Query(description="name:min:max, an inclusive range of a "
                                                     "parameter (either bound may be empty); repeatable")] = None,
            limit: Annotated[int, Query(ge=1, le=MAX_LIMIT, description="entries per page")] = DEFAULT_LIMIT,
            offset: Annotated[int, Query(ge=0, le=2**63 - 1, description="entries skipped")] = 0,
            arrays: Literal["typed", "lists"] = "typed"):
    """A page of the entries in id order, all or those of a filter (docs/api.md, "GET /v1/entries")."""
    f = EntryFilter(family, min_tets, max_tets, min_hz, max_hz, parse_params(param or []))
    tree = list_entries(db, f, limit, offset)
    if arrays == "lists" and not wants_msgpack(request):
        tree["entries"] = [arrays_as_lists(e, SUMMARY_LIST_ARRAYS) for e in tree["entries"]]
    return encode_response(request, tree)


@router.get("/{entry_id}", responses={**msgpack_too(), **errors(404, 422, 503)})
def entry(entry_id: EntryId, db: DbDep, request: Request, arrays: Literal["typed", "lists"] = "typed"):
    """An entry's metadata; ``arrays=lists``: its small arrays as nested lists in JSON (docs/api.md, "Arrays")."""
    meta = db.reader.meta(entry_id)
    tree = {"entry_id": entry_id, "database": {"name": db.name, "version": db.version}, "meta": meta,
            "physics_ref": physics_ref(entry_id)}
    if arrays == "lists" and not wants_msgpack(request):
        tree = arrays_as_lists(tree, ENTRY_LIST_ARRAYS)
    return encode_response(request, tree)


@router.get("/{entry_id}/physics", response_class=Response,
            responses={200: {"content": {MSGPACK: {}}}, 304: {"description": "not modified"},
                       **errors(404, 422, 500, 503)})
def physics(entry_id: EntryId, db: DbDep, request: Request):
    """The payload blob, checked against its stored checksum before it is sent (500
    ``data_corrupt`` if it does not match); ETag: the database prefix and the blob's sha256."""
    meta = db.reader.meta(entry_id)
    sha = meta.get("payload_sha256") if isinstance(meta, dict) else None
    if not isinstance(sha, str):  # the checked read below refuses such an entry
        db.payload_bytes(entry_id)
    etag = f'"{db.etag_prefix}-{sha}"'
    headers = {"ETag": etag, "Cache-Control": "no-cache"}
    if _etag_matches(request.headers.get("if-none-match"), etag):
        return Response(status_code=304, headers=headers)
    return Response(db.payload_bytes(entry_id), media_type=MSGPACK, headers=headers)


@router.get("/{entry_id}/sound", response_class=Response,
            responses={200: {"content": {"audio/wav": {}}}, **errors(404, 422, 500, 503)})
def sound(entry_id: EntryId, db: DbDep, settings: SettingsDep,
          material: Annotated[str, Query(max_length=64, description="a material of shapedb.materials")] = "steel",
          size: Annotated[float, Query(ge=1e-4, le=1e3, description="cube root of the volume, m")] = 0.1,
          duration: Annotated[float, Query(gt=0.0, le=60.0, description="seconds")] = 1.0,
          rate: Annotated[int, Query(ge=8000, le=192_000, description="samples per second")] = DEFAULT_SAMPLE_RATE,
          modes: Annotated[int | None, Query(ge=1, le=10_000, description="the first N modes only")] = None):
    """One hit on the entry scaled to ``size``, in ``material``: mono 16-bit WAV (docs/api.md, "Sound")."""
    return Response(entry_sound(db, entry_id, settings, material, size, duration, rate, modes),
                    media_type="audio/wav")
