"""Layout of a database (docs/database.md): sub-database names, keys, records, checksum."""

import datetime
import hashlib
import struct
import zlib

import msgpack

FORMAT_VERSION = 3
"""The on-disk format this code writes and reads (docs/database.md)."""

FORMAT_HISTORY = {
    1: "format 1: modes of linear tetrahedra, tens of percent too stiff; no stretch sensitivities",
    2: "format 2: modes of quadratic tetrahedra with stretch sensitivities; no radiation data for the sound",
    3: "format 3: payload format 3: the surface link and the modes' radiation moments (modes.sound)",
}
"""What each format version held, for the refusal message of an older database."""
MANIFEST_KEY = b"manifest"
DB_MANIFEST = b"manifest"
DB_META = b"meta"
DB_DESCRIPTORS = b"descriptors"
DB_PAYLOADS = b"payloads"
DB_FAILURES = b"failures"
ALL_DBS = (DB_MANIFEST, DB_META, DB_DESCRIPTORS, DB_PAYLOADS, DB_FAILURES)
DB_COLUMNS = b"columns"
"""The descriptors in column form (store/columns.py), derived from ``descriptors`` at the build's end;
optional: a database without it is read from its records."""
CHECKSUMMED = (DB_META, DB_DESCRIPTORS, DB_PAYLOADS)
MAX_DBS = 8
#: Virtual map size; LMDB files are sparse, so this reserves address space, not disk.
MAP_SIZE = 1 << 40

_ID = struct.Struct(">Q")

PAYLOAD_CRC32 = "payload_crc32"
"""Meta field: zlib.crc32 (int) of the payload blob, checked on every read. Optional: a database
written without it is checked against ``payload_sha256`` (docs/database.md, "Integrity at read")."""
PAYLOAD_SHA256 = "payload_sha256"
"""Meta field: sha256 (hex str) of the payload blob; the ETag and ``shapedb verify`` use it."""


def payload_checksums(blob):
    """The meta fields that let a reader check ``blob`` (bytes): ``{payload_crc32, payload_sha256}``."""
    return {PAYLOAD_CRC32: zlib.crc32(blob), PAYLOAD_SHA256: hashlib.sha256(blob).hexdigest()}


def payload_mismatch(meta, blob):
    """Why ``blob`` (bytes or memoryview) is not the payload ``meta`` (dict) describes, or None.

    The CRC32 when the meta record has one (a few tens of microseconds per
    100 KB, bench/bench_integrity.py), else the sha256.
    """
    if not isinstance(meta, dict):
        return "its meta record is not a map"
    crc = meta.get(PAYLOAD_CRC32)
    if isinstance(crc, int) and not isinstance(crc, bool):
        return None if zlib.crc32(blob) == crc else "does not match its crc32"
    sha = meta.get(PAYLOAD_SHA256)
    if isinstance(sha, str):
        return None if hashlib.sha256(blob).hexdigest() == sha else "does not match its sha256"
    return "has no checksum in its meta record"


def encode_id(entry_id):
    """8-byte big-endian key of an entry id (int >= 0)."""
    return _ID.pack(entry_id)


def decode_id(key):
    """Entry id (int) of an 8-byte key."""
    if len(key) != 8:
        raise ValueError(f"an entry key has 8 bytes, got {len(key)}")
    return _ID.unpack(bytes(key))[0]


DECODE_ERRORS = (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError, TypeError)
"""What msgpack raises for bytes that are not one well-formed record."""


def pack(obj):
    """The msgpack bytes of a record (a map; ``bytes`` as msgpack ``bin``)."""
    return msgpack.packb(obj, use_bin_type=True)


def unpack(raw):
    """The record (dict, ...) of msgpack bytes or a buffer (memoryview); msgpack's errors propagate."""
    return msgpack.unpackb(raw, raw=False, strict_map_key=False)


def utc_now():
    """The manifest's timestamp (``created``, ``completed``): ISO 8601 UTC, seconds, e.g. ``2026-12-12T14:00:00Z``."""
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def checksum_update(h, key, value):
    """Feed one record into a running SHA-256 (key, 8-byte length, value)."""
    h.update(bytes(key))
    h.update(_ID.pack(len(value)))
    h.update(bytes(value))


def content_checksum(txn, handles):
    """``sha256:<hex>`` over the checksummed sub-databases, in key order.

    Parameters
    ----------
    txn : lmdb.Transaction
    handles : dict name -> lmdb database handle
    """
    h = hashlib.sha256()
    for name in CHECKSUMMED:
        for key, value in txn.cursor(db=handles[name]):
            checksum_update(h, key, value)
    return "sha256:" + h.hexdigest()
