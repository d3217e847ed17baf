"""bench/synth_million.py at 2,000 entries: the database verifies, loads, and its entries are distinct
noisy replicas of tiny's descriptors; a rerun resumes, and the same seed writes the same database."""

from __future__ import annotations

import numpy as np
import pytest

from bench import synth_million
from service.indexes import build_indexes
from shapedb.wire import decode_array
from store import DatabaseReader, layout
from store.columns import read_arrays
from store.verify import verify_database
from tests.tinydb import tiny_db_path

N = 2_000


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("synth") / "db")
    manifest = synth_million.generate(path, N, seed=3, source_path=tiny_db_path(), batch=300, log=lambda *_: None)
    return path, manifest


def test_the_database_verifies_and_loads(synth):
    path, manifest = synth
    assert manifest["complete"] and manifest["entries"] == N and manifest["failures"] == 0
    assert verify_database(path) == []
    reader = DatabaseReader(path)
    try:
        indexes = build_indexes(reader)
        assert set(indexes) == set(synth_million.VARIANTS)
        for vi in indexes.values():
            assert len(vi.index) == N and vi.row_ids.tolist() == list(range(N))
        blob = reader.payload_bytes(17)
        assert layout.unpack(blob)["id"] == 17 and reader.meta(17)["id"] == 17
    finally:
        reader.close()


def test_entries_are_distinct_replicas_of_their_sources(synth):
    """Every entry's descriptor record differs from every other's; its occupancy differs from its
    source's by a few cells, with one centroid per occupied cell, each within the jitter of the source's."""
    path, _ = synth
    src = DatabaseReader(tiny_db_path())
    try:
        sources = [rec for _, rec in src.iter_descriptors()]
    finally:
        src.close()
    reader = DatabaseReader(path)
    try:
        raws = [layout.pack(rec) for _, rec in reader.iter_descriptors()]
        _, arrays, _ = read_arrays(reader)
    finally:
        reader.close()
    assert len(set(raws)) == N
    for v in ("improved_voxel/surface", "improved_voxel/nodes"):
        a = arrays[v]
        flips, moved = [], []
        for i in range(0, N, 37):
            s = sources[i % len(sources)][v]
            s_bits = decode_array(s["bits"], "b", "|u1", (None,))
            s_flags = np.unpackbits(s_bits, bitorder="little").astype(bool)
            flags = np.unpackbits(a.bits[i], bitorder="little").astype(bool)
            flips.append(int(np.count_nonzero(flags != s_flags)))
            s_cents = np.zeros((s_flags.size, 3))
            s_cents[s_flags] = decode_array(s["centroids"], "c", "<f8", (None, 3))
            cents = np.zeros((flags.size, 3))
            cents[flags] = a.centroids[a.offsets[i]:a.offsets[i + 1]]
            kept = flags & s_flags
            moved.append(np.abs(cents[kept] - s_cents[kept]).max())
        assert max(flips) <= 12 and np.mean(flips) < 2 * synth_million.FLIPS + 1
        assert 0 < np.median(moved) < 8 * synth_million.JITTER


def test_a_stopped_run_resumes_and_the_seed_decides_the_content(synth, tmp_path, monkeypatch):
    """A run stopped after two batches keeps them and a rerun completes it to the database of an
    uninterrupted run (the same content checksum); another seed gives another database."""
    path, manifest = synth
    real = synth_million.batch_records
    calls = []

    def stopping(ids, *args):
        calls.append(ids.start)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(ids, *args)

    out = str(tmp_path / "db")
    monkeypatch.setattr(synth_million, "batch_records", stopping)
    with pytest.raises(KeyboardInterrupt):
        synth_million.generate(out, N, seed=3, source_path=tiny_db_path(), batch=300, log=lambda *_: None)
    monkeypatch.setattr(synth_million, "batch_records", real)
    reader = DatabaseReader(out, require_complete=False)
    try:
        assert reader.count(layout.DB_META) == 600 and not reader.manifest["complete"]
    finally:
        reader.close()
    resumed = synth_million.generate(out, N, seed=3, source_path=tiny_db_path(), batch=300, log=lambda *_: None)
    assert resumed["checksum"] == manifest["checksum"] and resumed["report"]["resumed_from"] == 600
    other = synth_million.generate(str(tmp_path / "db4"), N, seed=4, source_path=tiny_db_path(), batch=300,
                                   log=lambda *_: None)
    assert other["checksum"] != manifest["checksum"]
