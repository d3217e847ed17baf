"""Read-only access to a database (docs/database.md).

One ``DatabaseReader`` per process and database: LMDB environments must not
be opened twice in a process nor used across ``fork``. Read transactions are
short (one record); the service closes a reader only after its last request
has finished (the service's ``LoadedDatabase``).
"""

import hashlib
import os

import lmdb
import msgpack

from store import layout
from store.errors import (
    CorruptDatabaseError,
    DatabaseError,
    EntryNotFoundError,
    IncompleteDatabaseError,
    PayloadCorruptError,
    UnsupportedFormatError,
)

_DECODE_ERRORS = (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError, TypeError)
"""What msgpack raises for bytes that are not one well-formed record."""


def _unpack(raw, what):
    try:
        return layout.unpack(raw)
    except _DECODE_ERRORS as exc:
        raise CorruptDatabaseError(f"{what} does not decode: {exc}") from None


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
    max_readers : int, concurrent read transactions (threads) allowed
    require_complete : bool, refuse a database whose manifest is not complete
    """

    def __init__(self, path, max_readers=126, require_complete=True):
        self.path = os.path.abspath(path)
        if not os.path.isfile(os.path.join(self.path, "data.mdb")):
            raise DatabaseError(f"{self.path} is not a shapedb database (no data.mdb)")
        try:
            self.env = lmdb.open(self.path, readonly=True, lock=True, max_dbs=layout.MAX_DBS,
                                 max_readers=max_readers, readahead=False, subdir=True, create=False)
        except lmdb.Error as exc:
            raise DatabaseError(f"cannot open {self.path}: {exc}") from None
        try:
            self._dbs = {name: self.env.open_db(name, create=False) for name in layout.ALL_DBS}
            self._manifest = self._read_manifest()
        except lmdb.Error as exc:
            self.env.close()
            raise CorruptDatabaseError(f"{self.path}: missing sub-database: {exc}") from None
        except DatabaseError:
            self.env.close()
            raise
        if require_complete and not self._manifest.get("complete"):
            self.env.close()
            raise IncompleteDatabaseError(f"{self.path}: the build has not finished (manifest not complete)")

    def _read_manifest(self):
        with self.env.begin(db=self._dbs[layout.DB_MANIFEST]) as txn:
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

    def _get(self, db, entry_id):
        with self.env.begin(db=self._dbs[db], buffers=False) as txn:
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
        except _DECODE_ERRORS:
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
        with self.env.begin(buffers=True) as txn:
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

    def iter_descriptors(self):
        """Yield (entry_id, descriptor record dict) in id order, reading no payload."""
        with self.env.begin(db=self._dbs[layout.DB_DESCRIPTORS], buffers=True) as txn:
            for key, value in txn.cursor():
                yield layout.decode_id(key), _unpack(value, f"descriptors {layout.decode_id(key)}")

    def iter_failures(self):
        with self.env.begin(db=self._dbs[layout.DB_FAILURES]) as txn:
            for key, value in txn.cursor():
                yield layout.decode_id(key), _unpack(value, "a failure record")

    def db_bytes(self, name):
        """Bytes of pages held by one sub-database (on disk)."""
        with self.env.begin() as txn:
            st = txn.stat(self._dbs[name])
        return st["psize"] * (st["branch_pages"] + st["leaf_pages"] + st["overflow_pages"])

    def count(self, name):
        with self.env.begin() as txn:
            return txn.stat(self._dbs[name])["entries"]

    def checksum(self):
        """Recompute the content checksum (docs/database.md)."""
        with self.env.begin(buffers=True) as txn:
            return layout.content_checksum(txn, self._dbs)

    def verify(self):
        """Check checksum and structure; returns a list of problems (empty when sound)."""
        problems = []
        m = self._manifest
        with self.env.begin(buffers=True) as txn:
            keys = {}
            for name in layout.CHECKSUMMED:
                keys[name] = set()
                for key, value in txn.cursor(db=self._dbs[name]):
                    keys[name].add(bytes(key))
                    try:
                        rec = layout.unpack(value)
                    except _DECODE_ERRORS:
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
        return problems
