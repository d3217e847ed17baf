"""GET /healthz (the process answers), GET /readyz (a database is loaded and readable; which, its files,
and the background build)."""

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
    its checksum here (``corrupt_entries``: their ids; every other entry is still served) or its
    files are no longer at its path (``files``: deleted, moved, replaced; the open files are still
    served). 503 ``database_unavailable`` when its data.mdb changed in place (truncated, rewritten)
    or the last load was refused; 503 ``not_ready`` before a database is loaded."""
    with state.lease() as db:
        files = db.watch() if db is not None else None  # checked now, not at the watcher's last tick
        db = require_loaded(db, state.status)
        corrupt = sorted(db.corrupt_entries)
        return encode_response(request, {"status": "degraded" if corrupt or files.state != "ok" else "ready",
                                         "database": {"name": db.name, "version": db.version},
                                         "path": settings.display_path(db.path), "entries": db.entries,
                                         "corrupt_entries": corrupt[:MAX_LISTED], "corrupt_count": len(corrupt),
                                         "files": files._asdict(), "build": build_progress(settings)})

