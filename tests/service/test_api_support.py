"""Helpers of the API tests (no tests here): databases under a root, and a real uvicorn server.

The database is the builder's tiny one (``tests/tinydb.py: tiny_db_path()``).
Variants of it (an entry removed, a payload corrupted) are derived with the
store's own layout functions, exactly as docs/database.md specifies, so that
hot swaps switch between databases of different versions.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import lmdb
import msgpack

from service.store import layout

REPO = Path(__file__).resolve().parents[2]
TOKEN = "test-admin-token-0123456789"
#: Seconds a server gets to become ready (index build of the tiny DB included).
START_TIMEOUT = 120.0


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


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``shapedb serve`` in a subprocess on 127.0.0.1 and a random free port."""

    def __init__(self, db: Path | None, db_root: Path, workers: int = 1, token: str | None = TOKEN,
                 env: dict | None = None, wait_ready: bool = True):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        e = dict(os.environ)
        e.update({"SHAPEDB_DB_ROOT": str(db_root), "SHAPEDB_LOG_LEVEL": "WARNING",
                  "PYTHONPATH": os.pathsep.join([str(REPO), e.get("PYTHONPATH", "")])})
        if token:
            e["SHAPEDB_ADMIN_TOKEN"] = token
        if db is None:
            e.pop("SHAPEDB_DB", None)
            cmd = [sys.executable, "-m", "uvicorn", "--factory", "service.app:app_from_env",
                   "--host", "127.0.0.1", "--port", str(self.port), "--log-level", "warning"]
        else:
            cmd = [sys.executable, "-m", "shapedb.cli", "serve", "--db", str(db), "--host", "127.0.0.1",
                   "--port", str(self.port), "--workers", str(workers), "--log-level", "warning"]
        e.update(env or {})
        self.log = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(cmd, env=e, cwd=str(REPO), stdout=self.log, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        self._wait("/readyz" if (wait_ready and db is not None) else "/healthz")

    def _wait(self, path):
        deadline = time.monotonic() + START_TIMEOUT
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}:\n{self.output()}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(self.url + path, timeout=2.0).status_code == 200:
                    return
            time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"server not ready within {START_TIMEOUT} s:\n{self.output()}")

    def output(self) -> str:
        self.log.seek(0)
        return self.log.read().decode(errors="replace")[-8000:]

    def client(self, **kw) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=60.0, **kw)

    def stop(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)  # our own session: uvicorn and its workers
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
