"""The stored columns (store/columns.py, docs/database.md "Columns"): taken only when sound and current.

References: the arrays converted from the records (``arrays_from_records``, itself checked against
per-record decoding in test_index_memory.py); a damaged, stale or foreign column set must never be
served: the load falls back to the records and says why, ``shapedb verify`` names it.
"""

from __future__ import annotations

import lmdb
import numpy as np
import pytest

import store.columns as columns
from service.state import LoadedDatabase
from store import DatabaseReader, DatabaseWriter, WriterError, layout
from tests.service.test_index_memory import VARIANTS, random_records, write_db


def _arrays(path):
    reader = DatabaseReader(path)
    try:
        ids, arrays, read = columns.read_arrays(reader)
        rec_ids, rec = columns.arrays_from_records(reader.path, reader.manifest, reader.count(layout.DB_DESCRIPTORS),
                                                   reader.iter_descriptors())
        problems = reader.verify()
    finally:
        reader.close()
    return (ids, arrays, read), (rec_ids, rec), problems


def assert_same(a, b):
    assert np.array_equal(a[0], b[0])
    for v in VARIANTS:
        for name in columns.FIELDS[v.partition("/")[0]]:
            x, y = getattr(a[1][v], name), getattr(b[1][v], name)
            assert (x is None) == (y is None), (v, name)
            if x is not None:
                assert x.dtype == y.dtype and np.array_equal(x, y), (v, name)


def _edit(path, fn):
    env = lmdb.open(str(path), max_dbs=layout.MAX_DBS, map_size=layout.MAP_SIZE, subdir=True)
    try:
        db = env.open_db(layout.DB_COLUMNS, create=False)
        with env.begin(write=True, db=db) as txn:
            fn(txn)
    finally:
        env.close()


@pytest.fixture
def db(tmp_path):
    ids, recs = random_records(np.random.default_rng(7), 60, 5)
    return write_db(tmp_path / "db", 5, ids, recs, columns=True)


@pytest.mark.parametrize("chunk", [64, 1000, columns.CHUNK_BYTES])
def test_a_finished_database_is_read_from_its_columns(tmp_path, monkeypatch, chunk):
    """Whatever the chunk size it was written with (the header says it; read with the default)."""
    ids, recs = random_records(np.random.default_rng(8), 40, 5)
    default = columns.CHUNK_BYTES
    monkeypatch.setattr(columns, "CHUNK_BYTES", chunk)
    path = write_db(tmp_path / "db", 5, ids, recs, columns=True)
    monkeypatch.setattr(columns, "CHUNK_BYTES", default)
    (got_ids, arrays, read), rec, problems = _arrays(path)
    assert read == columns.ColumnsRead("columns") and problems == []
    assert_same((got_ids, arrays), rec)


def test_no_columns_means_the_records_without_a_complaint(tmp_path):
    ids, recs = random_records(np.random.default_rng(9), 20, 4)
    (got_ids, arrays, read), rec, problems = _arrays(write_db(tmp_path / "db", 4, ids, recs, columns=False))
    assert read.source == "records" and not read.unusable and "no stored columns" in read.why
    assert problems == []
    assert_same((got_ids, arrays), rec)


@pytest.mark.parametrize("damage, why, damaged", [
    (lambda txn: txn.put(b"ids#000000", b"\0" * len(txn.get(b"ids#000000"))), "does not match its crc32", True),
    (lambda txn: txn.delete(b"voxel/nodes/bits#000000"), "chunk 0 is missing", True),
    (lambda txn: txn.put(columns.COLUMNS_HEADER, b"\xc1garbage"), "does not decode", True),
    (lambda txn: txn.put(columns.COLUMNS_HEADER, layout.pack(
        dict(layout.unpack(txn.get(columns.COLUMNS_HEADER)), of="sha256:" + "0" * 64))), "other content", False),
    (lambda txn: txn.put(columns.COLUMNS_HEADER, layout.pack(
        dict(layout.unpack(txn.get(columns.COLUMNS_HEADER)), version=99))), "columns version 99", False),
])
def test_damaged_or_stale_columns_are_not_served(db, damage, why, damaged):
    """The records answer (the same arrays), the read says why, the service shows it; verify names the
    damaged ones (stale ones are not read, and nothing is wrong with the database)."""
    _edit(db, damage)
    (ids, arrays, read), rec, problems = _arrays(db)
    assert read.source == "records" and read.unusable and why in read.why
    assert_same((ids, arrays), rec)
    if damaged:
        assert len(problems) == 1 and "stored columns are damaged" in problems[0] and why in problems[0], problems
    else:
        assert problems == []
    loaded = LoadedDatabase(db, max_readers=8)
    try:
        assert loaded.index_source.source == "records" and why in loaded.index_source.why
    finally:
        loaded.retire()


