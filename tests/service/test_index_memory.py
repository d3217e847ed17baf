"""The block-wise loader (store/columns.py, service/indexes.py) and the bytes the indexes hold.

References: each record decoded on its own by :func:`shapedb.wire.decode_array`
(what the loader must equal, array for array), the numpy brute force
(:class:`service.index.BruteForceVoxel`, :class:`BruteForceMoment`) built
from those reference arrays (what every loaded index must answer, ties
included), and the layout's byte count (no per-cell index array is held).
"""

from __future__ import annotations

import base64
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import service.indexes as indexes
import store.columns as columns
from service.index import BruteForceMoment, BruteForceVoxel, MomentIndex, VoxelIndex
from service.index._scan import VoxelScan
from service.index.distance import BOUND_SLACK, SQRT3
from shapedb.wire import decode_array, encode_array
from store import DatabaseReader, DatabaseWriter, layout
from store.errors import CorruptDatabaseError

VARIANTS = ("moment/surface", "voxel/surface", "improved_voxel/surface", "voxel/nodes", "improved_voxel/nodes")


@dataclass
class Entry:
    """What ``DatabaseWriter.write`` takes (the builder's TaskResult, reduced to its fields used)."""

    id: int
    records: tuple
    ok: bool = True


def typed(arr: np.ndarray, code: str, rng=None) -> dict:
    """A typed-array map; with ``rng``, sometimes in a valid uncommon form (base64 text data)."""
    m = encode_array(np.ascontiguousarray(arr, dtype=np.dtype(code)))
    if rng is not None and rng.random() < 0.1:
        m = dict(m, data=base64.b64encode(m["data"]).decode())
    return m


def random_records(rng, n: int, grid: int, gaps: bool = True):
    """``(ids, records)`` of ``n`` random descriptor records over clustered shapes (ties occur)."""
    cells = grid ** 3
    bases = rng.random((3, cells)) < rng.uniform(0.05, 0.5, size=(3, 1))
    ids = np.cumsum(rng.integers(1, 4 if gaps else 2, size=n)) - 1
    recs = []
    with_genus = rng.random() < 0.8
    for _ in range(n):
        rec = {}
        genus = int(rng.choice([-1, 0, 1])) if with_genus else None
        moments = np.sort(rng.integers(1, 5, size=3) / 4.0)
        for v in VARIANTS:
            kind = v.partition("/")[0]
            r = {"T": typed(np.eye(4), "<f8")}
            if genus is not None and genus >= 0:
                r["genus"] = genus
            if kind == "moment":
                r["moments"] = typed(moments, "<f8", rng)
            else:
                flags = bases[rng.integers(3)].copy()
                flags[rng.integers(0, cells, size=int(rng.integers(0, 4)))] ^= True
                r["bits"] = typed(np.packbits(flags, bitorder="little"), "|u1", rng)
                if kind == "improved_voxel":
                    c = rng.integers(0, 3, size=(int(flags.sum()), 3)) / 2.0 if rng.random() < 0.5 else \
                        rng.random((int(flags.sum()), 3))
                    r["centroids"] = typed(c, "<f8", rng)
            rec[v] = r
        recs.append(rec)
    return [int(i) for i in ids], recs


def write_db(path, grid: int, ids, recs, variants=VARIANTS, columns=False) -> str:
    """A database of these descriptor records; ``columns``: with its stored columns (the records
    must then be well formed: the writer derives the columns from them)."""
    manifest = {"format_version": layout.FORMAT_VERSION, "name": "t", "build_key": "t" * 64,
                "created": layout.utc_now(), "grid": grid, "variants": list(variants)}
    w = DatabaseWriter(str(path), manifest)
    try:
        for i, rec in zip(ids, recs):
            blob = layout.pack({"id": i})
            meta = layout.pack({"id": i, **layout.payload_checksums(blob)})
            w.write(Entry(i, (meta, layout.pack(rec), blob)))
        w.finish({}, columns=columns)
    finally:
        w.close()
    return str(path)


def reference_arrays(recs, variant: str, grid: int) -> dict:
    """Each record decoded on its own (decode_array): the arrays the loader must give."""
    nb = (grid ** 3 + 7) // 8
    kind = variant.partition("/")[0]
    rs = [r[variant] for r in recs]
    g = np.array([r.get("genus", -1) for r in rs], dtype=np.int64)
    out = {"genus": None if np.all(g == -1) else g}
    if kind == "moment":
        out["moments"] = np.array([decode_array(r["moments"], "m", "<f8", (3,)) for r in rs]).reshape(-1, 3)
        return out
    out["bits"] = np.array([decode_array(r["bits"], "b", "|u1", (nb,)) for r in rs], dtype=np.uint8).reshape(-1, nb)
    if kind == "improved_voxel":
        cs = [decode_array(r["centroids"], "c", "<f8", (None, 3)) for r in rs]
        out["centroids"] = np.concatenate(cs).astype(np.float32)
        out["offsets"] = np.concatenate(([0], np.cumsum([len(c) for c in cs]))).astype(np.int64)
    return out


