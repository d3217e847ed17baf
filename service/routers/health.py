"""GET /healthz (the process answers), GET /readyz (a database is loaded)."""

from __future__ import annotations

from fastapi import APIRouter, Request

from service.codecs import encode_response
from service.deps import StateDep, require_loaded
from service.openapi import errors, msgpack_too

router = APIRouter(tags=["health"])


@router.get("/healthz", responses=msgpack_too())
async def healthz(request: Request):
    return encode_response(request, {"status": "ok"})


@router.get("/readyz", responses={**msgpack_too(), **errors(503)})
async def readyz(request: Request, state: StateDep):
    db = require_loaded(state.current)
    return encode_response(request, {"status": "ready", "database": {"name": db.name, "version": db.version}})
