"""The app factory. Nothing is loaded at import time.

``create_app(settings)`` returns a FastAPI app whose lifespan, run in each
worker process after fork/spawn, opens the database (one read-only LMDB
environment per process), loads every descriptor into the in-RAM indexes and
starts the poll loop: the watch of the database files and LMDB's reader table
(always), and the pointer file that makes every worker follow admin loads
(with a ``db_root``).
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
from service.handlers import LastResortMiddleware, install_handlers
from service.loading import load_async, pointer_target, poll_pointer
from service.metrics import Metrics, MetricsMiddleware
from service.routers import BENCH_ROUTER, ROUTERS
from service.routers.ui import mount_ui
from service.settings import Settings
from service.state import DatabaseState

log = logging.getLogger("shapedb.service")


def add_routes(app: FastAPI, settings: Settings) -> None:
    """Include the resource routers, preceded by the benchmark's baselines when
    ``settings.bench_routes`` enables them (ahead of /v1/match, so that a baseline
    is never routed at more cost than the query it is compared with); then the web
    console's static files at ``/ui`` unless ``settings.ui`` is off."""
    for router in ((BENCH_ROUTER,) if settings.bench_routes else ()) + ROUTERS:
        app.include_router(router)
    if settings.ui:
        mount_ui(app)


def create_app(settings: Settings | None = None) -> FastAPI:
    """A new app; the database is loaded by its lifespan, in the serving process."""
    settings = settings if settings is not None else Settings()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.threads
        state = app.state.db = DatabaseState()
        metrics: Metrics = app.state.metrics
        target = pointer_target(settings)
        if target is None and settings.db is not None:
            target = (str(settings.db), None)
        if target is not None:
            await load_async(state, settings, metrics, target[0], target[1], "startup")
        else:
            log.warning("no database configured: not ready until an admin load")
        poller = asyncio.create_task(poll_pointer(state, settings, metrics))
        try:
            yield
        finally:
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
