"""``shapedb verify`` on damaged files: non-zero exit and a clear message, never a traceback."""

import os
import shutil
import subprocess
import sys

import pytest

from builder.runner import build

SHAPEDB = [sys.executable, "-m", "shapedb.cli"]


@pytest.fixture(scope="module")
def small_db(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("small") / "db")
    build("tiny", out, workers=2, limit=3, progress=False)
    return out


def _main_root_page(path):
    """The page number of the main (sub-database directory) B-tree's root, from the newer LMDB meta
    page (64-bit layout: page header 16 bytes; meta: magic, version, address, mapsize, then two
    MDB_db of 48 bytes, free then main, whose md_root is their last 8 bytes; then last_pg, txnid)."""
    import struct

    best = None
    with open(path, "rb") as fh:
        for page in (0, 1):
            fh.seek(page * 4096 + 16)
            meta = fh.read(4 + 4 + 8 + 8 + 2 * 48 + 8 + 8)
            main_root = struct.unpack_from("<Q", meta, 24 + 48 + 40)[0]
            txnid = struct.unpack_from("<Q", meta, 24 + 96 + 8)[0]
            if best is None or txnid > best[0]:
                best = (txnid, main_root)
    return best[1]


def _damaged(src, dst, how):
    shutil.copytree(src, dst)
    path = os.path.join(dst, "data.mdb")
    size = os.path.getsize(path)
    if how.startswith("truncate"):
        os.truncate(path, {"truncate_half": size // 2, "truncate_tiny": 100, "truncate_empty": 0}[how])
        return
    offset = {"flip_meta": 16, "flip_main_root_page": _main_root_page(path) * 4096 + 16, "flip_middle": size // 2,
              "flip_end": size - 3 * 4096}[how]
    with open(path, "r+b") as fh:
        fh.seek(offset)
        chunk = fh.read(256)
        fh.seek(offset)
        fh.write(bytes(b ^ 0xA5 for b in chunk))


def _verify(path):
    return subprocess.run(SHAPEDB + ["verify", path], capture_output=True, text=True, timeout=300)


def test_sound_copy_passes(small_db, tmp_path):
    shutil.copytree(small_db, tmp_path / "copy")
    proc = _verify(str(tmp_path / "copy"))
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("how", ["flip_meta", "flip_main_root_page", "flip_middle", "flip_end",
                                 "truncate_half", "truncate_tiny", "truncate_empty"])
def test_damage_is_reported(small_db, tmp_path, how):
    dst = str(tmp_path / how)
    _damaged(small_db, dst, how)
    proc = _verify(dst)
    assert proc.returncode != 0
    assert "shapedb verify" in proc.stderr and "Traceback" not in proc.stderr
    assert any(w in proc.stderr for w in ("corrupt", "truncated", "checksum", "does not", "differ", "cannot")), \
        proc.stderr


def test_missing_database(tmp_path):
    proc = _verify(str(tmp_path / "nothing"))
    assert proc.returncode != 0 and "no data.mdb" in proc.stderr and "Traceback" not in proc.stderr


def test_an_older_format_is_refused_by_name(small_db, tmp_path):
    """A format-1 database (linear-element modes) is refused with the reason, by the reader and by verify."""
    import lmdb
    import msgpack

    from store import UnsupportedFormatError, layout
    from store.reader import DatabaseReader

    old = str(tmp_path / "old")
    shutil.copytree(small_db, old)
    env = lmdb.open(old, max_dbs=layout.MAX_DBS, map_size=layout.MAP_SIZE)
    with env.begin(write=True, db=env.open_db(layout.DB_MANIFEST)) as txn:
        manifest = msgpack.unpackb(txn.get(layout.MANIFEST_KEY))
        txn.put(layout.MANIFEST_KEY, msgpack.packb({**manifest, "format_version": 1}))
    env.close()
    with pytest.raises(UnsupportedFormatError, match="format 1.*linear.*rebuild"):
        DatabaseReader(old)
    res = _verify(old)
    assert res.returncode != 0 and "rebuild" in (res.stdout + res.stderr) and "Traceback" not in res.stderr
