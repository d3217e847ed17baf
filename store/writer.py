"""The single LMDB writer of a build (docs/database.md).

* Every entry's three records (meta, descriptors, payloads), or its failure
  record, go in ONE write transaction: after ``kill -9`` at any moment the
  database holds whole entries only (LMDB commits are atomic and, with the
  default ``sync=True``, durable).
* The manifest is written with ``complete: false`` when the build starts and
  rewritten with ``complete: true``, the counts, the content checksum and the
  report when it ends.
* At the end the descriptors are also written in column form (the ``columns``
  sub-database, store/columns.py), keyed to the content checksum, so that a
  reader builds its indexes from a few large values instead of every record.
* Resuming: the manifest holds the build key (the builder's ``build_key``).
  Reopening with the same key skips the ids already present in ``meta`` or
  ``failures``; another key is refused with a message saying what to do.
  Reopening a complete database leaves its records untouched, and ``manifest``
  is the stored final one (:meth:`DatabaseWriter.write_columns` adds the
  columns to a complete database that lacks them).
* A write the disk refuses (ENOSPC, EIO, ...) aborts its transaction, so the
  entries committed before it stay; it raises :class:`WriterError` naming the
  errno and the space left, and a rerun of the same build resumes.
"""

from __future__ import annotations

import errno
import os
import time
from contextlib import contextmanager

import lmdb

from store import columns, layout
from store.errors import BuildMismatchError, WriterError

FULL_DISK_BYTES = 1 << 20
"""Free space (bytes) below which a refused write is reported as a full disk (an entry is ~0.2 MiB)."""

_ERRNO_OF_MESSAGE = {os.strerror(code): code for code in errno.errorcode}
"""errno by its strerror text: py-lmdb's ``lmdb.Error`` carries only ``"mdb_call: <strerror>"``."""


def lmdb_errno(exc):
    """The errno (int) an ``lmdb.Error`` reports in its message, or None when it names none."""
    text = str(exc)
    for message in (text.rsplit(": ", 1)[-1], text):
        if message in _ERRNO_OF_MESSAGE:
            return _ERRNO_OF_MESSAGE[message]
    return None


def _errno_name(exc):
    code = lmdb_errno(exc)
    return f"{errno.errorcode[code]} ({os.strerror(code)})" if code is not None else f"{type(exc).__name__}: {exc}"


def _free_bytes(path):
    try:
        st = os.statvfs(path)
    except OSError:
        return None
    return st.f_bavail * st.f_frsize


@contextmanager
def disk_write(path, what):
    """Turn an ``lmdb.Error`` raised while writing ``what`` (str) to ``path`` into a WriterError
    naming the errno and the free space of the file system; its ``errno`` attribute is the errno or None.

    LMDB reports a short write (the usual form of a full disk) as EIO, so a disk with no room left
    is named as such whatever the errno.
    """
    try:
        yield
    except lmdb.Error as exc:
        code = lmdb_errno(exc)
        name = _errno_name(exc)
        free = _free_bytes(path)
        room = "" if free is None else f"; {free} bytes free on its file system"
        if free is not None and free < FULL_DISK_BYTES:
            room += " (the disk is full)"
        err = WriterError(f"cannot write {what} to {path}: {name}{room}. The entries committed before it are "
                          "kept: fix the disk and rerun the same command to resume")
        err.errno = code
        raise err from exc