def test_columns_of_a_copy_with_other_records_are_stale(tmp_path):
    """A database rewritten without some entries (a new content checksum: tests/service/support.py's
    derive_db, how the service tests make other versions): its old columns are stale, verify passes,
    the load reads the records."""
    from pathlib import Path

    from tests.service.support import derive_db

    ids, recs = random_records(np.random.default_rng(11), 30, 4, gaps=False)
    src = write_db(tmp_path / "src", 4, ids, recs, columns=True)
    derive_db(Path(src), tmp_path / "copy", drop_ids=[ids[0], ids[5]])
    (got_ids, arrays, read), rec, problems = _arrays(str(tmp_path / "copy"))
    assert problems == [] and read.source == "records" and "other content" in read.why
    assert got_ids.tolist() == [i for i in ids if i not in (ids[0], ids[5])]
    assert_same((got_ids, arrays), rec)


def test_columns_that_pass_their_crc_but_differ_from_the_records_fail_verify(db):
    """A consistent column set of other values (written with fresh CRCs): verify compares with the records."""
    reader = DatabaseReader(db)
    try:
        with reader.columns() as get:
            ids, arrays = columns.stored_arrays(reader.path, reader.manifest, get)
        of = reader.manifest["checksum"]
    finally:
        reader.close()
    arrays["moment/surface"].moments[3, 1] += 0.25
    _edit(db, lambda txn: [txn.put(k, v) for k, v in columns.column_records(ids, arrays, 5, of)])
    (_, got, read), _, problems = _arrays(db)
    assert read.source == "columns"  # the reader trusts a sound set ...
    assert problems == ["the stored columns' moment/surface/moments differ from the records'"]  # ... verify does not


def test_a_complete_database_gets_its_columns_on_a_rerun(tmp_path):
    ids, recs = random_records(np.random.default_rng(10), 30, 4)
    path = write_db(tmp_path / "db", 4, ids, recs, columns=False)
    reader = DatabaseReader(path)
    manifest = reader.manifest
    reader.close()
    w = DatabaseWriter(path, manifest)
    try:
        assert w.was_complete and not w.columns_current()
        assert w.write_columns() >= 0.0
        assert w.columns_current()
    finally:
        w.close()
    (got_ids, arrays, read), rec, problems = _arrays(path)
    assert read.source == "columns" and problems == []
    assert_same((got_ids, arrays), rec)


def test_an_unfinished_build_has_no_columns_to_write(tmp_path):
    manifest = {"format_version": layout.FORMAT_VERSION, "name": "t", "build_key": "u" * 64,
                "created": layout.utc_now(), "grid": 4, "variants": list(VARIANTS)}
    w = DatabaseWriter(str(tmp_path / "db"), manifest)
    try:
        with pytest.raises(WriterError, match="has not finished"):
            w.write_columns()
    finally:
        w.close()


@pytest.mark.parametrize("spec", [
    {"shape": [10 ** 12]},  # a size its CRCs do not cover: refused before any allocation
    {"shape": [-3]},
    {"dtype": "|O"},
    {"dtype": ">f8"},
    {"crc32": "x"},
])
def test_a_garbled_array_entry_is_refused_before_it_is_read(db, spec):
    def edit(txn):
        header = layout.unpack(txn.get(columns.COLUMNS_HEADER))
        header["arrays"][0] = dict(header["arrays"][0], **spec)
        txn.put(columns.COLUMNS_HEADER, layout.pack(header))

    _edit(db, edit)
    (ids, arrays, read), rec, problems = _arrays(db)
    assert read.source == "records" and read.unusable
    assert_same((ids, arrays), rec)
    assert len(problems) == 1 and "damaged" in problems[0]
