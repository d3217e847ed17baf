"""The loaded database: reader + in-RAM indexes per descriptor variant, and its hot swap.

A :class:`LoadedDatabase` holds one read-only :class:`DatabaseReader` (one LMDB
environment, opened in the worker process, never across fork) and the search
indexes of every variant of the manifest. Requests take a *lease* on the
current database (:meth:`DatabaseState.lease`): a reference count. A swap
replaces the current database atomically under a lock; the old one is
*retired* and its LMDB environment is closed when its last lease is released,
so requests in flight finish on the old database and new ones see the new.

A database also watches its files (:meth:`LoadedDatabase.watch`, the store's
:class:`store.reader.FileCheck`): once its data.mdb changed in place it is
*lost* and every read of it answers 503 ``database_unavailable``; a file only
deleted, moved or replaced keeps being served, reported as degraded
(docs/api.md, "The files under a running server").

The indexes themselves are built by :func:`service.indexes.build_indexes`.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from dataclasses import dataclass, field

from service import fastpath
from service.errors import DatabaseRefused, DatabaseUnavailable, LoadConflict
from service.indexes import VariantIndex, indexes_of
from store import DatabaseReader, layout
from store.columns import read_arrays
from store.errors import CorruptDatabaseError, DatabaseError, PayloadCorruptError
from store.reader import FILES_OK, FileCheck
from store.verify import verify_database

DRAIN_SECONDS = 10.0
"""Longest wait for the requests in flight on a database whose lock file a reload of the same
directory shares (LMDB: one environment per file and process) before the load gives up (409)."""

log = logging.getLogger("shapedb.service")


class LoadedDatabase:
    """One open database and its indexes, reference-counted by leases."""

    def __init__(self, path, max_readers: int, verify: bool = False, expect_version: str | None = None):
        t0 = time.perf_counter()
        self.path = os.path.realpath(path)
        self.reader = DatabaseReader(self.path, max_readers=max_readers)
        try:
            m = self.reader.manifest
            if expect_version is not None and m.get("checksum") != expect_version:
                raise CorruptDatabaseError(
                    f"{self.path}: manifest checksum {m.get('checksum')} is not the expected {expect_version}")
            if verify:  # in a child process: its own environment reads ahead, and garbled pages cannot crash
                problems = verify_database(self.path, precheck=False)  # this worker (store/verify.py)
                if problems:
                    raise CorruptDatabaseError(f"{self.path} failed verification: " + "; ".join(problems[:5]))
            row_ids, arrays, self.index_source = read_arrays(self.reader)
            if self.index_source.unusable:
                log.warning("database %s: its stored columns are not used (%s); the indexes are built from "
                            "its records", self.path, self.index_source.why)
            self.indexes = indexes_of(self.path, row_ids, arrays)
            del arrays
            self.payload_disk_bytes = self.reader.db_bytes(layout.DB_PAYLOADS)
        except BaseException:
            self.reader.close()
            raise
        self.manifest = m
        self.name = str(m.get("name"))
        self.version = str(m.get("checksum"))
        #: ``{"name", "version"}`` of every match response (built once; not to be mutated).
        self.ref = {"name": self.name, "version": self.version}
        self.grid = int(m.get("grid"))
        self.entries = int(len(next(iter(self.indexes.values())).row_ids))
        #: The compiled path of msgpack descriptor queries (service/fastpath).
        self.fast = fastpath.build(self)
        self.load_seconds = time.perf_counter() - t0
        self.loaded_at = time.time()
        self._refs = 0
        self._retired = False
        self._closed = False
        self._lock = threading.Lock()
        #: Entry ids whose payload failed its checksum in this process (readiness: degraded).
        self.corrupt_entries: set[int] = set()
        #: Called with each corrupt read (the metrics' counter; set by service.loading).
        self.on_corrupt = None
        #: The last :meth:`watch` of the files (a FileCheck).
        self.files: FileCheck = FILES_OK
        self._lost_logged = False
        # From now on a read of a map found unsafe answers 503 (during the load: the refusal).
        self.reader.unsafe_error = self._unavailable

    # ------------------------------------------------------------ the files

    @property
    def lost(self) -> FileCheck | None:
        """The unsound FileCheck that made this database refuse its reads, or None."""
        return self.reader.lost

    def watch(self) -> FileCheck:
        """Check the files now (:meth:`store.DatabaseReader.check_files`: a few stat calls),
        keep the result in :attr:`files`, log a change once; the result."""
        check = self.reader.check_files()
        if check != self.files:
            self.files = check
            if not check.sound:
                self._log_lost(check)
            elif check.state != "ok":
                log.warning("database %s (%s): %s; load a database to replace it", self.path, self.version,
                            check.message)
        return check

    def _log_lost(self, check: FileCheck) -> None:
        with self._lock:
            first, self._lost_logged = not self._lost_logged, True
        if first:
            log.error("database %s (%s): %s; its reads answer 503 database_unavailable until a database is "
                      "loaded", self.path, self.version, check.message)

    def _unavailable(self, check: FileCheck) -> DatabaseUnavailable:
        """The error of a read refused by the reader's file check (logged once)."""
        self.files = check
        self._log_lost(check)
        return self.unavailable_error()

    def unavailable_error(self) -> DatabaseUnavailable:
        """The 503 of every request to this database once it is lost."""
        lost = self.lost
        return DatabaseUnavailable(f"database {self.name} is unavailable: {lost.message if lost else 'lost'}; "
                                   "load a sound database (POST /v1/admin/databases/load)")

    def with_payload(self, entry_id: int, use):
        """:meth:`store.DatabaseReader.with_payload`, checked: a payload that fails its checksum
        is recorded (:attr:`corrupt_entries`, ``on_corrupt``, one log line per entry) and its
        PayloadCorruptError (``data_corrupt``) raised."""
        try:
            return self.reader.with_payload(entry_id, use)
        except PayloadCorruptError as exc:
            self._record_corrupt(exc)
            raise

    def payload_bytes(self, entry_id: int) -> bytes:
        """The checked payload blob (bytes) of an entry (:meth:`with_payload`)."""
        return self.with_payload(entry_id, bytes)

    def _record_corrupt(self, exc: PayloadCorruptError) -> None:
        with self._lock:
            first = exc.entry_id not in self.corrupt_entries
            self.corrupt_entries.add(exc.entry_id)
        if first:
            log.error("database %s (%s): %s; serving the other entries", self.path, self.version, exc)
        if self.on_corrupt is not None:
            self.on_corrupt()

    def variant(self, kind: str, occupancy: str) -> VariantIndex | None:
        """The index that answers descriptors of ``kind``/``occupancy`` (moments: any occupancy)."""
        v = self.indexes.get(f"{kind}/{occupancy}")
        if v is None and kind == "moment":  # moments do not depend on the occupancy rule
            v = next((x for x in self.indexes.values() if x.kind == "moment"), None)
        return v

    @property
    def descriptor_ram_bytes(self) -> int:
        """Bytes held in RAM by the indexes (shared row-id and genus arrays counted once)."""
        seen, total = set(), 0
        for vi in self.indexes.values():
            total += vi.index.nbytes
            for arr in (vi.row_ids, vi.genus):
                if arr is not None and id(arr) not in seen:
                    seen.add(id(arr))
                    total += arr.nbytes
        return int(total)

    @property
    def etag_prefix(self) -> str:
        return self.version.split(":", 1)[-1][:16]

    @property
    def closed(self) -> bool:
        return self._closed

    def _acquire(self) -> bool:
        with self._lock:
            if self._retired:
                return False
            self._refs += 1
            return True

    def _release(self) -> None:
        with self._lock:
            self._refs -= 1
            close = self._retired and self._refs == 0 and not self._closed
            if close:
                self._closed = True
        if close:
            self._close()

    def retire(self) -> None:
        """No new lease; close the environment once the last one is released."""
        with self._lock:
            self._retired = True
            close = self._refs == 0 and not self._closed
            if close:
                self._closed = True
        if close:
            self._close()

    def _close(self) -> None:
        log.info("closing database %s (%s)", self.path, self.version)
        self.reader.close()


