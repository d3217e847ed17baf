"""Admin routes (bearer token): load a database, see the load status.

``POST /v1/admin/databases/load {"path", "wait"}`` opens the database (under
``db_root``), verifies it (``DatabaseReader.verify``), builds its indexes and
swaps it in; then it writes the pointer file ``db_root/.shapedb-current`` that
the other workers poll. ``wait=false`` (default) answers 202 at once and the
outcome is at ``GET /v1/admin/databases/status``; ``wait=true`` answers when
done: 200, or the refusal (422) with the reason.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from starlette.concurrency import run_in_threadpool

from service import loading
from service.codecs import JSON, MSGPACK, decode_body, encode_response, media_type, read_body
from service.deps import AdminDep, MetricsDep, SettingsDep, StateDep
from service.errors import PathForbidden
from service.openapi import errors, msgpack_too, request_body
from service.schemas import LoadRequest

router = APIRouter(prefix="/v1/admin", tags=["admin"])


def _status(state) -> dict:
    cur = state.current
    return {"load": state.status.as_dict(),
            "current": None if cur is None else {"path": cur.path, "name": cur.name, "version": cur.version,
                                                 "entries": cur.entries}}


@router.post("/databases/load", responses={**msgpack_too(), 202: {"description": "Load started (wait=false)",
                                                                     "content": {JSON: {}, MSGPACK: {}}},
                                            **errors(400, 401, 403, 404, 409, 413, 415, 422)},
             openapi_extra=request_body(LoadRequest))
async def load(request: Request, _: AdminDep, settings: SettingsDep, state: StateDep, metrics: MetricsDep):
    raw = await read_body(request, 64 * 1024)
    req = LoadRequest.model_validate(decode_body(raw, media_type(request.headers.get("content-type"))))
    try:
        path = settings.under_root(req.path)
    except ValueError:
        raise PathForbidden(f"{req.path!r} does not resolve to a directory under the database root") from None
    if req.wait:
        await run_in_threadpool(loading.admin_load, state, settings, metrics, path, True)
        return encode_response(request, _status(state))
    loading.admin_load(state, settings, metrics, path, False)  # starts a thread and returns
    out = _status(state)
    out["status_url"] = "/v1/admin/databases/status"
    return encode_response(request, out, status=202)


@router.get("/databases/status", responses={**msgpack_too(), **errors(401, 403, 404)})
async def status(request: Request, _: AdminDep, state: StateDep):
    return encode_response(request, _status(state))
