"""GET /healthz (the process answers), GET /readyz (a database is loaded; which, and the background build)."""

from __future__ import annotations

from fastapi import APIRouter, Request

from service.autobuild import build_progress
from service.codecs import encode_response
from service.deps import SettingsDep, StateDep, require_loaded
from service.openapi import errors, msgpack_too

router = APIRouter(tags=["health"])


@router.get("/healthz", responses=msgpack_too())
async def healthz(request: Request):
    return encode_response(request, {"status": "ok"})


@router.get("/readyz", responses={**msgpack_too(), **errors(503)})
async def readyz(request: Request, state: StateDep, settings: SettingsDep):
    db = require_loaded(state.current)
    return encode_response(request, {"status": "ready", "database": {"name": db.name, "version": db.version},
                                     "path": settings.display_path(db.path), "entries": db.entries,
                                     "build": build_progress(settings)})