def query_frames(rng, grid: int, bits: np.ndarray, improved: bool):
    """1..3 frames near random entries (a few cells flipped), or random."""
    cells = grid ** 3
    frames = []
    for _ in range(int(rng.integers(1, 4))):
        if rng.random() < 0.8:
            f = np.unpackbits(bits[rng.integers(len(bits))], count=cells, bitorder="little").astype(bool)
            f[rng.integers(0, cells, size=int(rng.integers(0, 3)))] ^= True
        else:
            f = rng.random(cells) < 0.3
        b = np.packbits(f, bitorder="little")
        c = (rng.integers(0, 3, size=(int(f.sum()), 3)) / 2.0) if rng.random() < 0.5 else rng.random((int(f.sum()), 3))
        frames.append((b, c if improved else None))
    return frames


SETTINGS = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                           HealthCheck.function_scoped_fixture])


@SETTINGS
@given(seed=st.integers(0, 2 ** 32 - 1), n=st.integers(1, 40), grid=st.sampled_from([4, 5, 10]),
       block=st.sampled_from([1, 3, 7, 8192]), stored=st.booleans())
def test_loader_equals_per_record_decoding_and_brute_force(tmp_path_factory, monkeypatch, seed, n, grid, block,
                                                           stored):
    """Block by block (any block size), from the records or from the stored columns, the loader gives
    each record's arrays as decode_array does, and every loaded index answers as the brute force over
    those arrays, ties and the topology ranking included."""
    rng = np.random.default_rng(seed)
    ids, recs = random_records(rng, n, grid)
    monkeypatch.setattr(columns, "BLOCK", block)
    path = write_db(tmp_path_factory.mktemp("db"), grid, ids, recs, columns=stored)
    reader = DatabaseReader(path)
    try:
        row_ids, arrays, read = columns.read_arrays(reader)
        loaded = indexes.build_indexes(reader)
    finally:
        reader.close()
    assert read.source == ("columns" if stored else "records") and not read.unusable
    assert row_ids.tolist() == ids
    for v in VARIANTS:
        want = reference_arrays(recs, v, grid)
        got = arrays[v]
        for name, ref in want.items():
            val = getattr(got, name)
            assert (val is None) == (ref is None), (v, name)
            if ref is not None:
                assert val.dtype == ref.dtype and np.array_equal(val, ref), (v, name)
        index = loaded[v].index
        assert np.array_equal(loaded[v].row_ids, row_ids)
        for _ in range(4):
            k = int(rng.integers(1, 6))
            qgenus = [None, 0, 1][int(rng.integers(3))]
            if v.startswith("moment"):
                q = np.sort(rng.integers(1, 5, size=3) / 4.0)
                brute = BruteForceMoment(want["moments"], want["genus"])
                assert list(index.search(q, k=k, genus=qgenus)) == list(brute.search(q, k=k, genus=qgenus))
                continue
            improved = v.startswith("improved")
            brute = BruteForceVoxel(want["bits"], grid, want.get("centroids"), want.get("offsets"), want["genus"])
            frames = query_frames(rng, grid, want["bits"], improved)
            assert list(index.search(frames, k=k, genus=qgenus)) == list(brute.search(frames, k=k, genus=qgenus))


def test_relayout_in_blocks_equals_brute_force(monkeypatch):
    """The improved index re-lays its centroid rows in bucket order block by block: any block size
    gives the brute force's answers."""
    import service.index.voxel as voxel

    rng = np.random.default_rng(5)
    grid = 6
    ids, recs = random_records(rng, 300, grid, gaps=False)
    ref = reference_arrays(recs, "improved_voxel/surface", grid)
    brute = BruteForceVoxel(ref["bits"], grid, ref["centroids"], ref["offsets"])
    queries = [query_frames(rng, grid, ref["bits"], True) for _ in range(20)]
    want = [list(brute.search(q, k=4)) for q in queries]
    for block in (1, 2, 7, 64, 1 << 16):
        monkeypatch.setattr(voxel, "_RELAYOUT_BLOCK", block)
        index = VoxelIndex(ref["bits"], grid, ref["centroids"], ref["offsets"])
        assert [list(index.search(q, k=4)) for q in queries] == want, block