class DatabaseWriter:
    """Open (create or resume) a database for writing.

    Parameters
    ----------
    path : str, the database directory (created if missing)
    manifest : dict, the initial manifest (docs/database.md), holding ``build_key`` and ``created``

    Raises
    ------
    BuildMismatchError if ``path`` holds a database with another build key.
    WriterError if the environment cannot be opened.

    Attributes
    ----------
    manifest : dict, the manifest as stored: the final one when ``was_complete``, else the initial one
    resumed : bool, whether ``path`` already held a database of this build key
    was_complete : bool, whether that database was complete (nothing is written then)
    """

    def __init__(self, path, manifest):
        self.path = os.path.abspath(path)
        os.makedirs(self.path, exist_ok=True)
        try:
            self.env = lmdb.open(self.path, map_size=layout.MAP_SIZE, max_dbs=layout.MAX_DBS, subdir=True,
                                 sync=True, metasync=True, readahead=False)
        except lmdb.Error as exc:
            raise WriterError(f"cannot open {self.path} for writing: {_errno_name(exc)}") from None
        try:
            with disk_write(self.path, "the sub-databases"):
                self.dbs = {name: self.env.open_db(name, create=True) for name in layout.ALL_DBS}
                self.columns_db = self.env.open_db(layout.DB_COLUMNS, create=True)
        except WriterError:
            self.env.close()
            raise
        with self.env.begin(db=self.dbs[layout.DB_MANIFEST]) as txn:
            raw = txn.get(layout.MANIFEST_KEY)
        old = layout.unpack(raw) if raw is not None else None
        if old is not None and old.get("build_key") != manifest["build_key"]:
            self.env.close()
            raise BuildMismatchError(
                f"{self.path} holds the database {old.get('name')!r} built with other options or another builder "
                f"version (builder {old.get('builder_version')}, preset {old.get('preset')!r}); "
                "rerun the same command to resume it, or choose another --out (or delete the directory)")
        self.resumed = old is not None
        self.was_complete = bool(old and old.get("complete"))
        if self.was_complete:
            self.manifest = old  # the stored final manifest: counts, checksum and report of the build
        else:
            if old is not None:
                manifest = dict(manifest, created=old.get("created", manifest["created"]))
            self.manifest = dict(manifest, complete=False)
            self._put_manifest(self.manifest)

    def _put_manifest(self, manifest):
        with disk_write(self.path, "the manifest"), self.env.begin(write=True) as txn:
            txn.put(layout.MANIFEST_KEY, layout.pack(manifest), db=self.dbs[layout.DB_MANIFEST])

    def done_ids(self):
        """Set of ids (int) already written to ``meta`` or ``failures``."""
        out = set()
        with self.env.begin() as txn:
            for name in (layout.DB_META, layout.DB_FAILURES):
                for key in txn.cursor(db=self.dbs[name]).iternext(keys=True, values=False):
                    out.add(layout.decode_id(key))
        return out

    def write(self, result):
        """Commit one TaskResult (entry or failure) in one transaction.

        Raises
        ------
        WriterError when the disk refuses the write (nothing of this result is kept then).
        """
        key = layout.encode_id(result.id)
        with disk_write(self.path, f"entry {result.id}"), self.env.begin(write=True) as txn:
            if result.ok:
                meta, descriptors, payload = result.records
                txn.put(key, meta, db=self.dbs[layout.DB_META])
                txn.put(key, descriptors, db=self.dbs[layout.DB_DESCRIPTORS])
                txn.put(key, payload, db=self.dbs[layout.DB_PAYLOADS])
                txn.delete(key, db=self.dbs[layout.DB_FAILURES])
            else:
                txn.put(key, result.failure, db=self.dbs[layout.DB_FAILURES])

    def iter_records(self, name):
        """Yield (id, decoded record) of a sub-database in id order."""
        with self.env.begin() as txn:
            for key, value in txn.cursor(db=self.dbs[name]):
                yield layout.decode_id(key), layout.unpack(value)

    def counts(self):
        """Entries in meta and failures (ints)."""
        with self.env.begin() as txn:
            return (txn.stat(self.dbs[layout.DB_META])["entries"], txn.stat(self.dbs[layout.DB_FAILURES])["entries"])

    def data_bytes(self):
        """Size of data.mdb on disk (bytes)."""
        return os.path.getsize(os.path.join(self.path, "data.mdb"))

    def finish(self, report, columns=True):
        """Write the columns (unless ``columns`` is False), then the final manifest (complete,
        counts, checksum, report), and return the manifest.

        Raises CorruptDatabaseError, naming the entry, when a descriptor record is malformed
        (the columns cannot be derived; the manifest stays incomplete), WriterError on a refused write.
        """
        entries, failures = self.counts()
        with self.env.begin() as txn:
            checksum = layout.content_checksum(txn, self.dbs)
        if columns:
            self._put_columns(checksum)
        manifest = dict(self.manifest, complete=True, completed=layout.utc_now(), entries=entries, failures=failures,
                        checksum=checksum, report=report)
        self._put_manifest(manifest)
        with disk_write(self.path, "the final sync"):
            self.env.sync(True)
        self.manifest = manifest
        return manifest

    def columns_current(self):
        """Whether the stored columns are those of the stored records (bool): a header derived
        from the manifest's content checksum."""
        with self.env.begin(db=self.columns_db) as txn:
            return columns.is_current(columns.decode_header(txn.get(columns.COLUMNS_HEADER)), self.manifest)

    def write_columns(self):
        """Write the columns of a complete database (one that was built before it had them);
        returns the seconds it took. Raises WriterError on a refused write, CorruptDatabaseError
        on a malformed record."""
        if not self.manifest.get("complete"):
            raise WriterError(f"{self.path}: the columns are written at the build's end; this build has not finished")
        return self._put_columns(self.manifest["checksum"])

    def _put_columns(self, checksum):
        """Replace the ``columns`` sub-database by the column form of the descriptor records, derived
        from the content of checksum ``checksum``, in one transaction; returns the seconds it took."""
        t0 = time.perf_counter()
        with self.env.begin() as txn:
            n = txn.stat(self.dbs[layout.DB_DESCRIPTORS])["entries"]
        ids, arrays = columns.arrays_from_records(self.path, self.manifest, n,
                                                  self.iter_records(layout.DB_DESCRIPTORS))
        with disk_write(self.path, "the columns"), self.env.begin(write=True, db=self.columns_db) as txn:
            txn.drop(self.columns_db, delete=False)
            for key, value in columns.column_records(ids, arrays, int(self.manifest["grid"]), checksum):
                txn.put(key, value)
        return time.perf_counter() - t0

    def close(self):
        self.env.close()