@dataclass
class LoadStatus:
    """The last load of this worker (admin route or pointer file)."""

    state: str = "idle"  # idle | loading | done | failed
    path: str | None = None
    version: str | None = None
    started: float | None = None
    finished: float | None = None
    error: dict | None = None
    source: str | None = None  # "startup" | "admin" | "pointer"

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class Lease:
    """``with state.lease() as db``: the current database (or None), held until the block exits.

    A class rather than a generator context manager: it is taken once per request.
    """

    __slots__ = ("_state", "_db")

    def __init__(self, state: DatabaseState) -> None:
        self._state = state
        self._db = None

    def __enter__(self) -> LoadedDatabase | None:
        self._db = self._state._get()
        return self._db

    def __exit__(self, *exc) -> None:
        db, self._db = self._db, None
        if db is not None:
            db._release()


@dataclass
class DatabaseState:
    """The current database of this worker and the swap protocol."""

    current: LoadedDatabase | None = None
    swaps: int = 0
    status: LoadStatus = field(default_factory=LoadStatus)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _open: list = field(default_factory=list)  # the LoadedDatabases not yet closed
    load_lock: threading.Lock = field(default_factory=threading.Lock)
    #: The pointer file's signature (:func:`pointer_signature`) this worker has acted on: set by its
    #: poller and by its own admin loads, so that a worker does not act again on its own write.
    pointer_seen: tuple | None = None

    def _get(self) -> LoadedDatabase | None:
        while True:
            # One attribute read (atomic): swap() publishes the new database
            # before it retires the old one, so a reader that took the old one
            # either acquires it before the retire (and the close waits for
            # it) or fails to, and reads again.
            db = self.current
            if db is None or db._acquire():
                return db

    def lease(self) -> Lease:
        """The current database, held until the block exits (``None`` if none is loaded)."""
        return Lease(self)

    def swap(self, new: LoadedDatabase) -> LoadedDatabase | None:
        """Make ``new`` current; the old one closes after its last lease."""
        with self._lock:
            old, self.current = self.current, new
            if new not in self._open:
                self._open.append(new)
            self.swaps += 1
        if old is not None and old is not new:
            old.retire()
        self._forget_closed()
        return old

    def is_open(self, path: str) -> bool:
        """Whether this process still has an environment open on the lock file of ``path``
        (its ``lock.mdb``: LMDB's locks are per process and file, so two environments on one
        lock file must not coexist; a directory replaced by another has another lock file)."""
        return self.open_on(path) is not None

    def open_on(self, path: str) -> LoadedDatabase | None:
        """The database still open here on the lock file of ``path``, or None."""
        self._forget_closed()
        try:
            st = os.stat(os.path.join(path, "lock.mdb"))
        except OSError:
            return None
        with self._lock:
            return next((db for db in self._open if db.reader.lock_id == (st.st_dev, st.st_ino)), None)

    def _forget_closed(self) -> None:
        with self._lock:
            self._open[:] = [db for db in self._open if not db.closed]

    def drain(self, db: LoadedDatabase, seconds: float = DRAIN_SECONDS) -> bool:
        """Stop serving ``db`` (the current database, or a retired one) and wait up to
        ``seconds`` for its last lease; whether it closed."""
        with self._lock:
            if self.current is db:
                self.current = None
        db.retire()
        deadline = time.monotonic() + seconds
        while not db.closed and time.monotonic() < deadline:
            time.sleep(0.01)
        self._forget_closed()
        return db.closed

    def close(self) -> None:
        with self._lock:
            db, self.current = self.current, None
        if db is not None:
            db.retire()


