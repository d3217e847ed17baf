"""The benchmark's baselines (bench/bench_http.py): mounted only when
``SHAPEDB_BENCH_ROUTES=1`` (``Settings.bench_routes``), absent (404) otherwise.

``GET /v1/_empty``: same app, same middleware, no work. ``POST /v1/_empty``:
reads the headers and the body as ``POST /v1/match`` does, then drops them (the
cost of carrying a query). Both read the settings from ``app.state`` as
``POST /v1/match`` does, with no dependency.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from service.codecs import MSGPACK, receive_body, request_head

router = APIRouter(prefix="/v1", tags=["bench"], include_in_schema=False)

EMPTY_MAP = b"\x80"  # msgpack {}


@router.get("/_empty")
async def empty():
    """The benchmark's baseline: no work."""
    return Response(EMPTY_MAP, media_type=MSGPACK)


@router.post("/_empty")
async def empty_post(request: Request):
    """The benchmark's transport baseline: the headers and the body read as /v1/match reads them."""
    settings = request.app.state.settings
    head = request_head(request.scope)
    await receive_body(request.receive, settings.max_body_bytes, head.content_length)
    return Response(EMPTY_MAP, media_type=MSGPACK)
