"""A complete ``tiny`` database shared by the test suite, built once per checkout.

``tiny_db_path()`` returns ``<repo>/data/tiny`` (gitignored). It reuses the
database when its manifest is complete and its build key is the current one
(same builder version and options), resumes an unfinished build of the same
key, and otherwise deletes and rebuilds it. An ``fcntl`` lock on
``data/tiny.lock`` keeps two pytest processes from building at once.
Import it from ``tests/conftest.py``, e.g.::

    @pytest.fixture(scope="session")
    def tiny_db():
        return tiny_db_path()
"""

from __future__ import annotations

import fcntl
import os
import shutil

import lmdb
import msgpack

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY_DIR = os.path.join(REPO, "data", "tiny")
LOCK_PATH = os.path.join(REPO, "data", "tiny.lock")
WORKERS = 2


def _manifest(path):
    """The manifest dict of a database directory, or None if there is none readable."""
    if not os.path.isfile(os.path.join(path, "data.mdb")):
        return None
    try:
        env = lmdb.open(path, readonly=True, lock=False, max_dbs=8, subdir=True, create=False)
    except lmdb.Error:
        return None
    try:
        with env.begin() as txn:
            db = env.open_db(b"manifest", txn=txn, create=False)
            raw = txn.get(b"manifest", db=db)
    except lmdb.Error:
        return None
    finally:
        env.close()
    return msgpack.unpackb(raw, raw=False, strict_map_key=False) if raw is not None else None


def tiny_db_path() -> str:
    """Path (str) of a complete ``tiny`` database of the current builder version."""
    from builder.manifest import build_key
    from builder.pipeline import BuildOptions
    from builder.runner import build

    key = build_key("tiny", BuildOptions())
    os.makedirs(os.path.dirname(TINY_DIR), exist_ok=True)
    with open(LOCK_PATH, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            m = _manifest(TINY_DIR)
            if m is not None and m.get("complete") and m.get("build_key") == key:
                return TINY_DIR
            if m is None or m.get("build_key") != key:
                shutil.rmtree(TINY_DIR, ignore_errors=True)
            build("tiny", TINY_DIR, workers=WORKERS, progress=False)
            return TINY_DIR
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
