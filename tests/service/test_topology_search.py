"""Retrieval that respects topology: a convex query is never answered by an entry with a hole.

References: the genus of each entry's stored surface (``surface_topology`` of
its payload surface) and of each query, and the descriptor distance itself
(the tests first check that, without the topology term, the holed entry is
the nearest). Exact search under the combined ranking is checked against
brute force in tests/service/test_index.py; here the service's paths
(Python and compiled) on a database whose records carry the genus, and one
whose records predate it (no filtering).
"""

from __future__ import annotations

from pathlib import Path

import msgpack
import numpy as np
import pytest
import trimesh
from support import _open_rw, _rewrite_manifest, copy_db, tiny_db

from service import fastpath, matching
from service.codecs import MSGPACK, decode_body, dumps
from service.index import BruteForceMoment, BruteForceVoxel, MomentIndex, VoxelIndex
from service.settings import Settings
from service.state import LoadedDatabase
from shapedb.geometry import describe, distance, surface_topology
from shapedb.payload import decode_physics
from shapedb.wire import descriptor_to_wire
from store import layout
from tests.sdk.test_query_mass import voronoi_fragment

SETTINGS = Settings()
KINDS = ("moment", "voxel", "improved_voxel")


def flat_convex_fragment(seed=0):
    """The convex hull of points of a torus: flat, convex, close in shape to the torus itself."""
    torus = trimesh.creation.torus(1.0, 0.35)
    rng = np.random.default_rng(seed)
    return trimesh.convex.convex_hull(torus.vertices[rng.choice(len(torus.vertices), 200, replace=False)])


def _rows(descs):
    """(bits (N, B), centroids, offsets) of canonical descriptors."""
    bits = np.array([d.frames[0].bits for d in descs])
    cents = [d.frames[0].centroids for d in descs]
    if cents[0] is None:
        return bits, None, None
    offsets = np.concatenate(([0], np.cumsum([len(c) for c in cents]))).astype(np.int64)
    return bits, np.concatenate(cents).astype(np.float32), offsets


@pytest.mark.parametrize("kind", KINDS)
def test_convex_fragment_never_gets_the_torus(kind):
    torus = trimesh.creation.torus(1.0, 0.35)
    box = trimesh.creation.box((3.0, 0.8, 0.8))
    entries = [describe(m.vertices, m.faces, kind=kind) for m in (torus, box)]
    genus = np.array([d.genus for d in entries])
    assert genus.tolist() == [1, 0]
    frag = flat_convex_fragment()
    q = describe(frag.vertices, frag.faces, kind=kind)
    assert q.genus == 0
    d_torus, d_box = (distance(q, e.canonical())[0] for e in entries)
    assert d_torus < d_box  # the descriptor alone would answer with the torus
    if kind == "moment":
        moments = np.array([e.moments for e in entries])
        index, brute = MomentIndex(moments, genus), BruteForceMoment(moments, genus)
        plain = MomentIndex(moments).search(q.moments[None], k=1)
        got = index.search(q.moments[None], k=2, genus=q.genus)
        assert list(got) == list(brute.search(q.moments[None], k=2, genus=q.genus))
    else:
        bits, cents, offsets = _rows(entries)
        frames = [(f.bits, f.centroids) for f in q.frames]
        index = VoxelIndex(bits, q.grid, cents, offsets, genus)
        plain = VoxelIndex(bits, q.grid, cents, offsets).search(frames, k=1)
        got = index.search(frames, k=2, genus=q.genus)
        assert list(got) == list(BruteForceVoxel(bits, q.grid, cents, offsets, genus).search(frames, k=2,
                                                                                            genus=q.genus))
        assert list(index.search(frames, k=2, mode="paper", radius=10**4, genus=q.genus)) == list(got)
    assert plain[0].entry_id == 0
    assert [h.entry_id for h in got] == [1, 0]  # the box, then (only because k exceeds the convex entries) the torus
    assert got[0].distance == pytest.approx(d_box, abs=1e-6)
    query = q.moments[None] if kind == "moment" else frames
    assert index.search(query, k=1)[0].entry_id == 0  # a query of unknown genus: the distance alone
    assert index.search(query, k=1, genus=1)[0].entry_id == 0  # a holed query: the holed entry


# ------------------------------------------------ the service on a tagged tiny database

def _entry_genus(reader):
    """Entry id -> genus of its stored surface."""
    out = {}
    for i, _ in reader.iter_descriptors():
        ph = decode_physics(reader.payload_bytes(i))
        out[i] = surface_topology(ph.surface_faces, len(ph.surface_vertices))[1]
    return out


