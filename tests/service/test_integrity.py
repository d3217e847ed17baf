"""Integrity at read: a payload whose bytes in data.mdb no longer match its stored checksum.

The corrupt database is a copy of the tiny one with one bit of one payload
flipped in the file (the payload located through LMDB, so the test is
deterministic). The service answers 500 ``data_corrupt`` for that entry on
every route that sends or uses it, counts it, logs it once, reports
``degraded`` in /readyz, and serves every other entry.
"""

from __future__ import annotations

import hashlib
import re
import zlib

import msgpack
import pytest
from support import Server, _open_rw, _rewrite_manifest, copy_db, make_root, post_json, post_msgpack, tiny_db

from service import matching
from service.errors import error_body
from service.settings import Settings
from service.state import LoadedDatabase
from shapedb.geometry import describe
from shapedb.wire import descriptor_to_wire
from store import DatabaseReader, PayloadCorruptError, layout
from tests.conftest import reference_shapes


def query_descriptor(grid: int, binary: bool = True) -> dict:
    v, f = next(iter(reference_shapes().values()))
    return descriptor_to_wire(describe(v, f, kind="improved_voxel", grid=grid, occupancy="surface"), binary)


def grid_of(db_dir) -> int:
    r = DatabaseReader(str(db_dir))
    try:
        return int(r.manifest["grid"])
    finally:
        r.close()


def best_entry(db_dir, desc: dict) -> int:
    """The entry the compiled path answers ``desc`` with (int)."""
    db = LoadedDatabase(db_dir, max_readers=4)
    try:
        s = Settings()
        got = db.fast.match(msgpack.packb({"descriptor": desc}, use_bin_type=True), s.max_k, s.search_radius)
        return int(got[0])
    finally:
        db.retire()


