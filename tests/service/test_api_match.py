"""POST /v1/match and /v1/match/batch, GET /v1/entries, /v1/info, health and metrics, on a real uvicorn server.

Tolerances:
- exact mode vs the index's brute-force reference: same ids and frames, distances within 1e-12;
- reported distances vs the SDK's float64 distance to the reported entry's stored descriptor: ``F32_TOL``;
- frame=query inertia vs the SDK's surface mass properties of the query mesh (the query is a rotated,
  scaled, moved copy of an entry's surface): relative error (Frobenius) within
  ``FRAME_QUERY_TOL`` plus the entry's own tet-vs-surface inertia discrepancy (the tet mesh only
  approximates the surface); centre of mass within (the entry's own tet-vs-surface centre offset
  + 1e-6) x L.
"""

from __future__ import annotations

import base64

import httpx
import msgpack
import numpy as np
import pytest
import trimesh
from support import Server, derive_db, descriptors, make_root, payload_sha, post_json, post_msgpack, strip_timing

from service.index import BruteForceMoment, BruteForceVoxel, record_genus
from shapedb.geometry import describe, improved_voxel_distance, surface_mass_properties
from shapedb.payload import decode_physics
from shapedb.wire import decode_array, descriptor_to_wire, encode_array
from store import DatabaseReader
from tests.conftest import reference_shapes, rotation_from_quaternion

FRAME_QUERY_TOL = 0.01
#: The index keeps database centroids as float32: its distances differ from the SDK's float64 ones by this.
F32_TOL = 1e-6
MSGPACK = "application/msgpack"
VARIANTS = ["improved_voxel/surface", "voxel/surface", "improved_voxel/nodes", "voxel/nodes", "moment/surface"]


