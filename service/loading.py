"""How a worker comes to serve a database: at start-up, on an admin load, and by
following the pointer file that an admin load writes for the other workers.

Every load goes through :func:`load` (:func:`service.state.load_database` and the
metrics); an admin load also publishes the new database in the pointer file
``db_root/.shapedb-current`` (:func:`admin_load`), which every worker's
:func:`poll_pointer` follows (docs/api.md, "Admin: hot swap"). The same loop
watches the served database's files and clears the reader-table slots of dead
processes (:func:`watch_files`; docs/api.md, "The files under a running
server").
"""

from __future__ import annotations

import asyncio
import logging
import os
import threading
import time

import anyio

from service.errors import DatabaseRefused, LoadConflict
from service.metrics import Metrics
from service.settings import Settings
from service.state import (
    DatabaseState,
    LoadedDatabase,
    LoadStatus,
    load_database,
    pointer_signature,
    read_pointer,
    write_pointer,
)

log = logging.getLogger("shapedb.service")


def pointer_target(settings: Settings) -> tuple[str, str | None] | None:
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


def load(state: DatabaseState, settings: Settings, metrics: Metrics, path, *, source: str, verify: bool,
         expect_version: str | None = None, lock_held: bool = False) -> LoadedDatabase:
    """:func:`service.state.load_database`, counted in ``metrics`` (a refusal in
    ``load_failures``, the new database in the database gauges, its corrupt reads in
    ``data_corrupt``)."""
    try:
        db = load_database(state, path, settings.max_readers, source=source, verify=verify,
                           expect_version=expect_version, lock_held=lock_held)
    except DatabaseRefused:
        metrics.load_failures.inc()
        raise
    db.on_corrupt = metrics.data_corrupt.inc
    metrics.set_database(db)
    return db


def _load_and_publish(state: DatabaseState, settings: Settings, metrics: Metrics, path) -> LoadedDatabase:
    """Verify and load ``path`` (load lock held), then point the other workers at it."""
    db = load(state, settings, metrics, path, source="admin", verify=True, lock_held=True)
    if settings.pointer_path is not None:
        try:
            write_pointer(settings.pointer_path, db.path, db.version)
            state.pointer_seen = pointer_signature(settings.pointer_path)
        except OSError as exc:
            log.error("cannot write the pointer file %s: %s", settings.pointer_path, exc)
            state.status.error = {"code": "pointer_write_failed", "message": str(exc)}
    return db


def admin_load(state: DatabaseState, settings: Settings, metrics: Metrics, path, wait: bool) -> None:
    """The admin load of ``path`` (already resolved under db_root): verified, swapped in,
    published in the pointer file. ``wait``: done when this returns (or raises the refusal);
    otherwise started in a background thread, its outcome in ``state.status``.

    Raises
    ------
    LoadConflict when another load runs; with ``wait``, what :func:`load` raises.
    """
    if not state.load_lock.acquire(blocking=False):
        raise LoadConflict("another database load is in progress")
    if wait:
        _load_and_publish(state, settings, metrics, path)
        return

    def background():
        try:
            _load_and_publish(state, settings, metrics, path)
        except Exception:  # noqa: BLE001 - the outcome is in the status
            log.exception("background load of %s failed", path)

    state.status = LoadStatus("loading", str(path), None, time.time(), None, None, "admin")
    try:
        threading.Thread(target=background, name="shapedb-load", daemon=True).start()
    except BaseException:
        state.load_lock.release()
        raise


async def load_async(state: DatabaseState, settings: Settings, metrics: Metrics, path: str,
                     version: str | None, source: str) -> LoadedDatabase | None:
    """:func:`load` of a start-up or pointer target (not verified again: the admin worker
    did; its manifest checksum must be ``version``), in a worker thread.

    A refused database gives None: the worker keeps what it served, or, at start-up (a worker
    that uvicorn restarted after a fault included), comes up without a database and answers
    503 ``database_unavailable`` with the refusal until a load succeeds (``state.status``
    holds it). Raises LoadConflict (another load runs, or the old environment drains).
    """
    try:
        return await anyio.to_thread.run_sync(
            lambda: load(state, settings, metrics, path, source=source, verify=False, expect_version=version))
    except DatabaseRefused as exc:
        log.error("worker %d: %s load refused: %s", os.getpid(), source, exc)
        return None


def watch_files(state: DatabaseState) -> None:
    """One look at the served database: its files (:meth:`LoadedDatabase.watch`) and the
    reader table (slots of dead processes cleared, :meth:`DatabaseReader.clear_stale_readers`)."""
    with state.lease() as db:
        if db is None:
            return
        db.watch()
        cleared = db.reader.clear_stale_readers()
        if cleared:
            log.warning("worker %d: cleared %d reader-table slots of dead processes in %s", os.getpid(), cleared,
                        db.path)


async def poll_pointer(state: DatabaseState, settings: Settings, metrics: Metrics) -> None:
    """Every ``poll_interval`` s: :func:`watch_files`, then follow the pointer file (stat it;
    load and swap when it changes from ``state.pointer_seen``). A pointer naming the served path
    and version is loaded again when the served database's files changed (``files.state`` not
    ``ok``): so every worker follows an admin load of a directory restored after a fault."""
    if settings.pointer_path is not None:
        state.pointer_seen = pointer_signature(settings.pointer_path)
    while True:
        await asyncio.sleep(settings.poll_interval)
        try:
            watch_files(state)
        except Exception:  # noqa: BLE001 - the poller must survive anything
            log.exception("worker %d: the watch of the database files failed", os.getpid())
        if settings.pointer_path is None:
            continue
        sig = pointer_signature(settings.pointer_path)
        if sig is None or sig == state.pointer_seen:
            continue
        target = pointer_target(settings)
        if target is None:
            state.pointer_seen = sig
            continue
        path, version = target
        cur = state.current
        if (cur is not None and cur.path == path and (version is None or version == cur.version)
                and cur.files.state == "ok"):
            state.pointer_seen = sig
            continue
        try:
            await load_async(state, settings, metrics, path, version, "pointer")
            state.pointer_seen = sig
        except LoadConflict:
            pass  # another load runs, or the old env is still draining: retry next tick
        except Exception:  # noqa: BLE001 - the poller must survive anything
            state.pointer_seen = sig
            log.exception("worker %d: pointer load failed", os.getpid())
