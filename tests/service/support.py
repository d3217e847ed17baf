"""Helpers of the service tests (no tests here): databases under a root, a real uvicorn server, requests.

The fixtures that start a server per module are in tests/service/conftest.py.

The database is the builder's tiny one (``tests/tinydb.py: tiny_db_path()``).
Variants of it (an entry removed, a payload corrupted) are derived with the
store's own layout functions, exactly as docs/database.md specifies, so that
hot swaps switch between databases of different versions.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
from pathlib import Path

import lmdb
import msgpack

from service.codecs import MSGPACK
from store import layout
from tests.liveserver import REPO, START_TIMEOUT, TOKEN, Server, free_port  # noqa: F401 (re-exported)

#: Seconds a server gets to become ready (index build of the tiny DB included).


@functools.cache
def tiny_db() -> Path:
    """The session's tiny database, built once by the builder (``tests/tinydb.py``).

    ``SHAPEDB_TEST_DB`` names another database instead (for a quick local run
    against an existing one).
    """
    if os.environ.get("SHAPEDB_TEST_DB"):
        return Path(os.environ["SHAPEDB_TEST_DB"])
    from tests.tinydb import tiny_db_path

    return Path(tiny_db_path())


def make_root(base: Path, name: str = "tiny") -> tuple[Path, Path]:
    """A database root holding a copy of the tiny database: (root, db)."""
    root = base / "dbroot"
    root.mkdir(parents=True, exist_ok=True)
    return root, copy_db(tiny_db(), root / name)


def descriptors(reader, variant: str):
    """(entry ids, records) of one variant, read directly with the store's reader."""
    ids, recs = zip(*((i, rec[variant]) for i, rec in reader.iter_descriptors()))
    return list(ids), list(recs)


def copy_db(src: Path, dst: Path) -> Path:
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src / "data.mdb", dst / "data.mdb")
    return dst


def _open_rw(path: Path):
    env = lmdb.open(str(path), max_dbs=layout.MAX_DBS, map_size=layout.MAP_SIZE, subdir=True)
    return env, {name: env.open_db(name) for name in layout.ALL_DBS}


def _rewrite_manifest(env, dbs, **changes) -> dict:
    with env.begin(write=True) as txn:
        m = msgpack.unpackb(txn.get(layout.MANIFEST_KEY, db=dbs[layout.DB_MANIFEST]), raw=False,
                            strict_map_key=False)
        m.update(changes)
        if "checksum" not in changes:
            m["checksum"] = layout.content_checksum(txn, dbs)
        txn.put(layout.MANIFEST_KEY, msgpack.packb(m, use_bin_type=True), db=dbs[layout.DB_MANIFEST])
    return m


def derive_db(src: Path, dst: Path, drop_ids=(), name=None) -> dict:
    """A sound copy of ``src`` without the entries ``drop_ids`` (new checksum). Returns the manifest."""
    copy_db(src, dst)
    env, dbs = _open_rw(dst)
    try:
        with env.begin(write=True) as txn:
            for i in drop_ids:
                for name_ in layout.CHECKSUMMED:
                    txn.delete(layout.encode_id(i), db=dbs[name_])
            n = txn.stat(dbs[layout.DB_META])["entries"]
        changes = {"entries": n}
        if name:
            changes["name"] = name
        return _rewrite_manifest(env, dbs, **changes)
    finally:
        env.close()


def corrupt_db(src: Path, dst: Path) -> None:
    """A copy whose first payload is altered (so sha256 and checksum no longer match)."""
    copy_db(src, dst)
    env, dbs = _open_rw(dst)
    try:
        with env.begin(write=True) as txn:
            key, value = next(iter(txn.cursor(db=dbs[layout.DB_PAYLOADS])))
            bad = bytearray(value)
            bad[len(bad) // 2] ^= 0xFF
            txn.put(key, bytes(bad), db=dbs[layout.DB_PAYLOADS])
    finally:
        env.close()


def payload_sha(blob: bytes) -> str:
    return hashlib.sha256(blob).hexdigest()


def post_json(http, body, path="/v1/match"):
    """POST ``body`` as JSON, asking for a JSON answer."""
    return http.post(path, json=body, headers={"Accept": "application/json"})


def post_msgpack(http, body, path="/v1/match"):
    """POST ``body`` as msgpack, asking for a msgpack answer."""
    return http.post(path, content=msgpack.packb(body, use_bin_type=True),
                     headers={"Content-Type": MSGPACK, "Accept": MSGPACK})


def strip_timing(tree):
    """A response tree without its measured ``micros`` (the one key two equal answers may differ in)."""
    if isinstance(tree, dict):
        return {k: strip_timing(v) for k, v in tree.items() if k != "micros"}
    if isinstance(tree, list):
        return [strip_timing(v) for v in tree]
    return tree