def _retagged(dst, genus):
    """A copy of the tiny database whose descriptor records carry ``genus`` (id -> int), or none (None)."""
    copy_db(Path(tiny_db()), dst)
    env, handles = _open_rw(dst)
    try:
        with env.begin(write=True) as txn:
            for key, raw in list(txn.cursor(db=handles[layout.DB_DESCRIPTORS])):
                rec = msgpack.unpackb(raw, raw=False)
                for v in rec.values():
                    v.pop("genus", None)
                    if genus is not None:
                        v["genus"] = int(genus[layout.decode_id(key)])
                txn.put(key, msgpack.packb(rec, use_bin_type=True), db=handles[layout.DB_DESCRIPTORS])
        _rewrite_manifest(env, handles, name="tagged" if genus is not None else "untagged")
    finally:
        env.close()
    return LoadedDatabase(str(dst), max_readers=8)


@pytest.fixture(scope="module")
def dbs(tmp_path_factory):
    """(tagged, untagged, genus by entry id): copies of the tiny database whose descriptor records carry
    the genus of each entry's stored surface (as the builder writes them), and none (an older build)."""
    built = LoadedDatabase(tiny_db(), max_readers=8)
    genus = _entry_genus(built.reader)
    built.retire()
    root = tmp_path_factory.mktemp("topology")
    tagged, untagged = _retagged(root / "tagged", genus), _retagged(root / "untagged", None)
    yield tagged, untagged, genus
    tagged.retire()
    untagged.retire()


def test_built_records_carry_the_surface_genus():
    """Where the tiny database's records carry a genus (builds since descriptor_record stores it), it is
    the genus of the entry's stored surface."""
    from store import DatabaseReader

    reader = DatabaseReader(tiny_db())
    try:
        genus = _entry_genus(reader)
        stored = {i: {r.get("genus") for r in rec.values()} for i, rec in reader.iter_descriptors()}
    finally:
        reader.close()
    if all(s == {None} for s in stored.values()):
        pytest.skip("the tiny database predates genus in descriptor records")
    assert all(s == {genus[i]} for i, s in stored.items())


def _queries():
    """Convex fragments, posed: Voronoi cells and flat hulls of tori (what fracture produces)."""
    rng = np.random.default_rng(11)
    meshes = [voronoi_fragment(seed) for seed in range(6)] + [flat_convex_fragment(seed) for seed in range(4)]
    for m in meshes:
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        yield m.vertices @ q.T * rng.uniform(0.2, 5.0) + rng.normal(size=3), np.asarray(m.faces)


def _answer(db, d, k):
    raw = msgpack.packb({"descriptor": descriptor_to_wire(d, True), "k": k, "include_physics": False},
                        use_bin_type=True)
    tree = matching.run(db, matching.parse_request(decode_body(raw, MSGPACK), db, SETTINGS), SETTINGS)
    fast = fastpath.respond(db, raw, SETTINGS, lambda *a: None)
    assert fast is not None
    tree["search"]["micros"] = msgpack.unpackb(fast)["search"]["micros"]
    assert fast == dumps(tree, True)  # the compiled path ranks the same way, byte for byte
    return tree


@pytest.mark.parametrize("kind", KINDS)
def test_fragments_are_answered_by_convex_entries(dbs, kind):
    tagged, untagged, genus = dbs
    n_convex = sum(g == 0 for g in genus.values())
    holed_untagged = 0
    for v, f in _queries():
        d = describe(v, f, kind=kind, grid=tagged.grid)
        assert d.genus == 0
        tree = _answer(tagged, d, k=n_convex)
        assert all(genus[h["entry_id"]] == 0 for h in tree["hits"])
        assert len(tree["hits"]) == n_convex
        holed_untagged += genus[_answer(untagged, d, k=1)["entry_id"]] != 0
    # how often the descriptor alone (records without the genus: no filtering) answers with a hole
    print(f"{kind}: {holed_untagged} of 10 fragments answered by a holed entry without the topology term")


def test_holed_query_gets_holed_entries(dbs):
    tagged, _, genus = dbs
    torus = trimesh.creation.torus(1.0, 0.3)
    d = describe(torus.vertices * 1.7, torus.faces, grid=tagged.grid)
    n_holed = sum(g == 1 for g in genus.values())
    tree = _answer(tagged, d, k=n_holed + 2)
    got = [genus[h["entry_id"]] for h in tree["hits"]]
    assert got[:n_holed] == [1] * n_holed and got[n_holed:] == [0, 0]


def test_records_without_genus_are_not_filtered(dbs):
    """A database built before records carried the genus: every entry's genus is unknown, so the
    answer is the nearest by distance alone, as before (the same hits with and without a query genus)."""
    _, untagged, _ = dbs
    frag = flat_convex_fragment()
    d = describe(frag.vertices, frag.faces, grid=untagged.grid)
    bare = type(d)(**{**d.__dict__, "genus": None})
    assert _answer(untagged, d, k=5)["hits"] == _answer(untagged, bare, k=5)["hits"]


def test_builder_records_carry_the_genus():
    """builder.pipeline.descriptor_record stores the surface's genus in every variant's record."""
    from builder.pipeline import descriptor_record
    from shapedb.geometry import prepare_solid

    torus = trimesh.creation.torus(1.0, 0.3)
    rec = descriptor_record(prepare_solid(torus.vertices, torus.faces), 10)
    assert rec and all(r["genus"] == 1 for r in rec.values())
