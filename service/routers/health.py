"""GET /healthz (the process answers), GET /readyz (a database is loaded), bench-only /v1/_empty."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from service.codecs import MSGPACK, encode_response, read_body
from service.deps import StateDep
from service.errors import NotFound, NotReady

router = APIRouter(tags=["health"])


@router.get("/healthz")
async def healthz(request: Request):
    return encode_response(request, {"status": "ok"})


@router.get("/readyz")
async def readyz(request: Request, state: StateDep):
    db = state.current
    if db is None:
        raise NotReady("no database is loaded yet")
    return encode_response(request, {"status": "ready", "database": {"name": db.name, "version": db.version}})


# The two baselines take the settings as /v1/match does (from app.state, no
# dependency injection), so that they cost no more than its route machinery.

@router.get("/v1/_empty", include_in_schema=False)
async def empty(request: Request):
    """The benchmark's baseline: same app, same middleware, no work (SHAPEDB_BENCH_ROUTES=1)."""
    if not request.app.state.settings.bench_routes:
        raise NotFound("not found")
    return Response(b"\x80", media_type=MSGPACK)


@router.post("/v1/_empty", include_in_schema=False)
async def empty_post(request: Request):
    """The benchmark's transport baseline: reads the body (as /v1/match does), no other work."""
    settings = request.app.state.settings
    if not settings.bench_routes:
        raise NotFound("not found")
    await read_body(request, settings.max_body_bytes)
    return Response(b"\x80", media_type=MSGPACK)
