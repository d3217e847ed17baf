"""POST /v1/match (mesh, mesh file or descriptor) and POST /v1/match/batch."""

from __future__ import annotations

import logging

from fastapi import APIRouter, Request
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from service import fastpath, matching
from service.codecs import JSON, MESH_FILE_TYPES, MSGPACK, decode_body, dumps, receive_body, request_head, wants_msgpack
from service.deps import CtxDep, require_loaded
from service.errors import BatchTooLarge, InvalidRequest, UnsupportedMediaType, error_body
from service.openapi import errors, msgpack_too, request_body
from service.schemas import BatchRequest, FileQuery, MatchRequest, MatchResponse
from shapedb.meshfile import load_mesh_bytes
from store.errors import PayloadCorruptError

log = logging.getLogger("shapedb.service")

router = APIRouter(prefix="/v1", tags=["match"])

OCTET = "application/octet-stream"


async def _respond(request: Request, work, inline: bool = False) -> Response:
    """Run ``work`` (binary -> tree) and its encoding, in the threadpool unless ``inline``."""
    binary = wants_msgpack(request)
    body = dumps(work(binary), binary) if inline else await run_in_threadpool(lambda: dumps(work(binary), binary))
    return Response(body, media_type=MSGPACK if binary else JSON)


def _runs_on_event_loop(obj) -> bool:
    """Whether the decoded body ``obj`` is answered on the event loop rather than in the
    threadpool: yes for a precomputed-descriptor query answered in the normalized frame (an
    in-RAM search of a few milliseconds at most and one payload read), since under the GIL a
    threadpool hop adds a thread handoff per request (measured: more than the search of a
    moment query) and no parallelism. Mesh queries (describe: up to seconds) and frame=query
    (decode and adapt the payload, link) go to the threadpool."""
    return isinstance(obj, dict) and "mesh" not in obj and obj.get("frame", "normalized") == "normalized"


@router.post("/match", response_model=MatchResponse,
             responses={**msgpack_too(MatchResponse), **errors(400, 404, 413, 415, 422, 503)},
             openapi_extra=request_body(MatchRequest, (*MESH_FILE_TYPES, OCTET), FileQuery))
async def match(request: Request):
    # The database is leased here rather than through a dependency (CtxDep):
    # same lease, same 503, without FastAPI's per-request dependency machinery
    # (an async-generator dependency costs tens of microseconds per request).
    state = request.app.state
    with state.db.lease() as db:
        require_loaded(db, state.db.status)
        settings = state.settings
        head = request_head(request.scope)
        raw = await receive_body(request.receive, settings.max_body_bytes, head.content_length)
        # The compiled path first, in this coroutine (a msgpack body without a query
        # string: a mesh file or query options go to _match, which answers or refuses).
        if fastpath.applies(head, settings) and not request.scope.get("query_string"):
            body = fastpath.respond(db, raw, settings, state.metrics.observe_search)
            if body is not None:  # else the Python path below answers, or raises the typed error
                return Response(body, media_type=MSGPACK)
        return await _match(request, db, head, raw, settings, state.metrics)


async def _match(request: Request, db, head, raw: bytes, settings, metrics) -> Response:
    """The Python path of POST /v1/match (``head``: :func:`request_head`, ``raw``: the body)."""
    mt = head.media_type
    if mt in MESH_FILE_TYPES or mt == OCTET:
        opts = FileQuery.model_validate(dict(request.query_params))
        ftype = MESH_FILE_TYPES.get(mt) or opts.format
        if ftype is None:
            raise InvalidRequest("an application/octet-stream body needs ?format=obj|stl|ply|off|glb")

        def work(binary):
            v, f = load_mesh_bytes(raw, ftype)
            matching.check_mesh(v, f, settings)
            return matching.answer(db, matching.mesh_query(v, f, opts, db, settings), settings,
                                   metrics.observe_search, binary)
    else:
        if request.scope.get("query_string") and request.query_params:
            raise InvalidRequest("query parameters apply to mesh-file bodies only; put options in the body")
        obj = decode_body(raw, mt)

        def work(binary):
            return matching.answer(db, matching.parse_request(obj, db, settings), settings, metrics.observe_search,
                                   binary)
        return await _respond(request, work, inline=_runs_on_event_loop(obj))
    return await _respond(request, work)


@router.post("/match/batch", responses={**msgpack_too(), **errors(400, 413, 415, 422, 503)},
             openapi_extra=request_body(BatchRequest))
async def match_batch(request: Request, ctx: CtxDep):
    """Queries in order; a bad query gives ``{"error": {...}, "status": int}`` in its slot."""
    db, settings, metrics = ctx.db, ctx.settings, ctx.metrics
    head = request_head(request.scope)
    mt = head.media_type
    if mt in MESH_FILE_TYPES or mt == OCTET:
        raise UnsupportedMediaType("a batch is a JSON or msgpack body; send mesh files to /v1/match")
    raw = await receive_body(request.receive, settings.max_body_bytes, head.content_length)
    if fastpath.applies(head, settings):
        def fast():
            return fastpath.respond_batch(db, raw, settings, metrics.observe_search,
                                           lambda item: _batch_item(db, item, settings, metrics))
        body = await run_in_threadpool(fast)
        if body is not None:  # else the whole batch takes the Python path below
            return Response(body, media_type=MSGPACK)
    req = BatchRequest.model_validate(decode_body(raw, mt))
    if len(req.queries) > settings.max_batch:
        raise BatchTooLarge(f"{len(req.queries)} queries, over the limit of {settings.max_batch}")

    def work(binary):
        return {"database": db.ref, "results": [_batch_item(db, q, settings, metrics, binary) for q in req.queries]}
    return await _respond(request, work)


def _batch_item(db, item, settings, metrics, binary: bool = True) -> dict:
    """The response tree of one batch query (``binary``: for msgpack), or its typed error
    ``{"error": {...}, "status": int}``."""
    try:
        return matching.answer(db, matching.parse_request(item, db, settings), settings, metrics.observe_search,
                               binary)
    except Exception as exc:  # noqa: BLE001 - each slot reports its own error, typed
        status, body = error_body(exc)
        # a 503 is the database's state (logged where it is found); a corrupt payload is logged once per entry
        if status >= 500 and status != 503 and not isinstance(exc, PayloadCorruptError):
            log.error("batch item failed", exc_info=exc)
        body["status"] = status
        return body