def flip_payload_bit(db_dir, entry_id: int) -> None:
    """Flip one bit in the middle of the payload of ``entry_id`` in data.mdb itself."""
    r = DatabaseReader(str(db_dir))
    try:
        blob = r.payload_bytes(entry_id)
    finally:
        r.close()
    probe = blob[len(blob) // 2: len(blob) // 2 + 64]
    path = db_dir / "data.mdb"
    data = bytearray(path.read_bytes())
    assert data.count(probe) == 1, "the probe must locate one place in the file"
    data[data.find(probe) + 32] ^= 0x01
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def corrupt(tmp_path_factory):
    root, db = make_root(tmp_path_factory.mktemp("integrity"))
    desc = query_descriptor(grid_of(db))
    entry = best_entry(db, desc)
    flip_payload_bit(db, entry)
    return root, db, desc, entry


@pytest.fixture(scope="module")
def server(corrupt):
    root, db, _, _ = corrupt
    with Server(db, root) as s:
        yield s


def other_entry(http, entry: int) -> int:
    return next(i for i in range(entry + 1, entry + 100) if http.get(f"/v1/entries/{i}").status_code == 200)


def corrupt_reads(http) -> float:
    m = re.search(r"^shapedb_data_corrupt_total (\S+)$", http.get("/metrics").text, re.M)
    return float(m.group(1))


def test_corrupt_payload_is_refused_everywhere_and_others_served(server, http, corrupt):
    _, db, desc, entry = corrupt
    jdesc = query_descriptor(grid_of(db), binary=False)
    assert http.get("/readyz").json()["status"] == "ready"  # no start-up verify: nothing read yet
    assert corrupt_reads(http) == 0

    r = http.get(f"/v1/entries/{entry}/physics")
    assert r.status_code == 500 and r.json()["error"]["code"] == "data_corrupt"
    assert f"payload {entry}" in r.json()["error"]["message"]

    ok = other_entry(http, entry)
    r = http.get(f"/v1/entries/{ok}/physics")
    assert r.status_code == 200
    assert r.headers["etag"].strip('"').rpartition("-")[2] == hashlib.sha256(r.content).hexdigest()

    fast = post_msgpack(http, {"descriptor": desc})  # the compiled path joins the blob
    assert fast.status_code == 500 and msgpack.unpackb(fast.content)["error"]["code"] == "data_corrupt"
    slow = post_json(http, {"descriptor": jdesc})  # the Python path
    assert slow.status_code == 500 and slow.json()["error"]["code"] == "data_corrupt"
    for frame in ("normalized", "query"):  # without the blob, the match itself is served
        no_blob = post_json(http, {"descriptor": jdesc, "include_physics": False, "frame": frame})
        assert no_blob.status_code == 200 and no_blob.json()["entry_id"] == entry

    for post, d in ((post_msgpack, desc), (post_json, jdesc)):
        batch = [{"descriptor": d}, {"descriptor": d, "include_physics": False}]
        r = post(http, {"queries": batch}, "/v1/match/batch")
        assert r.status_code == 200
        res = msgpack.unpackb(r.content) if post is post_msgpack else r.json()
        first, second = res["results"]
        assert first["status"] == 500 and first["error"]["code"] == "data_corrupt"
        assert second["entry_id"] == entry

    ready = http.get("/readyz").json()
    assert ready["status"] == "degraded"
    assert ready["corrupt_entries"] == [entry] and ready["corrupt_count"] == 1
    assert corrupt_reads(http) == 5  # physics, match x2, batch x2


def test_corrupt_entry_logged_once(server, http, corrupt):
    _, _, _, entry = corrupt
    for _ in range(3):
        assert http.get(f"/v1/entries/{entry}/physics").status_code == 500
    assert server.output().count(f"payload {entry} does not match its") == 1


def test_reader_checks_against_sha256_and_crc32(tmp_path, corrupt):
    _, db, _, entry = corrupt
    r = DatabaseReader(str(db))
    try:
        with pytest.raises(PayloadCorruptError) as info:
            r.payload_bytes(entry)
        assert info.value.entry_id == entry and info.value.code == "data_corrupt"
        with pytest.raises(PayloadCorruptError):
            r.with_payload(entry, bytes)
        raw = r.payload_bytes(entry, verify=False)
        meta = r.meta(entry)
        assert hashlib.sha256(raw).hexdigest() != meta["payload_sha256"]
        assert f"payload {entry} does not match its sha256" in r.verify()
    finally:
        r.close()


def with_crc32(src, dst) -> None:
    """A sound copy whose meta records carry payload_crc32 (as the builder writes now)."""
    copy_db(src, dst)
    env, dbs = _open_rw(dst)
    try:
        with env.begin(write=True) as txn:
            for key, value in list(txn.cursor(db=dbs[layout.DB_META])):
                meta = layout.unpack(value)
                meta.update(layout.payload_checksums(txn.get(key, db=dbs[layout.DB_PAYLOADS])))
                txn.put(key, layout.pack(meta), db=dbs[layout.DB_META])
        _rewrite_manifest(env, dbs)
    finally:
        env.close()


def test_crc32_records_are_checked_by_crc32(tmp_path):
    dst = tmp_path / "crc"
    with_crc32(tiny_db(), dst)
    r = DatabaseReader(str(dst))
    entry = next(i for i, _ in r.iter_descriptors())
    blob = r.payload_bytes(entry)
    assert r.meta(entry)["payload_crc32"] == zlib.crc32(blob)
    assert r.verify() == []
    r.close()
    flip_payload_bit(dst, entry)
    r = DatabaseReader(str(dst))
    try:
        with pytest.raises(PayloadCorruptError, match="crc32"):
            r.payload_bytes(entry)
        assert {f"payload {entry} does not match its sha256", f"payload {entry} does not match its crc32"} <= set(
            r.verify())
    finally:
        r.close()


def test_payload_mismatch_prefers_crc32_and_falls_back_to_sha256():
    blob = b"\x81\xa1x\xcb" + bytes(range(8))
    both = layout.payload_checksums(blob)
    assert both == {"payload_crc32": zlib.crc32(blob), "payload_sha256": hashlib.sha256(blob).hexdigest()}
    assert layout.payload_mismatch(both, blob) is None
    assert layout.payload_mismatch({"payload_sha256": both["payload_sha256"]}, blob) is None
    bad = blob[:-1] + b"\x00"
    assert layout.payload_mismatch(both, bad) == "does not match its crc32"
    assert layout.payload_mismatch({"payload_sha256": both["payload_sha256"]}, bad) == "does not match its sha256"
    # the CRC32 decides when present: a stale sha256 beside a right CRC32 passes at read
    assert layout.payload_mismatch({**both, "payload_sha256": "0" * 64}, blob) is None
    assert layout.payload_mismatch({}, blob) == "has no checksum in its meta record"
    assert layout.payload_mismatch([1], blob) == "its meta record is not a map"


def test_a_payload_the_service_cannot_decode_is_its_own_fault(monkeypatch):
    # A blob that passes its checksum but is no payload this SDK reads (an older format) is
    # the database's fault: 500 data_corrupt naming the entry, not a client's 422.
    desc = query_descriptor(grid_of(tiny_db()))
    db = LoadedDatabase(tiny_db(), max_readers=4)
    try:
        s = Settings()
        monkeypatch.setattr(db, "payload_bytes", lambda entry_id: msgpack.packb({"format": 2, "id": entry_id}))
        q = matching.parse_request({"descriptor": desc, "frame": "query", "include_physics": True}, db, s)
        with pytest.raises(PayloadCorruptError) as exc:
            matching.answer(db, q, s, lambda *args: None, True)
        status, body = error_body(exc.value)
        assert status == 500 and body["error"]["code"] == "data_corrupt"
        assert "payload format 2" in body["error"]["message"]
        normalized = matching.parse_request({"descriptor": desc, "include_physics": True}, db, s)
        assert matching.answer(db, normalized, s, lambda *args: None, True)["physics"] is not None
    finally:
        db.retire()
