"""The app factory. Nothing is loaded at import time.

``create_app(settings)`` returns a FastAPI app whose lifespan, run in each
worker process after fork/spawn, opens the database (one read-only LMDB
environment per process), loads every descriptor into the in-RAM indexes and
starts the pointer-file poller that makes every worker follow admin loads.
``uvicorn --factory service.app:app_from_env`` (what ``shapedb serve`` runs)
builds the settings from ``SHAPEDB_*`` variables in each worker.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os

import anyio
from fastapi import FastAPI

from service import openapi
from service.errors import DatabaseRefused, LoadConflict
from service.handlers import LastResortMiddleware, install_handlers
from service.metrics import Metrics, MetricsMiddleware
from service.routers import BENCH_ROUTER, ROUTERS
from service.settings import Settings
from service.state import DatabaseState, load_database, pointer_signature, read_pointer

log = logging.getLogger("shapedb.service")


def _pointer_target(settings: Settings) -> tuple[str, str | None] | None:
    """(path, version) of the pointer file if it names a directory under db_root."""
    if settings.pointer_path is None:
        return None
    ptr = read_pointer(settings.pointer_path)
    if ptr is None:
        return None
    try:
        path = settings.under_root(ptr["path"])
    except ValueError:
        log.warning("ignoring the pointer file: %s is not under %s", ptr["path"], settings.db_root)
        return None
    version = ptr.get("version")
    return str(path), version if isinstance(version, str) else None


async def _load(app: FastAPI, path: str, version: str | None, source: str):
    settings: Settings = app.state.settings
    db = await anyio.to_thread.run_sync(
        lambda: load_database(app.state.db, path, settings.max_readers, source=source, verify=False,
                              expect_version=version))
    app.state.metrics.set_database(db)
    return db


async def poll_pointer(app: FastAPI) -> None:
    """Follow the pointer file: stat it every ``poll_interval`` s, load and swap when it changes."""
    settings: Settings = app.state.settings
    state: DatabaseState = app.state.db
    seen = pointer_signature(settings.pointer_path)
    while True:
        await asyncio.sleep(settings.poll_interval)
        sig = pointer_signature(settings.pointer_path)
        if sig is None or sig == seen:
            continue
        target = _pointer_target(settings)
        if target is None:
            seen = sig
            continue
        path, version = target
        cur = state.current
        if cur is not None and cur.path == path and (version is None or version == cur.version):
            seen = sig
            continue
        try:
            await _load(app, path, version, "pointer")
            seen = sig
        except LoadConflict:
            pass  # another load runs, or the old env is still draining: retry next tick
        except DatabaseRefused as exc:
            seen = sig
            app.state.metrics.load_failures.inc()
            log.error("worker %d: pointer target refused: %s", os.getpid(), exc)
        except Exception:  # noqa: BLE001 - the poller must survive anything
            seen = sig
            log.exception("worker %d: pointer load failed", os.getpid())


def add_routes(app: FastAPI, settings: Settings) -> None:
    """Include the resource routers, after the benchmark's baselines when
    ``settings.bench_routes`` enables them (ahead of /v1/match, so that a baseline
    is never routed at more cost than the query it is compared with)."""
    for router in ((BENCH_ROUTER,) if settings.bench_routes else ()) + ROUTERS:
        app.include_router(router)


def create_app(settings: Settings | None = None) -> FastAPI:
    """A new app; the database is loaded by its lifespan, in the serving process."""
    settings = settings if settings is not None else Settings()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.threads
        app.state.db = DatabaseState()
        target = _pointer_target(settings)
        if target is None and settings.db is not None:
            target = (str(settings.db), None)
        if target is not None:
            await _load(app, target[0], target[1], "startup")
        else:
            log.warning("no database configured: not ready until an admin load")
        poller = asyncio.create_task(poll_pointer(app)) if settings.pointer_path is not None else None
        try:
            yield
        finally:
            if poller is not None:
                poller.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await poller
            app.state.db.close()

    app = FastAPI(title="shapedb", version="0.1.0", lifespan=lifespan,
                  description="Physics for any surface mesh: similarity search in a precomputed shape database.")
    app.state.settings = settings
    app.state.metrics = Metrics()
    install_handlers(app)
    add_routes(app, settings)
    openapi.install(app)
    app.add_middleware(LastResortMiddleware)  # inside the metrics: they count its 500s
    app.add_middleware(MetricsMiddleware, metrics=app.state.metrics)
    return app


def app_from_env() -> FastAPI:
    """Factory for ``uvicorn --factory``: settings from the environment, in each worker."""
    logging.basicConfig(level=os.environ.get("SHAPEDB_LOG_LEVEL", "INFO").upper(),
                        format="%(asctime)s %(levelname)s %(name)s [%(process)d] %(message)s")
    return create_app(Settings())