@pytest.fixture(scope="module")
def db_root(tmp_path_factory):
    """The tiny database with two entries removed: entry ids with gaps (index rows are not ids)."""
    root, db = make_root(tmp_path_factory.mktemp("match"))
    r = DatabaseReader(str(db))
    ids = [i for i, _ in r.iter_descriptors()]
    r.close()
    derive_db(db, root / "gappy", drop_ids=[ids[1], ids[len(ids) // 2]], name="gappy")
    return root, root / "gappy"


@pytest.fixture(scope="module")
def server(db_root):
    root, db = db_root
    with Server(db, root) as s:
        yield s


@pytest.fixture(scope="module")
def reader(db_root):
    r = DatabaseReader(str(db_root[1]))
    yield r
    r.close()


def unjson(tree, key=None):
    """A JSON response tree with base64 data turned back into bytes (the msgpack form)."""
    if isinstance(tree, dict):
        if set(tree) == {"dtype", "shape", "data"} and isinstance(tree["data"], str):
            return {**tree, "data": base64.b64decode(tree["data"])}
        return {k: unjson(v, k) for k, v in tree.items()}
    if isinstance(tree, list):
        return [unjson(v) for v in tree]
    if key == "physics" and isinstance(tree, str):
        return base64.b64decode(tree)
    return tree


def queries():
    """Reference meshes and rotated, scaled, moved copies (the SDK's slow-to-describe
    cylinder and disc left out to keep the module quick)."""
    out = []
    shapes = {k: m for k, m in reference_shapes().items() if k not in ("cylinder", "disc")}
    for i, (name, (v, f)) in enumerate(sorted(shapes.items())):
        R = rotation_from_quaternion([1.0, 0.3 * i, -0.2, 0.1 * i])
        out.append((name, v, f))
        out.append((name + "-moved", (v * (0.5 + 0.3 * i)) @ R.T + [i, -2.0, 0.5], f))
    return out


def entry_surface(reader, entry_id):
    ph = decode_physics(reader.payload_bytes(entry_id))
    return ph, ph.surface_vertices, ph.surface_faces.astype(np.int64)


# ------------------------------------------------------------------ basics

def test_health_ready_info(http, reader):
    assert http.get("/healthz").json() == {"status": "ok"}
    ready = http.get("/readyz").json()
    assert ready["database"]["version"] == reader.manifest["checksum"]
    info = http.get("/v1/info").json()
    assert info["entries"] == reader.manifest["entries"]
    assert info["manifest"]["checksum"] == reader.manifest["checksum"]
    assert info["descriptor_ram_bytes"] > 0 and info["payload_disk_bytes"] > 0
    assert set(info["variants"]) == set(reader.manifest["variants"])
    assert msgpack.unpackb(http.get("/v1/info", headers={"Accept": MSGPACK}).content)["entries"] == info["entries"]


def test_metrics_exposes_routes_and_version(http, reader):
    http.get("/v1/entries/0")
    text = http.get("/metrics").text
    assert 'shapedb_http_requests_total{method="GET",route="/v1/entries/{entry_id}"' in text
    assert "shapedb_http_request_duration_seconds_bucket" in text
    assert f'version="{reader.manifest["checksum"]}"' in text
    assert "shapedb_search_seconds" in text


# --------------------------------------------------------- json == msgpack

@pytest.mark.parametrize("frame", ["normalized", "query"])
def test_json_and_msgpack_identical(http, frame):
    for name, v, f in queries()[:6]:
        d = describe(v, f)
        for body_of in (lambda b: {"descriptor": descriptor_to_wire(d, b)},
                        lambda b: {"mesh": {"vertices": encode_array(v, b), "faces": encode_array(f, b)}}):
            opts = {"frame": frame, "k": 3}
            rj = post_json(http, {**body_of(False), **opts})
            rm = post_msgpack(http, {**body_of(True), **opts})
            assert rj.status_code == rm.status_code == 200, (rj.text, name)
            assert rj.headers["content-type"].startswith("application/json")
            assert rm.headers["content-type"].startswith(MSGPACK)
            assert strip_timing(unjson(rj.json())) == strip_timing(msgpack.unpackb(rm.content)), name


def test_nested_lists_equal_typed_arrays(http):
    v, f = reference_shapes()["l_shape"]
    a = post_json(http, {"mesh": {"vertices": v.tolist(), "faces": f.tolist()}, "include_physics": False}).json()
    b = post_json(http, {"mesh": {"vertices": encode_array(v, False), "faces": encode_array(f, False)},
                         "include_physics": False}).json()
    assert strip_timing(a) == strip_timing(b)


# ------------------------------------------------------- exact == brute force

def brute_force(reader, variant, desc, k):
    """The brute-force answer under the combined ranking (topology mismatch, distance, id, frame)."""
    ids, recs = descriptors(reader, variant)
    kind = variant.split("/")[0]
    genus = record_genus(recs, variant)
    if kind == "moment":
        bf = BruteForceMoment(np.array([decode_array(r["moments"]) for r in recs]), genus)
        res = bf.search(np.asarray(desc.moments)[None, :], k=k, genus=desc.genus)
    else:
        bits = np.array([decode_array(r["bits"]) for r in recs], dtype=np.uint8)
        if kind == "voxel":
            bf = BruteForceVoxel(bits, desc.grid, genus=genus)
            frames = [(fr.bits, None) for fr in desc.frames]
        else:
            cents = [decode_array(r["centroids"]) for r in recs]
            offsets = np.r_[0, np.cumsum([len(c) for c in cents])].astype(np.int64)
            bf = BruteForceVoxel(bits, desc.grid, np.concatenate(cents).astype(np.float32), offsets, genus)
            frames = [(fr.bits, fr.centroids) for fr in desc.frames]
        res = bf.search(frames, k=k, genus=desc.genus)
    return [(ids[h.entry_id], h.distance, h.frame_index) for h in res]


@pytest.mark.parametrize("variant", VARIANTS)
def test_exact_mode_equals_brute_force(http, reader, variant):
    kind, occ = variant.split("/")
    k = min(5, reader.manifest["entries"])
    for name, v, f in queries():
        d = describe(v, f, kind=kind, grid=reader.manifest["grid"], occupancy=occ)
        r = post_msgpack(http, {"descriptor": descriptor_to_wire(d, True), "k": k, "include_physics": False})
        assert r.status_code == 200, r.content
        got = [(h["entry_id"], h["distance"], h["frame"]) for h in msgpack.unpackb(r.content)["hits"]]
        want = brute_force(reader, variant, d, k)
        assert [g[0] for g in got] == [w[0] for w in want], (name, got, want)
        assert [g[2] for g in got] == [w[2] for w in want], name
        assert np.allclose([g[1] for g in got], [w[1] for w in want], rtol=0, atol=1e-12), name


def test_paper_mode_never_beats_exact(http, reader):
    for name, v, f in queries():
        d = descriptor_to_wire(describe(v, f, grid=reader.manifest["grid"]), True)
        exact = msgpack.unpackb(post_msgpack(http, {"descriptor": d, "include_physics": False}).content)
        r = post_msgpack(http, {"descriptor": d, "include_physics": False, "mode": "paper", "radius": 6})
        if r.status_code == 404:  # empty window
            assert msgpack.unpackb(r.content)["error"]["code"] == "no_match"
            continue
        paper = msgpack.unpackb(r.content)
        assert paper["search"]["mode"] == "paper"
        assert paper["distance"] >= exact["distance"] - 1e-15, name


def test_entry_ids_map_rows_with_gaps(http, reader):
    """Reported ids are entry ids, not index rows: the distance of the query to the stored
    descriptor of the reported entry (SDK distance) is the reported distance."""
    ids = [i for i, _ in reader.iter_descriptors()]
    assert ids[-1] > len(ids) - 1  # the fixture's database has gaps
    records = dict(reader.iter_descriptors())
    grid = reader.manifest["grid"]
    for entry_id in ids[::3]:
        _, v, f = entry_surface(reader, entry_id)
        d = describe(v, f, grid=grid)
        r = post_msgpack(http, {"descriptor": descriptor_to_wire(d, True), "include_physics": False, "k": 3})
        out = msgpack.unpackb(r.content)
        def dist(i, frame):
            rec = records[i]["improved_voxel/surface"]
            fr = d.frames[frame]
            return improved_voxel_distance(fr.bits, fr.centroids, decode_array(rec["bits"]),
                                           decode_array(rec["centroids"]), grid)
        for hit in out["hits"]:
            assert abs(hit["distance"] - dist(hit["entry_id"], hit["frame"])) < F32_TOL, (entry_id, hit)
        own = min(dist(entry_id, i) for i in range(len(d.frames)))
        assert out["distance"] <= own + F32_TOL


# ------------------------------------------------------------------- batch

def test_batch_equals_singles_and_reports_bad_items(http):
    items = [{"descriptor": descriptor_to_wire(describe(v, f), True), "k": 2} for _, v, f in queries()[:5]]
    items.insert(2, {"mesh": {"vertices": [[0, 0, 0]], "faces": [[0, 0, 0]]}})
    items.insert(4, {"descriptor": {"protocol": 1}})
    r = post_msgpack(http, {"queries": items}, "/v1/match/batch")
    assert r.status_code == 200
    results = msgpack.unpackb(r.content)["results"]
    assert len(results) == len(items)
    for item, res in zip(items, results):
        single = post_msgpack(http, item)
        if single.status_code == 200:
            assert strip_timing(res) == strip_timing(msgpack.unpackb(single.content))
        else:
            assert res["status"] == single.status_code
            assert res["error"] == msgpack.unpackb(single.content)["error"]
    assert results[2]["error"]["code"] in ("empty_mesh", "degenerate_mesh")
    assert results[4]["error"]["code"] == "invalid_descriptor"


# -------------------------------------------------------------- mesh files

@pytest.mark.parametrize("ctype,ftype,params", [
    ("model/obj", "obj", {}), ("model/stl", "stl", {}), ("application/sla", "stl", {}),
    ("model/x-ply", "ply", {}), ("application/ply", "ply", {}), ("model/gltf-binary", "glb", {}),
    ("application/octet-stream", "off", {"format": "off"}),
])
def test_mesh_file_bodies(http, ctype, ftype, params):
    v, f = reference_shapes()["fragment"]
    data = trimesh.Trimesh(v, f, process=False).export(file_type=ftype)
    data = data.encode() if isinstance(data, str) else data
    want = post_json(http, {"mesh": {"vertices": v.tolist(), "faces": f.tolist()}, "include_physics": False}).json()
    r = http.post("/v1/match", content=data, params={"include_physics": "false", "k": 2, **params},
                  headers={"Content-Type": ctype})
    assert r.status_code == 200, r.text
    got = r.json()
    assert got["entry_id"] == want["entry_id"]
    assert abs(got["distance"] - want["distance"]) < 1e-6
    assert len(got["hits"]) == 2 and got["physics_ref"] == f"/v1/entries/{got['entry_id']}/physics"


# ---------------------------------------------------------------- physics

def test_physics_normalized_is_the_raw_blob(http, reader):
    v, f = reference_shapes()["box"]
    out = msgpack.unpackb(post_msgpack(http, {"mesh": {"vertices": encode_array(v), "faces": encode_array(f)}}).content)
    assert out["physics"] == reader.payload_bytes(out["entry_id"])
    assert out["physics_frame"] == "normalized"
    assert "physics_ref" not in out


def test_reader_with_payload_reads_the_blob_in_place(reader):
    from store import EntryNotFoundError

    for entry_id, _ in list(reader.iter_descriptors())[:5]:
        assert reader.with_payload(entry_id, bytes) == reader.payload_bytes(entry_id)
    with pytest.raises(EntryNotFoundError):
        reader.with_payload(10**9, bytes)


def test_frame_query_physics_and_link(http, reader):
    density = 2700.0
    ids = [i for i, _ in reader.iter_descriptors()]
    rng = np.random.default_rng(3)
    for entry_id in ids[:: max(1, len(ids) // 4)]:
        ph_n, v_n, f = entry_surface(reader, entry_id)
        R = rotation_from_quaternion(rng.normal(size=4))
        L = float(rng.uniform(0.3, 3.0))
        shift = rng.normal(size=3) * 5
        v = (v_n * L) @ R.T + shift  # the entry's surface, rotated, scaled, moved
        r = post_msgpack(http, {"mesh": {"vertices": encode_array(v), "faces": encode_array(f)},
                                "frame": "query", "density": density, "adapt": "similarity"})
        assert r.status_code == 200, r.content
        out = msgpack.unpackb(r.content)
        ph = out["physics"]
        assert out["physics_frame"] == "query" and ph["frame"] == "query" and ph["density"] == density
        T = decode_array(out["T"])
        assert np.isclose(out["scale"], L, rtol=1e-9)
        Rq = T[:3, :3] / np.cbrt(np.linalg.det(T[:3, :3]))
        hit = decode_physics(reader.payload_bytes(out["entry_id"]))
        inertia = decode_array(ph["mass"]["inertia"])
        # The normalized solid has volume 1: the tet inertia is rescaled to it (docs/database.md).
        assert np.allclose(inertia, density * L**5 * Rq.T @ hit.inertia @ Rq / hit.volume, rtol=1e-9,
                           atol=1e-12 * L**5)
        ref = surface_mass_properties(v, f)
        mass = reader.payload(out["entry_id"])["mass"]
        own = 0.0  # the entry's own tet-vs-surface inertia discrepancy
        if "surface_inertia" in mass:
            own = np.linalg.norm(hit.inertia - decode_array(mass["surface_inertia"])) / np.linalg.norm(hit.inertia)
        rel = np.linalg.norm(inertia - density * ref.inertia) / np.linalg.norm(density * ref.inertia)
        if out["entry_id"] == entry_id:  # the query is that entry's surface, moved
            assert rel <= FRAME_QUERY_TOL + own, (entry_id, rel, own)
            # the tet mesh's centre of mass is off the surface's by the entry's own discrepancy
            own_c = np.linalg.norm(hit.center - surface_mass_properties(v_n, f).center)
            assert np.linalg.norm(decode_array(ph["mass"]["center"]) - ref.center) <= (own_c + 1e-6) * L
        assert np.isclose(ph["mass"]["mass"], density * L**3, rtol=1e-9)
        rho_db = hit.material["density"]
        assert np.allclose(decode_array(ph["modes"]["frequencies_hz"]),
                           hit.frequencies_hz / L / np.sqrt(density / rho_db), rtol=1e-9)
        link = out["link"]
        idx, w = decode_array(link["tet_index"]), decode_array(link["weights"])
        assert idx.shape == (len(v),) and w.shape == (len(v), 4)
        assert np.all(w >= 0) and np.allclose(w.sum(axis=1), 1.0)
        tv, tets = decode_array(ph["tets"]["vertices"]), decode_array(ph["tets"]["tets"])
        inside = decode_array(link["inside"]).astype(bool)
        recon = np.einsum("sk,skd->sd", w, tv[tets[idx]])
        assert np.allclose(recon[inside], v[inside], atol=1e-6 * L)


def test_frame_query_affine_is_the_sdks_adaptation(http, reader):
    """frame=query answers with the SDK's own adaptation of the payload, bit for bit, and reports it."""
    for name, v, f in queries()[:6]:
        d = describe(v, f)
        r = post_msgpack(http, {"descriptor": descriptor_to_wire(d, True), "frame": "query", "density": 2500.0})
        assert r.status_code == 200, r.content
        out = msgpack.unpackb(r.content)
        T = decode_array(out["T"])
        sdk = decode_physics(reader.payload_bytes(out["entry_id"])).in_query_frame(
            T, 2500.0, moments=d.moments, kind=out["kind"], distance=out["distance"])
        ph = out["physics"]
        assert ph["adaptation"] == sdk.adaptation.as_dict(), name
        assert np.array_equal(decode_array(ph["modes"]["frequencies_hz"]), sdk.frequencies_hz), name
        assert np.array_equal(decode_array(ph["tets"]["vertices"]), sdk.tet_vertices), name
        assert np.array_equal(decode_array(ph["mass"]["inertia"]), sdk.inertia), name
        similarity = msgpack.unpackb(post_msgpack(http, {"descriptor": descriptor_to_wire(d, True), "frame": "query",
                                                         "density": 2500.0, "adapt": "similarity"}).content)
        assert similarity["physics"]["adaptation"]["mode"] == "similarity"
        assert not similarity["physics"]["adaptation"]["applied"]


def test_frame_query_with_moments_no_solid_has_is_answered_not_refused(http):
    """The wire checks the moments' order and sign only: l3 > l1 + l2 (no solid) still gets a 200, unstretched."""
    name, v, f = queries()[0]
    wire = descriptor_to_wire(describe(v, f), True)
    wire["moments"] = [0.01, 0.02, 0.5]
    r = post_msgpack(http, {"descriptor": wire, "frame": "query"})
    assert r.status_code == 200, r.content
    adaptation = msgpack.unpackb(r.content)["physics"]["adaptation"]
    assert adaptation["mode"] == "affine" and not adaptation["applied"]


def test_include_physics_false_gives_a_ref_that_works(http, reader):
    v, f = reference_shapes()["square_beam"]
    out = post_json(http, {"mesh": {"vertices": v.tolist(), "faces": f.tolist()}, "include_physics": False}).json()
    assert "physics" not in out
    blob = http.get(out["physics_ref"])
    assert blob.status_code == 200 and blob.content == reader.payload_bytes(out["entry_id"])


# ----------------------------------------------------------------- entries

def test_entry_metadata_json_and_msgpack(http, reader):
    entry_id = next(reader.iter_descriptors())[0]
    j = http.get(f"/v1/entries/{entry_id}").json()
    m = msgpack.unpackb(http.get(f"/v1/entries/{entry_id}", headers={"Accept": MSGPACK}).content)
    assert unjson(j) == m
    assert m["meta"]["payload_sha256"] == reader.meta(entry_id)["payload_sha256"]


def test_physics_etag_and_304(http, reader):
    entry_id = next(reader.iter_descriptors())[0]
    r = http.get(f"/v1/entries/{entry_id}/physics")
    assert r.status_code == 200 and r.headers["content-type"] == MSGPACK
    etag = r.headers["etag"]
    sha = payload_sha(r.content)
    assert etag.startswith('"') and not etag.startswith('W/') and etag.endswith(f"-{sha}\"")
    assert etag[1:].startswith(reader.manifest["checksum"].split(":")[1][:16])
    for inm in (etag, f'"other", {etag}', f"W/{etag}", "*"):
        r2 = http.get(f"/v1/entries/{entry_id}/physics", headers={"If-None-Match": inm})
        assert r2.status_code == 304 and r2.headers["etag"] == etag and r2.content == b""
    assert http.get(f"/v1/entries/{entry_id}/physics", headers={"If-None-Match": '"nope"'}).status_code == 200


def test_unknown_entries(http, reader):
    ids = {i for i, _ in reader.iter_descriptors()}
    missing = next(i for i in range(10**6) if i not in ids)
    for path in (f"/v1/entries/{missing}", f"/v1/entries/{missing}/physics", "/v1/entries/99999999999"):
        r = http.get(path)
        assert r.status_code == 404 and r.json()["error"]["code"] == "entry_not_found"
    for bad in ("-1", "abc", str(2**64), "1.5", "+0", "0.0", "1e1", "%2B0.0", "0x1", "%EF%BC%91"):
        r = http.get(f"/v1/entries/{bad}")
        assert r.status_code == 422 and r.json()["error"]["code"] == "invalid_request"


def test_python_client_round_trip(server):
    """The SDK's HTTP client against the real server (its contract is this API)."""
    from shapedb.client import Client

    v, f = reference_shapes()["torus"]
    with Client(server.url) as c:
        res = c.match(v, f)
        assert res.physics is not None and res.physics.entry_id == res.entry_id
        assert c.physics(res.entry_id) == res.physics_blob
        assert c.physics(res.entry_id) == res.physics_blob  # the 304 path
        assert [r.entry_id for r in c.match_batch([(v, f), (v, f)], include_physics=False)] == [res.entry_id] * 2
    with httpx.Client(base_url=server.url) as h:
        assert h.get("/readyz").status_code == 200


def _trimesh_mass(v, f):
    m = trimesh.Trimesh(v, f, process=False)
    return m.volume, m.center_mass, m.moment_inertia


def _assert_query_mass(qm, v, f, rel=1e-9):
    """A response's query_mass (tree with raw typed arrays) against trimesh on the query mesh."""
    volume, center, inertia = _trimesh_mass(v, f)
    assert abs(qm["volume"] - volume) <= rel * volume
    c = decode_array(qm["center"], "center", "<f8", (3,))
    j = decode_array(qm["inertia"], "inertia", "<f8", (3, 3))
    assert np.max(np.abs(c - center)) <= rel * volume ** (1 / 3)
    assert np.max(np.abs(j - inertia)) <= rel * np.max(np.abs(inertia))
    return c, j


def test_every_answer_carries_the_query_mass(http, server):
    """Mesh (JSON, msgpack, mesh file), descriptor (msgpack: compiled path; JSON: Python path) and batch
    answers all carry the query's own volume, centre and inertia: trimesh's, and the same in all."""
    from shapedb.client import Client

    R = rotation_from_quaternion([0.2, -0.5, 0.3, 0.7])
    box = trimesh.creation.box((2.0, 0.7, 0.3))
    v, f = box.vertices @ R.T * 1.9 + [4.0, -1.0, 2.5], np.asarray(box.faces)
    d = describe(v, f)
    mesh = {"vertices": encode_array(v), "faces": encode_array(f)}
    answers = [
        unjson(post_json(http, {"mesh": {"vertices": v.tolist(), "faces": f.tolist()},
                                "include_physics": False}).json()),
        msgpack.unpackb(post_msgpack(http, {"mesh": mesh, "include_physics": False}).content),
        msgpack.unpackb(post_msgpack(http, {"descriptor": descriptor_to_wire(d), "include_physics": False}).content),
        unjson(post_json(http, {"descriptor": descriptor_to_wire(d, binary=False), "include_physics": False}).json()),
    ]
    batch = msgpack.unpackb(post_msgpack(http, {"queries": [{"descriptor": descriptor_to_wire(d)},
                                                            {"mesh": mesh}]}, "/v1/match/batch").content)
    answers += batch["results"]
    masses = [_assert_query_mass(a["query_mass"], v, f) for a in answers]
    stl = msgpack.unpackb(http.post("/v1/match?include_physics=false", content=trimesh.Trimesh(v, f).export(
        file_type="stl"), headers={"Content-Type": "model/stl", "Accept": MSGPACK}).content)
    _assert_query_mass(stl["query_mass"], v.astype(np.float32).astype(np.float64), f)  # STL holds float32
    for c, j in masses[1:4]:  # the mesh and descriptor queries of the same arrays: the same numbers
        assert np.array_equal(c, masses[1][0]) and np.array_equal(j, masses[1][1])
    with Client(server.url) as client:
        res = client.match(v, f, include_physics=False)
        assert np.array_equal(res.query_mass.inertia, masses[1][1]) and res.query_mass.volume == d.volume
        mass, inertia = res.query_mass.scaled(2700.0)
        assert mass == pytest.approx(2700.0 * d.volume, rel=1e-15)


# ------------------------------------------------ descriptor wire decoding

def _same_descriptor(a, b):
    assert (a.kind, a.grid, a.occupancy, a.volume, a.scale, a.flags) == (b.kind, b.grid, b.occupancy, b.volume,
                                                                          b.scale, b.flags)
    for x, y in [(a.center, b.center), (a.moments, b.moments)]:
        assert x.dtype == y.dtype and np.array_equal(x, y)
    assert a.genus == b.genus and (a.inertia is None) == (b.inertia is None)
    if a.inertia is not None:
        assert a.inertia.dtype == b.inertia.dtype and np.array_equal(a.inertia, b.inertia)
    assert len(a.frames) == len(b.frames)
    for fa, fb in zip(a.frames, b.frames):
        for x, y in [(fa.T, fb.T), (fa.bits, fb.bits), (fa.centroids, fb.centroids)]:
            assert (x is None) == (y is None)
            if x is not None:
                assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y)
                assert x.flags.writeable


def _mutations(wire):
    """Wire dicts the SDK rejects, or accepts as another valid descriptor."""
    import copy

    fr = "frames"
    yield {**wire, "protocol": 2}
    yield {**wire, "protocol": True}
    yield {**wire, "grid": 10.0}
    yield {**wire, "grid": 3}
    yield {**wire, "volume": -1.0}
    yield {**wire, "scale": float("nan")}
    yield {**wire, "center": [0.0, 0.0]}
    yield {**wire, "moments": [3.0, 2.0, 1.0]}
    yield {**wire, "flags": []}
    yield {k: v for k, v in wire.items() if k not in ("inertia", "genus")}
    for g in (-1, 1.0, True, None, 2**31, 3):
        yield {**wire, "genus": g}
    j = wire["inertia"]
    for change in (lambda a: {**a, "shape": [9]}, lambda a: {**a, "dtype": "<f4"}, lambda a: {**a, "extra": 1},
                   lambda a: a["data"], lambda a: [[0.0] * 3] * 3):
        try:
            yield {**wire, "inertia": change(j)}
        except TypeError:
            continue
    if isinstance(j["data"], bytes):
        yield {**wire, "inertia": {**j, "data": np.arange(9.0).tobytes()}}  # not symmetric
        yield {**wire, "inertia": {**j, "data": np.full(9, np.nan).tobytes()}}
    yield {**wire, fr: []}
    yield {**wire, fr: wire[fr] * 17}
    for key, change in [("T", lambda a: {**a, "shape": [4.0, 4.0]}), ("T", lambda a: {**a, "dtype": "<f4"}),
                        ("T", lambda a: {**a, "data": a["data"][:-1]}), ("T", lambda a: {**a, "extra": 1}),
                        ("T", lambda a: {**a, "data": bytearray(a["data"])}),
                        ("T", lambda a: {**a, "data": np.full(16, np.inf).tobytes()}),
                        ("bits", lambda a: {**a, "data": bytes(len(a["data"]))}),
                        ("bits", lambda a: {**a, "data": a["data"][:-1] + b"\xff"}),
                        ("centroids", lambda a: {**a, "data": np.full(len(a["data"]) // 8, 1.5).tobytes()}),
                        ("centroids", lambda a: {**a, "data": np.full(len(a["data"]) // 8, np.nan).tobytes()}),
                        ("centroids", lambda a: {**a, "shape": [a["shape"][0] + 1, 3]})]:
        w = copy.deepcopy(wire)
        if key not in w[fr][-1]:
            continue
        try:
            w[fr][-1][key] = change(w[fr][-1][key])
        except TypeError:  # a bytes-level change of base64 text
            continue
        yield w
    w = copy.deepcopy(wire)
    del w[fr][0]["T"]
    yield w


@pytest.mark.parametrize("kind", ["improved_voxel", "voxel", "moment"])
def test_descriptor_decoding_is_one_for_both_forms(kind):
    """The SDK's decoder builds the same descriptor from the msgpack and the JSON form, and a
    mutated one either gets a typed error or decodes to what it re-encodes to."""
    from shapedb.errors import ShapedbError
    from shapedb.wire import descriptor_from_wire

    for mesh in (trimesh.creation.box((2.0, 1.1, 0.6)), trimesh.creation.icosphere(1)):
        d = describe(np.asarray(mesh.vertices), np.asarray(mesh.faces), grid=9, kind=kind)
        for binary in (True, False):
            wire = descriptor_to_wire(d, binary)
            got = descriptor_from_wire(wire)
            assert got is not None
            _same_descriptor(got, descriptor_from_wire(descriptor_to_wire(d, not binary)))
            for bad in _mutations(wire):
                try:
                    sdk = descriptor_from_wire(bad)
                except ShapedbError:
                    continue
                _same_descriptor(sdk, descriptor_from_wire(descriptor_to_wire(sdk, binary)))
