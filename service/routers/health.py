"""GET /healthz (the process answers), GET /readyz (a database is loaded; which, and the background build)."""

from __future__ import annotations

from fastapi import APIRouter, Request

from service.autobuild import build_progress
from service.codecs import encode_response
from service.deps import SettingsDep, StateDep, require_loaded
from service.openapi import errors, msgpack_too

router = APIRouter(tags=["health"])

MAX_LISTED = 100
"""Corrupt entry ids /readyz lists at most (``corrupt_count`` counts them all)."""


@router.get("/healthz", responses=msgpack_too())
async def healthz(request: Request):
    return encode_response(request, {"status": "ok"})


@router.get("/readyz", responses={**msgpack_too(), **errors(503)})
async def readyz(request: Request, state: StateDep, settings: SettingsDep):
    """200 once a database is loaded: ``status`` "ready", or "degraded" once a payload of it failed
    its checksum here (``corrupt_entries``: their ids; every other entry is still served)."""
    db = require_loaded(state.current)
    corrupt = sorted(db.corrupt_entries)
    return encode_response(request, {"status": "degraded" if corrupt else "ready",
                                     "database": {"name": db.name, "version": db.version},
                                     "path": settings.display_path(db.path), "entries": db.entries,
                                     "corrupt_entries": corrupt[:MAX_LISTED], "corrupt_count": len(corrupt),
                                     "build": build_progress(settings)})
