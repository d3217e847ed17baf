"""GET /v1/info: the database served, its files, RAM held by descriptors, payload bytes on disk,
manifest, the background build."""

from __future__ import annotations

import os

from fastapi import APIRouter, Request

from service.autobuild import build_progress
from service.codecs import encode_response
from service.deps import DbDep, SettingsDep, StateDep
from service.openapi import errors, msgpack_too
from service.schemas import DatabaseRef, FilesState, IndexSource, InfoResponse, ReadersInfo, VariantInfo

router = APIRouter(prefix="/v1", tags=["info"])


@router.get("/info", response_model=InfoResponse, responses={**msgpack_too(InfoResponse), **errors(503)})
async def info(request: Request, db: DbDep, settings: SettingsDep, state: StateDep):
    files = db.watch()
    if not files.sound:
        raise db.unavailable_error()
    out = InfoResponse(
        database=DatabaseRef(name=db.name, version=db.version), path=settings.display_path(db.path),
        entries=db.entries, grid=db.grid,
        variants={v: VariantInfo(entries=len(vi.row_ids), ram_bytes=vi.index.nbytes) for v, vi in db.indexes.items()},
        descriptor_ram_bytes=db.descriptor_ram_bytes, payload_disk_bytes=db.payload_disk_bytes,
        load_seconds=db.load_seconds,
        index_source=IndexSource(source=db.index_source.source, why=db.index_source.why),
        loaded_at=db.loaded_at, swaps=state.swaps, pid=os.getpid(),
        manifest=db.manifest,
        limits={"max_body_bytes": settings.max_body_bytes, "max_vertices": settings.max_vertices,
                "max_faces": settings.max_faces, "max_batch": settings.max_batch, "max_k": settings.max_k,
                "search_radius": settings.search_radius, "default_kind": settings.default_kind,
                "default_occupancy": settings.default_occupancy},
        files=FilesState(**files._asdict()),
        readers=ReadersInfo(slots=db.reader.reader_slots, stale_cleared=db.reader.stale_readers_cleared),
        build=build_progress(settings),
    )
    return encode_response(request, out.model_dump())
