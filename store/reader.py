"""Read-only access to a database (docs/database.md).

One ``DatabaseReader`` per process and database: LMDB environments must not
be opened twice in a process nor used across ``fork``. Read transactions are
short (one record); the service closes a reader only after its last request
has finished (the service's ``LoadedDatabase``).

The reader also watches the file it maps (docs/api.md, "The files under a
running server"). LMDB maps data.mdb: a file deleted or renamed away stays
mapped and intact, but one truncated in place makes a read past its new end
raise SIGBUS, and one rewritten in place changes the pages under the map.
So the reader keeps its own descriptor of data.mdb, refuses at open a file
shorter than the pages its meta page names, and checks that file with one
``fstat`` (size and mtime unchanged since the open) before every read
transaction; :meth:`DatabaseReader.check_files` also compares the path with
the mapped file.
"""

from __future__ import annotations

import hashlib
import os
import stat
from collections.abc import Callable
from contextlib import contextmanager
from typing import NamedTuple

import lmdb

from store import columns, layout
from store.errors import (
    CorruptDatabaseError,
    DatabaseError,
    EntryNotFoundError,
    IncompleteDatabaseError,
    PayloadCorruptError,
    UnsupportedFormatError,
)


def _unpack(raw, what):
    try:
        return layout.unpack(raw)
    except layout.DECODE_ERRORS as exc:
        raise CorruptDatabaseError(f"{what} does not decode: {exc}") from None


UNSOUND = ("truncated", "modified")
""":class:`FileCheck` states in which the map itself is unsafe to read (its reads are refused)."""


class FileCheck(NamedTuple):
    """The state of a reader's files (:meth:`DatabaseReader.check_files`).

    ``state`` is ``"ok"``; ``"deleted"``, ``"moved"``, ``"replaced"`` or
    ``"inaccessible"`` when the path no longer names the mapped data.mdb (the
    mapped file itself is intact: its reads stay sound); ``"truncated"`` or
    ``"modified"`` (:data:`UNSOUND`) when data.mdb changed in place (size or
    mtime): the map is unsafe and every read is refused. ``message`` says
    what was found (None when ``ok``).
    """

    state: str
    message: str | None = None

    @property
    def sound(self) -> bool:
        """Whether the mapped file is still the one opened (its reads are safe)."""
        return self.state not in UNSOUND


FILES_OK = FileCheck("ok")

_READERS_FULL = "LMDB's reader table is full, every slot held by a live process"


def _payload_problems(entry_id, meta, blob):
    """``shapedb verify``'s problems with one payload: its sha256 (always checked) and its CRC32
    (when the meta record has one). List of str."""
    out = []
    if hashlib.sha256(blob).hexdigest() != meta.get(layout.PAYLOAD_SHA256):
        out.append(f"payload {entry_id} does not match its sha256")
    if layout.PAYLOAD_CRC32 in meta and layout.payload_mismatch(meta, blob) is not None:
        out.append(f"payload {entry_id} does not match its crc32")
    return out


