"""Kill -9 a build at a random moment, rerun it: the database is sound and holds every task once."""

import os
import signal
import subprocess
import sys
import time

import lmdb

from builder.runner import build
from store import DatabaseReader
from store.verify import verify_database

LIMIT = 10
SCRIPT = ("import sys; from builder.runner import build; "
          "build('tiny', sys.argv[1], workers=2, limit={limit}, progress=False)")


def _written(path):
    """Records in meta + failures of a database being written (0 if not there yet)."""
    if not os.path.isfile(os.path.join(path, "data.mdb")):
        return 0
    try:
        env = lmdb.open(path, readonly=True, lock=True, max_dbs=8, subdir=True, create=False)
    except lmdb.Error:
        return 0
    try:
        with env.begin() as txn:
            n = 0
            for name in (b"meta", b"failures"):
                try:
                    n += txn.stat(env.open_db(name, txn=txn, create=False))["entries"]
                except lmdb.NotFoundError:
                    pass
            return n
    finally:
        env.close()


def test_kill_and_resume(tmp_path):
    out = str(tmp_path / "db")
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT.format(limit=LIMIT), out], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    while _written(out) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, "the build finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    written = _written(out)
    assert 3 <= written < LIMIT
    assert any("not complete" in p for p in verify_database(out))

    manifest = build("tiny", out, workers=2, limit=LIMIT, progress=False)
    assert manifest["complete"] and manifest["report"]["resumed_from"] >= written
    assert verify_database(out) == []
    reader = DatabaseReader(out)
    try:
        ids = [i for i, _ in reader.iter_descriptors()]
        failed = [i for i, _ in reader.iter_failures()]
    finally:
        reader.close()
    assert len(ids) == len(set(ids)) and not set(ids) & set(failed)
    assert set(ids) | set(failed) == set(range(LIMIT))   # what a clean build of the same tasks holds
    assert manifest["entries"] == len(ids) and manifest["failures"] == len(failed)