# ------------------------------------------------------------------ loading

def load_database(state: DatabaseState, path, max_readers: int, *, source: str, verify: bool,
                  expect_version: str | None = None, lock_held: bool = False) -> LoadedDatabase:
    """Open, (verify,) index and swap in the database at ``path``; one load at a time.

    Raises
    ------
    service.errors.LoadConflict when another load runs or ``path`` is still open here,
    service.errors.DatabaseRefused when the database does not open, verify or index.
    """
    if not lock_held and not state.load_lock.acquire(blocking=False):
        raise LoadConflict("another database load is in progress")
    try:
        path = os.path.realpath(path)
        cur = state.current
        if (cur is not None and cur.path == path and (expect_version is None or cur.version == expect_version)
                and cur.watch().state == "ok"):
            state.status = LoadStatus("done", path, cur.version, time.time(), time.time(), None, source)
            return cur
        _make_room(state, path)
        state.status = LoadStatus("loading", path, None, time.time(), None, None, source)
        try:
            db = LoadedDatabase(path, max_readers, verify=verify, expect_version=expect_version)
        except (DatabaseError, OSError, ValueError) as exc:
            code = getattr(exc, "code", "database_error")
            state.status = LoadStatus("failed", path, None, state.status.started, time.time(),
                                      {"code": code, "message": str(exc)}, source)
            log.warning("database %s refused: %s", path, exc)
            raise DatabaseRefused(f"{code}: {exc}") from None
        state.swap(db)
        state.status = LoadStatus("done", path, db.version, state.status.started, time.time(), None, source)
        log.info("serving %s (%s, %d entries, loaded in %.2f s)", path, db.version, db.entries, db.load_seconds)
        return db
    finally:
        state.load_lock.release()


def _make_room(state: DatabaseState, path: str) -> None:
    """Close the database open here on the lock file of ``path`` when it is the current one and
    its files changed (the directory is being reloaded after a fault): its requests in flight
    finish first (:meth:`DatabaseState.drain`), and meanwhile requests answer 503.

    Raises
    ------
    LoadConflict when another database holds that lock file, or the drain times out.
    """
    held = state.open_on(path)
    if held is None:
        return
    if held is not state.current or held.watch().state == "ok":
        raise LoadConflict(f"{path} is still open for requests in flight; retry shortly")
    log.warning("database %s (%s): closing it to reload %s (%s)", held.path, held.version, path, held.files.state)
    if not state.drain(held):
        raise LoadConflict(f"{path}: requests in flight still hold the database it replaces; retry shortly")


def pointer_signature(pointer) -> tuple | None:
    """What changes when the pointer file is replaced (None if absent)."""
    try:
        st = os.stat(pointer)
    except OSError:
        return None
    return (st.st_ino, st.st_mtime_ns, st.st_size)


def read_pointer(pointer) -> dict | None:
    try:
        with open(pointer, "rb") as fh:
            obj = json.loads(fh.read())
    except (OSError, ValueError):
        return None
    if not isinstance(obj, dict) or not isinstance(obj.get("path"), str):
        return None
    return obj


def write_pointer(pointer, path: str, version: str | None) -> None:
    """Atomically point every worker at ``path`` (write a temporary file, then os.replace)."""
    pointer = os.fspath(pointer)
    tmp = f"{pointer}.tmp-{os.getpid()}-{threading.get_ident()}"
    body = json.dumps({"path": os.path.realpath(path), "version": version, "written": time.time()}).encode()
    with open(tmp, "wb") as fh:
        fh.write(body)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, pointer)