class DatabaseReader:
    """A read-only LMDB database.

    Parameters
    ----------
    path : str, the database directory
    max_readers : int, concurrent read transactions (threads) allowed; the
        reader table's size is set by the first process that opens the
        database (LMDB), the others share it
    require_complete : bool, refuse a database whose manifest is not complete
    readahead : bool, let the kernel read ahead of the pages faulted in: for one
        pass over the whole file (``verify``: 4x faster on a cold page cache, 2.3 s
        against 9.6 s for the 772 MiB ``paper``), not for serving, whose reads
        are random (LMDB's ``MDB_NORDAHEAD`` then; one environment per file and process)

    Attributes
    ----------
    unsafe_error : ``FileCheck -> Exception``, the error raised for a read of
        a map found unsafe (default: CorruptDatabaseError); the service sets
        its own (503 ``database_unavailable``)
    stale_readers_cleared : int, reader-table slots of dead processes this
        reader has cleared (``env.reader_check``)
    reader_slots : int, the size of the reader table (read at open)
    mapped_bytes : int, the bytes of data.mdb its pages occupy (read at open)
    lock_id : (st_dev, st_ino) of the lock.mdb this reader holds
    """

    def __init__(self, path, max_readers=126, require_complete=True, readahead=False):
        self.path = os.path.abspath(path)
        self.data_path = os.path.join(self.path, "data.mdb")
        try:
            regular = stat.S_ISREG(os.stat(self.data_path).st_mode)
        except FileNotFoundError:
            regular = False
        except OSError as exc:  # e.g. a directory its user may not search
            raise DatabaseError(f"cannot open {self.data_path}: {exc.strerror}") from None
        if not regular:
            raise DatabaseError(f"{self.path} is not a shapedb database (no data.mdb)")
        self.unsafe_error: Callable[[FileCheck], Exception] = lambda check: CorruptDatabaseError(check.message)
        self.stale_readers_cleared = 0
        self._lost: FileCheck | None = None
        try:
            # Opened before LMDB opens it: the same file, unless it changed in between (checked below).
            self._fd = os.open(self.data_path, os.O_RDONLY | os.O_CLOEXEC)
        except OSError as exc:
            raise DatabaseError(f"cannot open {self.data_path}: {exc.strerror}") from None
        try:
            self.env = lmdb.open(self.path, readonly=True, lock=True, max_dbs=layout.MAX_DBS,
                                 max_readers=max_readers, readahead=readahead, subdir=True, create=False)
        except lmdb.ReadersFullError as exc:  # py-lmdb's open runs a read transaction
            os.close(self._fd)
            raise DatabaseError(f"cannot open {self.path}: {_READERS_FULL}: {exc}") from None
        except lmdb.Error as exc:
            os.close(self._fd)
            raise DatabaseError(f"cannot open {self.path}: {exc}") from None
        try:
            self._opened = self._check_opened()
            self.lock_id = _file_id(os.path.join(self.path, "lock.mdb"))
            self.clear_stale_readers()
            self._dbs = {name: self.env.open_db(name, create=False) for name in layout.ALL_DBS}
            try:
                self._columns_db = self.env.open_db(layout.DB_COLUMNS, create=False)
            except lmdb.NotFoundError:  # optional (docs/database.md, "Columns")
                self._columns_db = None
            self._manifest = self._read_manifest()
        except lmdb.ReadersFullError as exc:
            self.close()
            raise DatabaseError(f"{self.path}: {_READERS_FULL}: {exc}") from None
        except lmdb.Error as exc:
            self.close()
            raise CorruptDatabaseError(f"{self.path}: missing sub-database: {exc}") from None
        except (DatabaseError, OSError):
            self.close()
            raise
        if require_complete and not self._manifest.get("complete"):
            self.close()
            raise IncompleteDatabaseError(f"{self.path}: the build has not finished (manifest not complete)")

    def _check_opened(self) -> os.stat_result:
        """The fstat of data.mdb as LMDB opened it, after checking that it holds every page its
        meta page names and that the path still names it. Reads nothing but the meta pages
        (which LMDB's open read already: the file holds them)."""
        st = os.fstat(self._fd)
        if _file_id(self.data_path) != (st.st_dev, st.st_ino):
            raise DatabaseError(f"{self.data_path} was replaced while it was being opened")
        info = self.env.info()
        self.mapped_bytes = (info["last_pgno"] + 1) * self.env.stat()["psize"]
        self.reader_slots = int(info["max_readers"])
        if st.st_size < self.mapped_bytes:
            raise CorruptDatabaseError(f"{self.data_path} holds {st.st_size} bytes but its pages need "
                                       f"{self.mapped_bytes}: the file is truncated")
        return st

    def _read_manifest(self):
        with self._begin(db=self._dbs[layout.DB_MANIFEST]) as txn:
            raw = txn.get(layout.MANIFEST_KEY)
        if raw is None:
            raise CorruptDatabaseError(f"{self.path}: no manifest")
        m = _unpack(raw, "the manifest")
        if not isinstance(m, dict):
            raise CorruptDatabaseError(f"{self.path}: the manifest is not a map")
        version = m.get("format_version")
        if version != layout.FORMAT_VERSION:
            hint = layout.FORMAT_HISTORY.get(version, "an unknown format")
            raise UnsupportedFormatError(
                f"{self.path}: database format {version!r} ({hint}); this reader reads format "
                f"{layout.FORMAT_VERSION} only: rebuild the database with `shapedb build`")
        return m

    @property
    def manifest(self):
        """The manifest (dict)."""
        return self._manifest

    def close(self):
        self.env.close()
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    # ------------------------------------------------------------ the files

    @property
    def lost(self) -> FileCheck | None:
        """The unsound :class:`FileCheck` that made this reader refuse its reads, or None."""
        return self._lost

    def _mapped_check(self) -> FileCheck | None:
        """The cheap check of every read: one fstat of the mapped data.mdb, its size and mtime
        against the open's. None when unchanged; else the unsound FileCheck, kept for good."""
        if self._lost is not None:
            return self._lost
        st = os.fstat(self._fd)
        opened = self._opened
        if st.st_size == opened.st_size and st.st_mtime_ns == opened.st_mtime_ns:
            return None
        if st.st_size < self.mapped_bytes:
            check = FileCheck("truncated", f"{self.data_path} was truncated to {st.st_size} bytes while served "
                                           f"(its pages need {self.mapped_bytes})")
        else:
            check = FileCheck("modified", f"{self.data_path} was written while served ({opened.st_size} -> "
                                          f"{st.st_size} bytes, mtime changed): its pages can no longer be trusted")
        self._lost = check
        return check

    def check_files(self) -> FileCheck:
        """The state of the files (:class:`FileCheck`): the mapped file's own check, then whether
        the path still names it. A few system calls; reads nothing of the map."""
        bad = self._mapped_check()
        if bad is not None:
            return bad
        st = os.fstat(self._fd)
        try:
            now = _file_id(self.data_path)
        except FileNotFoundError:
            if st.st_nlink == 0:
                return FileCheck("deleted", f"{self.data_path} was deleted; the open file is intact and still served")
            return FileCheck("moved", f"{self.data_path} no longer exists (the directory was moved or renamed); "
                                      "the open file is intact and still served")
        except OSError as exc:
            return FileCheck("inaccessible", f"cannot stat {self.data_path}: {exc.strerror}; the open file is "
                                             "intact and still served")
        if now != (st.st_dev, st.st_ino):
            return FileCheck("replaced", f"{self.data_path} is now another file; the open (former) file is "
                                         "intact and still served")
        return FILES_OK

    def clear_stale_readers(self) -> int:
        """Clear the reader-table slots of dead processes (``env.reader_check``, e.g. a worker
        killed with SIGKILL); how many (int)."""
        n = self.env.reader_check()
        self.stale_readers_cleared += n
        return n

    def _begin(self, **kw):
        """A read transaction (``env.begin(**kw)``) after the file check of :meth:`_mapped_check`
        (raises ``unsafe_error``); a full reader table is cleared of dead processes' slots
        and tried once more (then lmdb.ReadersFullError)."""
        bad = self._mapped_check()
        if bad is not None:
            raise self.unsafe_error(bad)
        try:
            return self.env.begin(**kw)
        except lmdb.ReadersFullError:
            self.clear_stale_readers()
            return self.env.begin(**kw)

    # ------------------------------------------------------------- records

    def _get(self, db, entry_id):
        with self._begin(db=self._dbs[db], buffers=False) as txn:
            raw = txn.get(layout.encode_id(entry_id))
        if raw is None:
            raise EntryNotFoundError(f"no entry {entry_id} in {self._manifest.get('name')}")
        return raw

    def _checked(self, txn, entry_id, view):
        """``view`` after checking it against the checksum of the entry's meta record (same ``txn``).

        Raises PayloadCorruptError on a mismatch or an undecodable meta record.
        """
        raw = txn.get(layout.encode_id(entry_id), db=self._dbs[layout.DB_META])
        try:
            meta = None if raw is None else layout.unpack(raw)
        except layout.DECODE_ERRORS:
            raise PayloadCorruptError(entry_id, f"payload {entry_id}: its meta record does not decode") from None
        why = "has no meta record" if meta is None else layout.payload_mismatch(meta, view)
        if why is not None:
            raise PayloadCorruptError(entry_id, f"payload {entry_id} {why}")
        return view

    def payload_bytes(self, entry_id, verify=True):
        """The raw msgpack payload blob (bytes) of an entry.

        ``verify``: check it against its meta record's checksum first
        (:func:`store.layout.payload_mismatch`); raises PayloadCorruptError.
        """
        return bytes(self.with_payload(entry_id, bytes, verify=verify))

    def with_payload(self, entry_id, use, verify=True):
        """``use(view)`` for the raw payload blob of an entry, and its result.

        ``view`` is a read-only memoryview into the LMDB map, valid during the
        call only (``use`` must copy what it keeps): the blob is not copied out
        of the map first. ``verify``: ``use`` sees only a blob that matches its
        meta record's checksum; else PayloadCorruptError.
        """
        with self._begin(buffers=True) as txn:
            view = txn.get(layout.encode_id(entry_id), db=self._dbs[layout.DB_PAYLOADS])
            if view is None:
                raise EntryNotFoundError(f"no entry {entry_id} in {self._manifest.get('name')}")
            if verify:
                self._checked(txn, entry_id, view)
            return use(view)

    def payload(self, entry_id):
        """The decoded payload (dict of typed-array maps), checked as :meth:`payload_bytes`."""
        return _unpack(self.payload_bytes(entry_id), f"payload {entry_id}")

    def meta(self, entry_id):
        """The decoded metadata (dict) of an entry."""
        return _unpack(self._get(layout.DB_META, entry_id), f"meta {entry_id}")

    @contextmanager
    def columns(self):
        """``key (bytes) -> memoryview | None``: lookups in the ``columns`` sub-database within one
        read transaction, for the ``with`` block (the views are valid inside it only); None when
        the database has no such sub-database (store/columns.py reads it)."""
        if self._columns_db is None:
            yield None
            return
        with self._begin(db=self._columns_db, buffers=True) as txn:
            yield txn.get

    def iter_descriptors(self):
        """Yield (entry_id, descriptor record dict) in id order, reading no payload."""
        with self._begin(db=self._dbs[layout.DB_DESCRIPTORS], buffers=True) as txn:
            for key, value in txn.cursor():
                yield layout.decode_id(key), _unpack(value, f"descriptors {layout.decode_id(key)}")

    def iter_failures(self):
        with self._begin(db=self._dbs[layout.DB_FAILURES]) as txn:
            for key, value in txn.cursor():
                yield layout.decode_id(key), _unpack(value, "a failure record")

    def db_bytes(self, name):
        """Bytes of pages held by one sub-database (on disk)."""
        with self._begin() as txn:
            st = txn.stat(self._dbs[name])
        return st["psize"] * (st["branch_pages"] + st["leaf_pages"] + st["overflow_pages"])

    def count(self, name):
        with self._begin() as txn:
            return txn.stat(self._dbs[name])["entries"]

    def checksum(self):
        """Recompute the content checksum (docs/database.md)."""
        with self._begin(buffers=True) as txn:
            return layout.content_checksum(txn, self._dbs)

    def verify(self):
        """Check checksum and structure; returns a list of problems (empty when sound)."""
        problems = []
        m = self._manifest
        with self._begin(buffers=True) as txn:
            keys = {}
            for name in layout.CHECKSUMMED:
                keys[name] = set()
                for key, value in txn.cursor(db=self._dbs[name]):
                    keys[name].add(bytes(key))
                    try:
                        rec = layout.unpack(value)
                    except layout.DECODE_ERRORS:
                        problems.append(f"{name.decode()} record {layout.decode_id(key)} does not decode")
                        continue
                    if name == layout.DB_META and isinstance(rec, dict):
                        payload = txn.get(bytes(key), db=self._dbs[layout.DB_PAYLOADS])
                        if payload is not None:
                            problems.extend(_payload_problems(layout.decode_id(key), rec, payload))
        for a in layout.CHECKSUMMED[1:]:
            if keys[a] != keys[layout.DB_META]:
                problems.append(f"{a.decode()} and meta hold different entry ids")
        if len(keys[layout.DB_META]) != m.get("entries"):
            problems.append(f"manifest says {m.get('entries')} entries, meta holds {len(keys[layout.DB_META])}")
        if m.get("complete"):
            got = self.checksum()
            if got != m.get("checksum"):
                problems.append(f"content checksum {got} differs from the manifest's {m.get('checksum')}")
        else:
            problems.append("the manifest is not complete: the build has not finished")
        if not problems:
            problems.extend(columns.problems(self))
        return problems


def _file_id(path) -> tuple[int, int]:
    """``(st_dev, st_ino)`` of ``path`` (raises OSError)."""
    st = os.stat(path)
    return st.st_dev, st.st_ino
