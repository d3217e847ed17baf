"""FastAPI dependencies, as ``Annotated`` aliases, all in this module.

All are ``async``: FastAPI runs a sync dependency in the threadpool, a thread
hop per dependency per request for what is an attribute read.
"""

from __future__ import annotations

import hmac
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Path, Request
from pydantic import BeforeValidator

from service.errors import AdminDisabled, DatabaseUnavailable, Forbidden, NotReady, Unauthorized
from service.metrics import Metrics
from service.settings import Settings
from service.state import DatabaseState, LoadedDatabase, LoadStatus


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_state(request: Request) -> DatabaseState:
    return request.app.state.db


async def get_metrics(request: Request) -> Metrics:
    return request.app.state.metrics


def require_loaded(db: LoadedDatabase | None, status: LoadStatus | None = None) -> LoadedDatabase:
    """``db``, the current database (of a lease or of ``DatabaseState.current``), or the 503
    that every route reading the database answers without one: :class:`NotReady` before a
    database is loaded; :class:`DatabaseUnavailable` when ``db`` is lost (its data.mdb changed
    in place) or when the last load (``status``, the state's) was refused, with the reason."""
    if db is None:
        if status is not None and status.state == "failed" and status.error is not None:
            raise DatabaseUnavailable(f"no database is loaded: {status.path} was refused "
                                      f"({status.error.get('code')}: {status.error.get('message')}); "
                                      "load a sound database (POST /v1/admin/databases/load)")
        raise NotReady("no database is loaded yet")
    if db.lost is not None:
        raise db.unavailable_error()
    return db


async def lease_db(request: Request) -> AsyncIterator[LoadedDatabase]:
    """The current database, leased for the whole request (503 if none is loaded).

    An async generator, so the lease is taken and released on the event loop
    (no threadpool hop); the reference count keeps the LMDB environment open
    until the handler has finished, even if a swap happens meanwhile.
    """
    state = request.app.state.db
    with state.lease() as db:
        yield require_loaded(db, state.status)


@dataclass(frozen=True)
class Ctx:
    """What a hot route needs, resolved as ONE dependency (each FastAPI dependency costs
    tens of microseconds per request): the leased database, the settings, the metrics."""

    db: LoadedDatabase
    settings: Settings
    metrics: Metrics


async def lease_ctx(request: Request) -> AsyncIterator[Ctx]:
    state = request.app.state
    with state.db.lease() as db:
        yield Ctx(require_loaded(db, state.db.status), state.settings, state.metrics)


async def require_admin(request: Request) -> None:
    """Bearer-token check of the admin routes.

    No token configured: the routes do not exist (404). Missing or malformed
    header: 401. Wrong token: 403. Compared with ``hmac.compare_digest``.
    """
    settings: Settings = request.app.state.settings
    if settings.admin_token is None:
        raise AdminDisabled("not found")
    header = request.headers.get("authorization", "")
    scheme, _, token = header.partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise Unauthorized("admin routes need 'Authorization: Bearer <token>'")
    given = token.strip().encode("latin-1")
    expected = settings.admin_token.get_secret_value().encode("utf-8")
    if not hmac.compare_digest(given, expected):
        raise Forbidden("wrong admin token")


SettingsDep = Annotated[Settings, Depends(get_settings)]
StateDep = Annotated[DatabaseState, Depends(get_state)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]
DbDep = Annotated[LoadedDatabase, Depends(lease_db)]
CtxDep = Annotated[Ctx, Depends(lease_ctx)]
AdminDep = Annotated[None, Depends(require_admin)]


def _decimal_id(value):
    """An entry id in a path is written in decimal digits only: ``7``, not ``+7``, ``7.0``
    or ``1e3`` (which the lax int parsing of path parameters would also read as integers),
    so that one entry has one URL."""
    if isinstance(value, str) and not (value.isascii() and value.isdigit()):
        raise ValueError("an entry id is written in decimal digits")
    return value


EntryId = Annotated[int, BeforeValidator(_decimal_id),
                    Path(ge=0, le=2**63 - 1, description="entry id of the database (decimal digits)")]
