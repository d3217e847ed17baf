"""Property tests of service.index against a plain-Python set-logic reference.

The reference below shares no code with the index: it unpacks each descriptor
into a Python ``set`` of cells and a ``dict`` of centroids, computes eq. 4/5/6
pair by pair, and ranks with ``sorted``. Databases are drawn with clustered
counts (entries derived from a few base shapes by a few flips, duplicates,
coarse or shared centroids) so that buckets hold several entries and exact
ties occur; ties must go to the lowest entry id, then the lowest frame.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from service.index import (
    BruteForceMoment,
    BruteForceVoxel,
    Hit,
    IndexBuildError,
    IndexQueryError,
    MomentIndex,
    SearchResult,
    VoxelIndex,
    bitops,
)
from service.index.distance import (
    improved_count_bound,
    improved_occupancy_bound,
    voxel_count_bound,
)

#: Distances of the index and of the reference must agree this closely.
DIST_TOL = 1e-12
SETTINGS = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --------------------------------------------------------------- reference

def ref_cells(bits: np.ndarray, n: int) -> list[int]:
    """Occupied cells of packed ``bits``, by testing each bit in Python."""
    return [i for i in range(n ** 3) if (int(bits[i // 8]) >> (i % 8)) & 1]


def ref_voxel(A: set, B: set) -> float:
    union = len(A | B)
    return len(A ^ B) / union if union else 0.0


def ref_improved(A: set, ca: dict, B: set, cb: dict) -> float:
    s = 0.0
    for i in sorted(A & B):  # sequential, increasing cell order
        dx = ca[i][0] - cb[i][0]
        dy = ca[i][1] - cb[i][1]
        dz = ca[i][2] - cb[i][2]
        s += math.sqrt(dx * dx + dy * dy + dz * dz)
    denom = len(A) + len(B)
    return (len(A ^ B) + s / math.sqrt(3.0)) / denom if denom else 0.0


def ref_entries(bits, n, centroids=None, offsets=None):
    out = []
    for j in range(bits.shape[0]):
        cells = ref_cells(bits[j], n)
        cent = None
        if centroids is not None:
            rows = centroids[offsets[j]:offsets[j + 1]]
            cent = {c: tuple(float(v) for v in rows[r]) for r, c in enumerate(cells)}
        out.append((set(cells), cent))
    return out


def ref_mismatch(genus, j, qgenus):
    """The topology term of the combined ranking: 1 when both genera are known and differ."""
    return int(genus is not None and qgenus is not None and genus[j] >= 0 and genus[j] != qgenus)


def ref_search(entries, frames, n, k, window=None, genus=None, qgenus=None):
    """Brute-force argmin in id order, under the combined ranking (mismatch, distance, id, frame).

    ``window``: only entries whose count is within ``window`` of some frame's
    count take part (the paper's empty-cell window); their distance is still
    the minimum over all frames. ``genus`` (entries, -1 unknown) and
    ``qgenus`` (the query's, None unknown): the topology term.
    """
    qs = []
    for bits, cents in frames:
        cells = ref_cells(bits, n)
        qc = None if cents is None else {c: tuple(float(v) for v in cents[r]) for r, c in enumerate(cells)}
        qs.append((set(cells), qc))
    ranked = []
    for j, (A, ca) in enumerate(entries):
        if window is not None and all(abs(len(A) - len(Q)) > window for Q, _ in qs):
            continue
        best = None
        for f, (Q, qc) in enumerate(qs):
            v = ref_voxel(A, Q) if ca is None else ref_improved(Q, qc, A, ca)
            if best is None or v < best[0]:
                best = (v, f)
        ranked.append((ref_mismatch(genus, j, qgenus), best[0], j, best[1]))
    ranked.sort()
    return [(j, v, f) for _, v, j, f in ranked[:k]]


def ref_moment_search(db, query, k, genus=None, qgenus=None):
    q = np.asarray(query, dtype=np.float64).reshape(-1, 3)
    ranked = []
    for j, row in enumerate(db):
        best = None
        for f, qf in enumerate(q):
            dx, dy, dz = (float(row[i]) - float(qf[i]) for i in range(3))
            v = dx * dx + dy * dy + dz * dz
            if best is None or v < best[0]:
                best = (v, f)
        ranked.append((ref_mismatch(genus, j, qgenus), best[0], j, best[1]))
    ranked.sort()
    return [(j, v, f) for _, v, j, f in ranked[:k]]


def assert_same(got, want):
    got = list(got)
    assert [(h.entry_id, h.frame_index) for h in got] == [(j, f) for j, _, f in want], (got, want)
    for h, (_, v, _) in zip(got, want):
        assert abs(h.distance - v) <= DIST_TOL


# --------------------------------------------------------------- generators

def pack(flags: np.ndarray) -> np.ndarray:
    return np.packbits(flags, axis=-1, bitorder="little")


def f32(x: np.ndarray) -> np.ndarray:
    """Round to float32 values (as the database stores), kept as float64."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def draw_centroids(rng, mode, a, base_cent=None, cells=None):
    if mode == "coarse":
        return rng.integers(0, 3, size=(a, 3)) / 2.0
    if mode == "shared" and base_cent is not None:
        return base_cent[cells]
    return f32(rng.random((a, 3)))


@st.composite
def voxel_cases(draw, improved: bool):
    n = draw(st.integers(4, 12))
    n_entries = draw(st.integers(1, 60))
    n_base = draw(st.integers(1, 5))
    density = draw(st.floats(0.01, 0.7))
    flip_max = draw(st.integers(0, 6))
    dup_prob = draw(st.sampled_from([0.0, 0.2, 0.5]))
    cent_mode = draw(st.sampled_from(["random", "coarse", "shared"]))
    n_frames = draw(st.integers(1, 4))
    k = draw(st.integers(1, 5))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    cells = n ** 3

    base = rng.random((n_base, cells)) < density * rng.uniform(0.5, 1.5, size=(n_base, 1))
    if rng.random() < 0.1:
        base[0] = False  # empty shapes occur
    if cent_mode == "coarse":
        base_cent = rng.integers(0, 3, (n_base, cells, 3)) / 2.0
    else:
        base_cent = f32(rng.random((n_base, cells, 3)))
    flags = np.zeros((n_entries, cells), dtype=bool)
    cents = []
    for j in range(n_entries):
        if j and rng.random() < dup_prob:
            i = int(rng.integers(j))
            flags[j] = flags[i]
            cents.append(cents[i].copy())
            continue
        b = int(rng.integers(n_base))
        flags[j] = base[b]
        flip = rng.integers(0, cells, size=int(rng.integers(0, flip_max + 1)))
        flags[j, flip] ^= True
        idx = np.flatnonzero(flags[j])
        cents.append(draw_centroids(rng, cent_mode, idx.size, base_cent[b], idx))
    bits = pack(flags)
    db = dict(bits=bits, grid=n)
    if improved:
        counts = flags.sum(axis=1)
        db["offsets"] = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
        db["centroids"] = np.concatenate(cents + [np.empty((0, 3))]).astype(np.float32)

    frames = []
    for _ in range(n_frames):
        how = rng.choice(["entry", "base", "random", "empty"], p=[0.5, 0.25, 0.2, 0.05])
        if how == "entry":
            j = int(rng.integers(n_entries))
            f = flags[j].copy()
            f[rng.integers(0, cells, size=int(rng.integers(0, 3)))] ^= True
            ref_c = np.zeros((cells, 3))
            ref_c[np.flatnonzero(flags[j])] = cents[j]
        elif how == "base":
            b = int(rng.integers(n_base))
            f = base[b].copy()
            ref_c = base_cent[b]
        elif how == "random":
            f = rng.random(cells) < rng.uniform(0.01, 0.7)
            ref_c = rng.random((cells, 3))
        else:
            f = np.zeros(cells, dtype=bool)
            ref_c = np.zeros((cells, 3))
        idx = np.flatnonzero(f)
        if improved:
            c = ref_c[idx] if rng.random() < 0.7 else draw_centroids(rng, cent_mode, idx.size)
            dtype = np.float64 if rng.random() < 0.8 else np.float32
            frames.append((pack(f), np.asarray(c, dtype=dtype)))
        else:
            frames.append((pack(f), None))
    return db, frames, k


# --------------------------------------------------------------- voxel search

@pytest.mark.parametrize("improved", [False, True], ids=["voxel", "improved"])
@SETTINGS
@given(data=st.data())
def test_exact_mode_equals_reference(improved, data):
    db, frames, k = data.draw(voxel_cases(improved))
    index = VoxelIndex(**db)
    brute = BruteForceVoxel(**db)
    entries = ref_entries(db["bits"], db["grid"], db.get("centroids"), db.get("offsets"))
    want = ref_search(entries, frames, db["grid"], k)
    got = index.search(frames, k=k)
    assert_same(got, want)
    assert_same(brute.search(frames, k=k), want)
    assert got.stats.buckets_visited <= got.stats.buckets_total == index.n_buckets
    assert got.stats.entries_scanned <= len(index)
    # Stronger than DIST_TOL: the evaluation order is fixed (see
    # service.index.distance), so the values are bit-identical to the
    # sequential reference. This is what makes ties reproducible.
    assert [h.distance for h in got] == [v for _, v, _ in want]


@pytest.mark.parametrize("improved", [False, True], ids=["voxel", "improved"])
@SETTINGS
@given(data=st.data(), radius=st.integers(0, 8))
def test_paper_mode_scans_the_window(improved, data, radius):
    db, frames, k = data.draw(voxel_cases(improved))
    index = VoxelIndex(**db)
    entries = ref_entries(db["bits"], db["grid"], db.get("centroids"), db.get("offsets"))
    paper = index.search(frames, k=k, mode="paper", radius=radius)
    exact = index.search(frames, k=k)
    # The paper's window: entries whose empty-cell count is within r of a
    # frame's (the frame's distance counts only for those entries).
    assert_same(paper, ref_search(entries, frames, db["grid"], k, window=radius))
    assert len(paper) <= len(exact)
    for p, e in zip(paper, exact):
        assert p.distance >= e.distance - DIST_TOL
    wide = index.search(frames, k=k, mode="paper", radius=db["grid"] ** 3)
    assert list(wide) == list(exact)


@st.composite
def genus_cases(draw, n_entries):
    """Entries' genus (None, or (N,) int with -1 unknown) and the query's (None or an int)."""
    if draw(st.integers(0, 9)) == 0:
        genus = None
    else:
        rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
        genus = rng.choice([-1, 0, 1, 2], size=n_entries, p=draw(st.sampled_from(
            [[0.1, 0.6, 0.3, 0.0], [0.0, 0.5, 0.5, 0.0], [0.3, 0.3, 0.2, 0.2], [0.0, 0.95, 0.05, 0.0]])))
    qgenus = draw(st.sampled_from([None, 0, 1, 2, 5]))
    return genus, qgenus


@pytest.mark.parametrize("improved", [False, True], ids=["voxel", "improved"])
@SETTINGS
@given(data=st.data())
def test_exact_mode_equals_reference_under_the_topology_ranking(improved, data):
    """mode=exact is brute force under (mismatch, distance, id, frame), also when fewer than k entries
    match the query's genus (then the best of the others follow), and paper mode is its window."""
    db, frames, k = data.draw(voxel_cases(improved))
    n_entries = db["bits"].shape[0]
    genus, qgenus = data.draw(genus_cases(n_entries))
    k = data.draw(st.sampled_from([k, n_entries, n_entries + 3]))
    index = VoxelIndex(**db, genus=genus)
    entries = ref_entries(db["bits"], db["grid"], db.get("centroids"), db.get("offsets"))
    want = ref_search(entries, frames, db["grid"], k, genus=genus, qgenus=qgenus)
    got = index.search(frames, k=k, genus=qgenus)
    assert_same(got, want)
    assert [h.distance for h in got] == [v for _, v, _ in want]
    assert got.stats.entries_scanned <= len(index)  # each entry in one pass at most
    assert_same(BruteForceVoxel(**db, genus=genus).search(frames, k=k, genus=qgenus), want)
    radius = data.draw(st.integers(0, 8))
    assert_same(index.search(frames, k=k, mode="paper", radius=radius, genus=qgenus),
                ref_search(entries, frames, db["grid"], k, window=radius, genus=genus, qgenus=qgenus))
    if genus is None or qgenus is None:  # no topology term: the plain ranking
        assert list(got) == list(VoxelIndex(**db).search(frames, k=k))


def test_exact_prunes_on_separated_counts():
    """Buckets far from the query in count are skipped once a match is found."""
    n = 10
    rng = np.random.default_rng(3)
    flags = np.zeros((200, n ** 3), dtype=bool)
    for j in range(200):
        flags[j, rng.choice(n ** 3, size=20 + 4 * j, replace=False)] = True
    index = VoxelIndex(pack(flags), n)
    res = index.search([pack(flags[100])], k=1)
    assert res[0] == Hit(100, 0.0, 0)
    assert res.stats.buckets_visited == 1
    assert res.stats.entries_scanned == 1


def test_duplicates_tie_to_lowest_id_and_frame():
    n = 4
    flags = np.zeros((5, n ** 3), dtype=bool)
    flags[:, :10] = True
    flags[1, 10] = True  # entry 1 differs; 0, 2, 3, 4 are identical
    bits = pack(flags)
    index = VoxelIndex(bits, n)
    q = pack(flags[3])
    res = index.search([pack(flags[1]), q, q], k=3)
    assert list(res) == [(0, 0.0, 1), (1, 0.0, 0), (2, 0.0, 1)]


def test_empty_shapes_convention():
    """Both empty: distance 0; one empty: distance 1 (both kinds)."""
    n = 4
    flags = np.zeros((2, n ** 3), dtype=bool)
    flags[1, 5] = True
    bits = pack(flags)
    offsets = np.array([0, 0, 1], dtype=np.int64)
    cents = np.full((1, 3), 0.5, dtype=np.float32)
    empty = pack(np.zeros(n ** 3, dtype=bool))
    for index, frame in [(VoxelIndex(bits, n), (empty, None)),
                         (VoxelIndex(bits, n, cents, offsets), (empty, np.empty((0, 3))))]:
        assert list(index.search([frame], k=2)) == [(0, 0.0, 0), (1, 1.0, 0)]


# --------------------------------------------------------------- bounds

@settings(max_examples=300, deadline=None)
@given(n=st.integers(4, 8), p=st.floats(0.0, 1.0), q=st.floats(0.0, 1.0),
       coarse=st.booleans(), seed=st.integers(0, 2 ** 32 - 1))
def test_bounds_are_lower_bounds(n, p, q, coarse, seed):
    rng = np.random.default_rng(seed)
    cells = n ** 3
    fa = rng.random(cells) < p
    fb = fa.copy() if rng.random() < 0.3 else rng.random(cells) < q
    fb[rng.integers(0, cells, size=3)] ^= True
    A, B = set(np.flatnonzero(fa).tolist()), set(np.flatnonzero(fb).tolist())
    make = (lambda: tuple(rng.integers(0, 3, 3) / 2.0)) if coarse else (lambda: tuple(rng.random(3)))
    ca = {i: make() for i in A}
    cb = {i: make() for i in B}
    a, b, c = len(A), len(B), len(A & B)
    v = ref_voxel(A, B)
    w = ref_improved(A, ca, B, cb)
    assert 0.0 <= v <= 1.0 and 0.0 <= w <= 1.0 + 1e-15
    assert float(voxel_count_bound(a, b)) <= v
    assert float(improved_count_bound(a, b)) <= float(improved_occupancy_bound(a, b, c)) <= w


def test_improved_pruning_survives_extreme_centroids():
    """Centroid terms of exactly 1 (opposite cell corners): the largest a pair can add; still exact."""
    n = 4
    flags = np.zeros((2, n ** 3), dtype=bool)
    flags[0, :20] = True                     # same cells as the query, far centroids
    flags[1, list(range(16)) + [20, 21, 22, 23]] = True  # 8 cells differ, equal centroids
    offsets = np.array([0, 20, 40], dtype=np.int64)
    cents = np.concatenate((np.ones((20, 3)), np.zeros((20, 3)))).astype(np.float32)
    index = VoxelIndex(pack(flags), n, cents, offsets)
    q = (pack(flags[0]), np.zeros((20, 3)))
    assert list(index.search([q], k=1)) == [(1, 8 / 40, 0)]
    two = index.search([q], k=2)
    assert [h.entry_id for h in two] == [1, 0]
    assert two[1].distance == pytest.approx(0.5, abs=DIST_TOL)


# --------------------------------------------------------------- moments

@st.composite
def moment_cases(draw):
    n_entries = draw(st.integers(1, 300))
    coarse = draw(st.booleans())
    n_frames = draw(st.integers(1, 3))
    k = draw(st.integers(1, 5))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    if coarse:  # many exact ties and equal first components
        db = rng.integers(0, 6, size=(n_entries, 3)) / 4.0
        q = rng.integers(0, 6, size=(n_frames, 3)) / 4.0
    else:
        db = rng.gamma(2.0, 0.1, size=(n_entries, 3))
        q = rng.gamma(2.0, 0.1, size=(n_frames, 3))
    if rng.random() < 0.3:
        q[0] = db[int(rng.integers(n_entries))]
    db = np.sort(db, axis=1)
    q = np.sort(q, axis=1)
    return db, (q[0] if n_frames == 1 and rng.random() < 0.5 else q), k


@settings(max_examples=200, deadline=None)
@given(case=moment_cases())
def test_moment_index_equals_reference(case):
    db, q, k = case
    want = ref_moment_search(db, q, k)
    got = MomentIndex(db).search(q, k=k)
    assert_same(got, want)
    assert [h.distance for h in got] == [v for _, v, _ in want]
    assert_same(BruteForceMoment(db).search(q, k=k), want)


@settings(max_examples=200, deadline=None)
@given(case=moment_cases(), data=st.data())
def test_moment_index_equals_reference_under_the_topology_ranking(case, data):
    db, q, k = case
    genus, qgenus = data.draw(genus_cases(len(db)))
    k = data.draw(st.sampled_from([k, len(db), len(db) + 2]))
    want = ref_moment_search(db, q, k, genus, qgenus)
    got = MomentIndex(db, genus).search(q, k=k, genus=qgenus)
    assert_same(got, want)
    assert got.stats.entries_scanned <= len(db)
    assert [h.distance for h in got] == [v for _, v, _ in want]
    assert_same(BruteForceMoment(db, genus).search(q, k=k, genus=qgenus), want)


def test_moment_index_scans_little_of_a_large_database():
    rng = np.random.default_rng(0)
    db = np.sort(rng.gamma(2.0, 0.1, size=(20000, 3)), axis=1)
    index = MomentIndex(db)
    res = index.search(db[1234], k=1)
    assert res[0] == Hit(1234, 0.0, 0)
    assert res.stats.entries_scanned < len(index)


# --------------------------------------------------------------- bitops

@settings(max_examples=100, deadline=None)
@given(n=st.integers(4, 32), p=st.floats(0.0, 1.0), seed=st.integers(0, 2 ** 32 - 1))
def test_bitops_match_bool_arrays(n, p, seed):
    rng = np.random.default_rng(seed)
    flags = rng.random((3, n ** 3)) < p
    bits = pack(flags)
    assert bits.shape == (3, bitops.n_bytes(n))
    words = bitops.pack_words(bits)
    assert words.dtype == np.uint64 and words.shape == (3, bitops.n_words(bits.shape[1]))
    np.testing.assert_array_equal(bitops.popcount(words), flags.sum(axis=1))
    np.testing.assert_array_equal(bitops.and_count(words, words[0]), (flags & flags[0]).sum(axis=1))
    np.testing.assert_array_equal(bitops.xor_count(words, words[0]), (flags ^ flags[0]).sum(axis=1))
    np.testing.assert_array_equal(
        bitops.and_count_wordmajor(bitops.to_wordmajor(words), words[1]), (flags & flags[1]).sum(axis=1))
    np.testing.assert_array_equal(bitops.unpack_cells(bits[2], n ** 3), np.flatnonzero(flags[2]))
    rows, idx = bitops.unpack_cells_rows(bits, n ** 3)
    r, c = np.nonzero(flags)
    np.testing.assert_array_equal(rows, r)
    np.testing.assert_array_equal(idx, c)


# --------------------------------------------------------------- misc API

def test_result_is_a_sequence_and_index_reports_memory():
    n = 5
    rng = np.random.default_rng(1)
    flags = rng.random((30, n ** 3)) < 0.3
    counts = flags.sum(axis=1)
    offsets = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    cents = rng.random((offsets[-1], 3)).astype(np.float32)
    plain = VoxelIndex(pack(flags), n)
    improved = VoxelIndex(pack(flags), n, cents, offsets)
    assert plain.kind == "voxel" and improved.kind == "improved_voxel"
    assert plain.nbytes >= 30 * 8 * bitops.n_words(bitops.n_bytes(n))
    assert improved.nbytes > plain.nbytes + cents.nbytes
    assert int(plain.bucket_sizes.sum()) == 30 == len(plain)
    res = plain.search([pack(flags[7])], k=3)
    assert isinstance(res, SearchResult) and len(res) == 3
    assert res[0] == (7, 0.0, 0) and list(res)[0] == res.hits[0]


def test_empty_database():
    n = 4
    index = VoxelIndex(np.zeros((0, 8), dtype=np.uint8), n)
    assert list(index.search([np.zeros(8, np.uint8)], k=3)) == []
    assert list(MomentIndex(np.zeros((0, 3))).search(np.array([1.0, 2.0, 3.0]))) == []


# --------------------------------------------------------------- bad inputs

N10 = 125  # bytes for grid 10


def _good10():
    rng = np.random.default_rng(0)
    flags = rng.random((4, 1000)) < 0.2
    counts = flags.sum(axis=1)
    offsets = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    cents = rng.random((offsets[-1], 3)).astype(np.float32)
    return pack(flags), cents, offsets, flags


BITS, CENTS, OFFS, FLAGS = _good10()


@pytest.mark.parametrize("make, match", [
    (lambda: VoxelIndex(BITS[:, :124], 10), r"\(N, 125\) uint8 for grid 10, got \(4, 124\) uint8"),
    (lambda: VoxelIndex(BITS.astype(np.int64), 10), r"uint8"),
    (lambda: VoxelIndex(BITS[0], 10), r"\(N, 125\)"),
    (lambda: VoxelIndex(BITS, 3), r"grid must be an integer in 4..32"),
    (lambda: VoxelIndex(BITS, 33), r"grid"),
    (lambda: VoxelIndex(BITS, True), r"grid"),
    (lambda: VoxelIndex(np.full((1, 16), 255, np.uint8), 5), r"padding bits"),
    (lambda: VoxelIndex(BITS, 10, CENTS), r"together"),
    (lambda: VoxelIndex(BITS, 10, CENTS.astype(np.float64), OFFS), r"float32"),
    (lambda: VoxelIndex(BITS, 10, CENTS[:-1], OFFS), r"centroids must be \(\d+, 3\) float32"),
    (lambda: VoxelIndex(BITS, 10, CENTS, OFFS[:-1]), r"offsets must be \(5,\)"),
    (lambda: VoxelIndex(BITS, 10, CENTS, OFFS[::-1].copy()), r"offsets must start at 0"),
    (lambda: VoxelIndex(BITS, 10, CENTS * 3, OFFS), r"\[0, 1\]"),
    (lambda: VoxelIndex(BITS, 10, np.full_like(CENTS, np.nan), OFFS), r"finite"),
    (lambda: MomentIndex(np.ones((3, 2))), r"\(N, 3\) float64"),
    (lambda: MomentIndex(np.array([[3.0, 2.0, 1.0]])), r"sorted"),
    (lambda: MomentIndex(np.array([[np.inf, 2.0, 1.0]])), r"finite"),
])
def test_bad_database_raises(make, match):
    with pytest.raises(IndexBuildError, match=match):
        make()


PLAIN = VoxelIndex(BITS, 10)
IMPROVED = VoxelIndex(BITS, 10, CENTS, OFFS)
Q_CENT = np.full((int(FLAGS[0].sum()), 3), 0.5)


@pytest.mark.parametrize("call, match", [
    (lambda: PLAIN.search([(BITS[0][:124], None)]), r"frame 0: bits must be \(125,\) uint8 for grid 10, got \(124,\)"),
    (lambda: PLAIN.search([BITS[0], BITS[0].astype(np.int32)]), r"frame 1: bits must be \(125,\) uint8"),
    (lambda: PLAIN.search([]), r"1..16 frames"),
    (lambda: PLAIN.search([BITS[0]] * 17), r"1..16 frames"),
    (lambda: PLAIN.search(BITS[0]), r"list of \(bits, centroids\) pairs"),
    (lambda: PLAIN.search([(BITS[0], Q_CENT)]), r"no centroids"),
    (lambda: PLAIN.search([BITS[0]], k=0), r"k must be an integer >= 1"),
    (lambda: PLAIN.search([BITS[0]], k=1.5), r"k must be"),
    (lambda: PLAIN.search([BITS[0]], mode="approx"), r"mode must be one of"),
    (lambda: PLAIN.search([BITS[0]], mode="paper", radius=-1), r"radius"),
    (lambda: IMPROVED.search([(BITS[0], None)]), r"centroids must be \(\d+, 3\) float64"),
    (lambda: IMPROVED.search([(BITS[0], Q_CENT[:-1])]), r"centroids must be \(\d+, 3\)"),
    (lambda: IMPROVED.search([(BITS[0], Q_CENT.astype(np.int64))]), r"float64"),
    (lambda: IMPROVED.search([(BITS[0], Q_CENT + 2.0)]), r"\[0, 1\]"),
    (lambda: IMPROVED.search([(BITS[0], Q_CENT, 1)]), r"pair"),
    (lambda: MomentIndex(np.ones((2, 3))).search(np.ones(4)), r"\(3,\) or \(F, 3\) float64"),
    (lambda: MomentIndex(np.ones((2, 3))).search(np.array([3.0, 2.0, 1.0])), r"sorted"),
    (lambda: MomentIndex(np.ones((2, 3))).search(np.ones(3), k=0), r"k must be"),
])
def test_bad_query_raises(call, match):
    with pytest.raises(IndexQueryError, match=match):
        call()


def test_padding_bits_in_query_rejected():
    index = VoxelIndex(np.zeros((1, 16), np.uint8), 5)  # 125 cells: 3 padding bits
    bad = np.zeros(16, np.uint8)
    bad[-1] = 0x80
    with pytest.raises(IndexQueryError, match="padding"):
        index.search([bad])


def test_errors_are_value_errors():
    assert issubclass(IndexBuildError, ValueError) and issubclass(IndexQueryError, ValueError)


def test_concurrent_searches_equal_sequential():
    """The compiled scans run without the GIL: threads sharing one index get the sequential answers."""
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(11)
    n, m = 10, 3000
    flags = rng.random((m, n ** 3)) < rng.uniform(0.05, 0.4, size=(m, 1))
    bits = pack(flags)
    counts = flags.sum(axis=1)
    offsets = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    cents = rng.random((int(offsets[-1]), 3)).astype(np.float32)
    index = VoxelIndex(bits, n, cents, offsets)
    moments = MomentIndex(np.sort(rng.random((m, 3)), axis=1))
    queries = []
    for j in rng.integers(0, m, size=64):
        f = flags[j].copy()
        f[rng.integers(0, n ** 3, size=20)] ^= True
        queries.append([(pack(f), rng.random((int(f.sum()), 3)))])
    mq = [np.sort(rng.random(3)) for _ in range(64)]

    def run(i):
        return list(index.search(queries[i % 64], k=3)), list(moments.search(mq[i % 64], k=3))

    want = [run(i) for i in range(64)]
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(run, range(256)))
    assert all(g == want[i % 64] for i, g in enumerate(got))
