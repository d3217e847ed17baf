"""ENOSPC and EIO during a build: a clean stop naming the errno, no committed entry lost, a resume that verifies.

The faults are real failed system calls: an LD_PRELOAD shim (diskfault_shim.c) makes the writes (or the
fdatasync of a commit) to data.mdb fail after a number of them have succeeded; and, when this process may
mount one, a 1 MiB tmpfs fills up.
"""

import errno
import json
import os
import shutil
import subprocess
import sys

import lmdb
import pytest

from store import DatabaseReader
from store.verify import verify_database
from store.writer import lmdb_errno

SHAPEDB = [sys.executable, "-m", "shapedb.cli"]
LIMIT = 6
WRITES_BEFORE_FAULT = 30
"""Writes to data.mdb the shim lets through: the sub-databases, the manifest and about three entries."""
SYNCS_BEFORE_FAULT = 9
"""Syncs of data.mdb the shim lets through (one per commit): those creating the sub-databases and the
manifest, then three entries."""


def _build(out, limit, progress, env=None):
    return subprocess.run(SHAPEDB + ["build", "--preset", "tiny", "--out", out, "--limit", str(limit),
                                     "--workers", "2", "--no-progress", "--progress-file", progress],
                          capture_output=True, text=True, env=env, timeout=600)


def _ids(out):
    reader = DatabaseReader(out, require_complete=False)
    try:
        return {i for i, _ in reader.iter_descriptors()} | {i for i, _ in reader.iter_failures()}
    finally:
        reader.close()


def _check_clean_stop(proc, out, progress, name):
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "error [database_write]" in proc.stderr and name in proc.stderr and "rerun" in proc.stderr
    record = json.load(open(progress))
    assert record["state"] == "failed" and name in record["error"]
    ids = _ids(out)
    assert 0 < len(ids) < LIMIT  # the fault came mid-build
    assert len(ids) == record["done"]  # every commit the build counted is in the database
    problems = verify_database(out)
    assert problems and all("not complete" in p or "manifest says" in p for p in problems), problems
    return ids


@pytest.fixture(scope="module")
def shim(tmp_path_factory):
    cc = shutil.which("cc")
    if cc is None or not sys.platform.startswith("linux"):
        pytest.skip("needs a C compiler and Linux (/proc/self/fd)")
    so = str(tmp_path_factory.mktemp("shim") / "diskfault.so")
    src = os.path.join(os.path.dirname(__file__), "diskfault_shim.c")
    subprocess.run([cc, "-shared", "-fPIC", "-o", so, src, "-ldl"], check=True)
    return so


@pytest.mark.parametrize("code, on", [(errno.ENOSPC, "write"), (errno.EIO, "write"), (errno.EIO, "sync")])
def test_refused_write_stops_cleanly_and_resumes(tmp_path, shim, code, on):
    out, progress = str(tmp_path / "db"), str(tmp_path / "progress.json")
    after = WRITES_BEFORE_FAULT if on == "write" else SYNCS_BEFORE_FAULT
    env = dict(os.environ, LD_PRELOAD=shim, SHAPEDB_FAULT_AFTER=str(after), SHAPEDB_FAULT_ERRNO=str(code),
               SHAPEDB_FAULT_ON=on)
    kept = _check_clean_stop(_build(out, LIMIT, progress, env), out, progress, errno.errorcode[code])

    proc = _build(out, LIMIT, progress)
    assert proc.returncode == 0, proc.stderr
    assert f"{len(kept)} of {LIMIT} tasks already done" in proc.stderr
    assert verify_database(out) == []
    assert _ids(out) == set(range(LIMIT))


def test_fault_before_any_entry(tmp_path, shim):
    """The disk refuses the first write (creating the sub-databases): a typed error, no traceback."""
    out, progress = str(tmp_path / "db"), str(tmp_path / "progress.json")
    env = dict(os.environ, LD_PRELOAD=shim, SHAPEDB_FAULT_AFTER="0", SHAPEDB_FAULT_ERRNO=str(errno.ENOSPC))
    proc = _build(out, LIMIT, progress, env)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "ENOSPC" in proc.stderr, proc.stderr
    assert _build(out, 2, progress).returncode == 0
    assert verify_database(out) == []


def test_lmdb_errno_reads_the_message():
    assert lmdb_errno(lmdb.Error("mdb_txn_commit: No space left on device")) == errno.ENOSPC
    assert lmdb_errno(lmdb.Error("mdb_txn_commit: Input/output error")) == errno.EIO
    assert lmdb_errno(lmdb.Error("mdb_put: MDB_MAP_FULL: Environment mapsize limit reached")) is None


def test_full_tmpfs(tmp_path):
    """A real full file system: LMDB sees a short write and reports EIO; the message says the disk is full."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1M", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        out, progress = str(mnt / "db"), str(tmp_path / "progress.json")
        proc = _build(out, 10, progress)  # about 0.2 MiB an entry: 1 MiB holds four or five
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert "the disk is full" in proc.stderr
        kept = _ids(out)
        assert 0 < len(kept) == json.load(open(progress))["done"]
        subprocess.run(["mount", "-o", "remount,size=8M", str(mnt)], check=True)
        proc = _build(out, 10, progress)
        assert proc.returncode == 0, proc.stderr
        assert verify_database(out) == [] and _ids(out) == set(range(10))
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)