def assert_refused(path: str, message: str) -> None:
    """build_indexes of the database at ``path`` raises CorruptDatabaseError matching ``message``."""
    reader = DatabaseReader(path)
    try:
        with pytest.raises(CorruptDatabaseError, match=message):
            indexes.build_indexes(reader)
    finally:
        reader.close()


@pytest.mark.parametrize("fault, message", [
    (lambda r: r.pop("voxel/nodes"), r"descriptors 2: no variant voxel/nodes"),
    (lambda r: r["voxel/surface"].update(bits={"dtype": "|u1", "shape": [3], "data": b"abc"}),
     r"descriptors 2: voxel/surface.bits: shape must be"),
    (lambda r: r["improved_voxel/surface"]["centroids"].update(dtype="<f4"),
     r"descriptors 2: improved_voxel/surface.centroids: dtype must be <f8"),
    (lambda r: r["moment/surface"].pop("moments"), r"descriptors 2: variant moment/surface: no moments"),
    (lambda r: r["improved_voxel/nodes"].update(centroids=typed(np.zeros((1, 3)), "<f8")),
     r"descriptors 2: improved_voxel/nodes.centroids: 1 rows for \d+ occupied cells"),
    (lambda r: r["voxel/surface"].update(genus=-5), r"voxel/surface.genus must be an integer"),
    (lambda r: r.update({"voxel/surface": 3}), r"descriptors 2: variant voxel/surface is not a map"),
])
def test_malformed_records_are_named(tmp_path, fault, message):
    rng = np.random.default_rng(1)
    ids, recs = random_records(rng, 5, 4, gaps=False)
    for r in recs:  # a known genus everywhere, so that a bad one is not the only one
        for v in VARIANTS:
            r[v]["genus"] = 0
    fault(recs[2])
    assert_refused(write_db(tmp_path / "db", 4, ids, recs), message)


@pytest.mark.parametrize("grid, variants, message", [
    (None, VARIANTS, r"grid must be an integer in 4..32, got None"),
    (10, (), r"lists no descriptor variant"),
    (10, ("shape/surface",), r"unknown descriptor variant 'shape/surface'"),
])
def test_malformed_manifests_are_refused(tmp_path, grid, variants, message):
    assert_refused(write_db(tmp_path / "db", grid, [], [], variants), message)


def test_index_bytes_are_the_layout():
    """What an index holds, counted from the layout: the improved kind holds 12 bytes per occupied cell
    (float32 centroids) and no per-cell index; every entry has its words, id, count (and row offset, genus)."""
    rng = np.random.default_rng(2)
    grid, n = 10, 500
    flags = rng.random((n, grid ** 3)) < rng.uniform(0.02, 0.3, size=(n, 1))
    bits = np.packbits(flags, axis=1, bitorder="little")
    counts = flags.sum(axis=1)
    offsets = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    cents = rng.random((int(offsets[-1]), 3)).astype(np.float32)
    genus = rng.integers(-1, 2, size=n)
    words = (grid ** 3 + 63) // 64
    buckets = np.unique(counts).size
    tables = 8 * buckets + 8 * (buckets + 1) + 8 * buckets  # counts, starts, sizes of the buckets
    plain = VoxelIndex(bits, grid, genus=genus)
    assert plain.nbytes == n * (8 * words + 8 + 8 + 4) + tables
    improved = VoxelIndex(bits, grid, cents, offsets, genus)
    assert improved.nbytes == n * (8 * words + 8 + 8 + 4) + tables + 8 * (n + 1) + 12 * int(offsets[-1])
    moments = MomentIndex(np.sort(rng.random((n, 3)), axis=1), genus)
    assert moments.nbytes == n * (8 + 24 + 8 + 4)


def test_scan_refuses_counts_that_are_not_the_popcounts():
    """The scan finds an entry's centroid rows by the rank of a cell among its set bits: counts that
    disagree with the words would read other entries' rows, so the compiled scan refuses them."""
    words = np.array([[0b1011]], dtype=np.uint64)
    ids = np.zeros(1, dtype=np.int64)
    bcounts = np.array([4], dtype=np.int64)
    starts = np.array([0, 1], dtype=np.int64)
    counts = np.array([4], dtype=np.int64)  # popcount is 3
    cents = np.full((4, 3), 0.5, dtype=np.float32)
    row_off = np.array([0, 4], dtype=np.int64)
    with pytest.raises(ValueError, match="popcounts"):
        VoxelScan(4, words, counts, ids, bcounts, starts, cents, row_off, SQRT3, BOUND_SLACK)
    with pytest.raises(ValueError, match="row_off must start at 0"):
        VoxelScan(4, words, np.array([3], dtype=np.int64), ids, np.array([3], dtype=np.int64), starts, cents,
                  np.array([1, 4], dtype=np.int64), SQRT3, BOUND_SLACK)
