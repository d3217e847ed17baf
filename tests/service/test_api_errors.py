"""Bad input: every malformed request gets a typed 4xx, in JSON and msgpack alike, never a 5xx.

The server runs with small limits (body, vertices, faces, batch, k) so that
the limits are reached with small requests. The hypothesis fuzz sends
random bodies of every content type the API reads and checks that no
response is a 5xx and that every 4xx carries the typed error body.
"""

from __future__ import annotations

import base64
import json

import msgpack
import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shapedb.geometry import describe
from shapedb.geometry.tolerances import COORD_MAX
from shapedb.wire import MOMENT_RANGE, descriptor_to_wire, encode_array

MSGPACK = "application/msgpack"
LIMITS = {"SHAPEDB_MAX_BODY_BYTES": "200000", "SHAPEDB_MAX_VERTICES": "3000", "SHAPEDB_MAX_FACES": "6000",
          "SHAPEDB_MAX_BATCH": "4", "SHAPEDB_MAX_K": "10"}
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                       HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def server_env():
    return LIMITS


def box():
    m = trimesh.creation.box((2.0, 1.0, 0.5))
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def wire_desc(binary, **kw):
    v, f = box()
    return descriptor_to_wire(describe(v, f, **kw), binary)


def check_error(resp, status, code=None):
    """The response is the typed error (status, code) in the encoding asked for."""
    assert resp.status_code == status, (resp.status_code, resp.content[:300])
    ct = resp.headers["content-type"]
    body = msgpack.unpackb(resp.content) if ct.startswith(MSGPACK) else json.loads(resp.content)
    assert set(body) == {"error"} and set(body["error"]) == {"code", "message"}, body
    assert isinstance(body["error"]["message"], str) and body["error"]["message"]
    if code is not None:
        assert body["error"]["code"] == code, body
    return body["error"]


def send(http, obj, binary, path="/v1/match"):
    if binary:
        return http.post(path, content=msgpack.packb(obj, use_bin_type=True),
                         headers={"Content-Type": MSGPACK, "Accept": MSGPACK})
    return http.post(path, content=json.dumps(obj).encode(), headers={"Content-Type": "application/json"})


def mesh(v, f, binary):
    return {"mesh": {"vertices": encode_array(np.asarray(v, dtype=np.float64), binary),
                     "faces": encode_array(np.asarray(f, dtype=np.int64), binary)}}


def bad_bodies(binary):
    """(name, body, status, code) of invalid JSON/msgpack match bodies."""
    v, f = box()
    d = wire_desc(binary)
    short_bits = dict(d, frames=[dict(d["frames"][0], bits=encode_array(np.zeros(3, np.uint8), binary))])
    sheared = np.eye(4)
    sheared[0, 1] = 0.5
    shear_t = dict(d, frames=[dict(d["frames"][0], T=encode_array(sheared, binary))])
    huge = np.diag([1e140, 1e140, 1e140, 1.0])  # a similarity, but not of scale 1 / scale
    huge_t = dict(d, scale=1e10, frames=[dict(d["frames"][0], T=encode_array(huge, binary))])
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    big_v = np.random.default_rng(0).normal(size=(3001, 3))
    return [
        ("not an object", [1, 2], 422, "invalid_request"),
        ("no query", {"k": 1}, 422, "invalid_request"),
        ("both queries", {**mesh(v, f, binary), "descriptor": d}, 422, "invalid_request"),
        ("unknown field", {**mesh(v, f, binary), "colour": "red"}, 422, "invalid_request"),
        ("mesh not an object", {"mesh": 3}, 422, "invalid_request"),
        ("vertices wrong type", {"mesh": {"vertices": "abc", "faces": f.tolist()}}, 422, "mesh_shape"),
        ("vertices strings", {"mesh": {"vertices": [["1", "2", "3"]] * 4, "faces": f.tolist()}}, 422, "mesh_shape"),
        ("vertices ragged", {"mesh": {"vertices": [[0, 0], [1, 2, 3]], "faces": f.tolist()}}, 422, "mesh_shape"),
        ("vertices (n, 2)", mesh(v[:, :2].copy(), f, binary), 422, "invalid_encoding"),
        ("vertices int dtype", {"mesh": {"vertices": encode_array(v.astype(np.int32), binary),
                                         "faces": encode_array(f, binary)}}, 422, "invalid_encoding"),
        ("data length", {"mesh": {"vertices": {"dtype": "<f8", "shape": [8, 3],
                                               "data": encode_array(v[:4], binary)["data"]},
                                  "faces": encode_array(f, binary)}}, 422, "invalid_encoding"),
        ("bad base64" if not binary else "data not bytes",
         {"mesh": {"vertices": {"dtype": "<f8", "shape": [8, 3], "data": "!!!" if not binary else 5},
                   "faces": f.tolist()}}, 422, "invalid_encoding"),
        ("unknown dtype", {"mesh": {"vertices": {"dtype": "<c16", "shape": [8, 3], "data": ""},
                                    "faces": f.tolist()}}, 422, "invalid_encoding"),
        ("nan vertex", mesh(np.where(np.arange(24).reshape(8, 3) == 5, np.nan, v), f, binary), 422, "non_finite"),
        ("inf vertex", mesh(np.where(np.arange(24).reshape(8, 3) == 5, np.inf, v), f, binary), 422, "non_finite"),
        ("empty mesh", mesh(np.zeros((0, 3)), np.zeros((0, 3), int), binary), 422, "empty_mesh"),
        ("degenerate mesh", mesh(flat, [[0, 1, 2], [1, 3, 2], [0, 2, 1], [1, 2, 3]], binary), 422, "degenerate_mesh"),
        ("too few faces", mesh(v, f[:2], binary), 422, "degenerate_mesh"),
        ("face index high", mesh(v, np.where(f == 7, 8, f), binary), 422, "face_index"),
        ("face index negative", mesh(v, np.where(f == 7, -1, f), binary), 422, "face_index"),
        ("faces float lists", {"mesh": {"vertices": v.tolist(), "faces": (f + 0.5).tolist()}}, 422, "mesh_shape"),
        ("open mesh rejected", {**mesh(v, f[:-1], binary), "open_mesh": "reject"}, 422, "not_watertight"),
        ("too many vertices", mesh(big_v, [[0, 1, 2]] * 4, binary), 413, "mesh_too_large"),
        ("too many vertices (lists)", {"mesh": {"vertices": big_v.tolist()[:3001], "faces": [[0, 1, 2]]}},
         413, "mesh_too_large"),
        ("unknown kind", {**mesh(v, f, binary), "kind": "spectral"}, 422, "invalid_request"),
        ("unknown occupancy", {**mesh(v, f, binary), "occupancy": "volume"}, 422, "invalid_request"),
        ("unknown mode", {**mesh(v, f, binary), "mode": "fast"}, 422, "invalid_request"),
        ("unknown frame", {**mesh(v, f, binary), "frame": "world"}, 422, "invalid_request"),
        ("k zero", {**mesh(v, f, binary), "k": 0}, 422, "invalid_request"),
        ("k over max", {**mesh(v, f, binary), "k": 11}, 422, "invalid_request"),
        ("k string", {**mesh(v, f, binary), "k": "3"}, 422, "invalid_request"),
        ("k bool", {**mesh(v, f, binary), "k": True}, 422, "invalid_request"),
        ("radius negative", {**mesh(v, f, binary), "radius": -1}, 422, "invalid_request"),
        ("density negative", {**mesh(v, f, binary), "density": -1.0}, 422, "invalid_request"),
        ("density huge", {**mesh(v, f, binary), "density": 1e300}, 422, "invalid_request"),
        ("include_physics string", {**mesh(v, f, binary), "include_physics": "no"}, 422, "invalid_request"),
        ("descriptor not object", {"descriptor": [1]}, 422, "invalid_request"),
        ("descriptor empty", {"descriptor": {}}, 422, "invalid_descriptor"),
        ("descriptor wrong protocol", {"descriptor": dict(d, protocol=2)}, 422, "invalid_descriptor"),
        ("descriptor unknown kind", {"descriptor": dict(d, kind="spectral")}, 422, "invalid_descriptor"),
        ("descriptor bits length", {"descriptor": short_bits}, 422, "invalid_encoding"),
        ("descriptor no frames", {"descriptor": dict(d, frames=[])}, 422, "invalid_descriptor"),
        ("descriptor T not a similarity", {"descriptor": shear_t}, 422, "invalid_descriptor"),
        ("descriptor T not of scale 1 / scale", {"descriptor": huge_t}, 422, "invalid_descriptor"),
        ("descriptor nan volume", {"descriptor": dict(d, volume=float("nan"))} if binary else
         {"descriptor": dict(d, volume="NaN")}, 422, "invalid_descriptor"),
        *((f"descriptor {name}", {"descriptor": body}, 422, "invalid_descriptor")
          for name, body in out_of_range(d)),
        ("descriptor grid 8", {"descriptor": wire_desc(binary, grid=8)}, 422, "grid_mismatch"),
        ("descriptor grid 99", {"descriptor": dict(d, grid=99)}, 422, "invalid_descriptor"),
        ("kind differs from descriptor", {"descriptor": d, "kind": "voxel"}, 422, "invalid_request"),
        ("query params with a body", None, 422, "invalid_request"),
    ]


def out_of_range(d):
    """(name, descriptor) of descriptors with a number outside its range (shapedb.wire, VOLUME_RANGE ...)."""
    bare = {k: v for k, v in d.items() if k != "inertia"}
    return [
        ("scale 1e300", dict(d, scale=1e300)),
        ("scale 1e300, no inertia", dict(bare, scale=1e300)),
        ("scale 0", dict(d, scale=0.0)),
        ("scale negative, no inertia", dict(bare, scale=-2.0)),
        ("scale 1e-300, no inertia", dict(bare, scale=1e-300)),
        ("volume 1e300", dict(d, volume=1e300)),
        ("center beyond COORD_MAX", dict(d, center=[0.0, 10 * COORD_MAX, 0.0])),
        ("moments beyond the range", dict(bare, moments=[0.1, 0.2, 2 * MOMENT_RANGE[1]])),
    ]


@pytest.mark.parametrize("binary", [False, True], ids=["json", "msgpack"])
def test_bad_match_bodies(http, binary):
    seen = []
    for name, body, status, code in bad_bodies(binary):
        if body is None:
            r = http.post("/v1/match", params={"k": 2}, content=msgpack.packb(mesh(*box(), True)),
                          headers={"Content-Type": MSGPACK, "Accept": MSGPACK})
        else:
            r = send(http, body, binary)
        err = check_error(r, status, code)
        seen.append((name, err["code"]))
    assert len(seen) == len(bad_bodies(binary))


def test_same_error_in_json_and_msgpack(http):
    for (name, bj, sj, _), (_, bm, sm, _) in zip(bad_bodies(False), bad_bodies(True)):
        if bj is None:
            continue
        ej = check_error(send(http, bj, False), sj)
        em = check_error(send(http, bm, True), sm)
        assert ej["code"] == em["code"], name


def test_numbers_out_of_range_get_one_error_on_every_path(http):
    """A msgpack body answered in msgpack is offered to the compiled path first; in JSON, or answered in
    JSON, it is not: all three get the same 422, code and message, one per request and per batch slot."""
    for (name, dj), (_, dm) in zip(out_of_range(wire_desc(False)), out_of_range(wire_desc(True))):
        errors = [check_error(send(http, {"descriptor": dj}, False), 422, "invalid_descriptor"),
                  check_error(send(http, {"descriptor": dm}, True), 422, "invalid_descriptor"),
                  check_error(http.post("/v1/match", content=msgpack.packb({"descriptor": dm}, use_bin_type=True),
                                        headers={"Content-Type": MSGPACK, "Accept": "application/json"}),
                              422, "invalid_descriptor")]
        assert len({(e["code"], e["message"]) for e in errors}) == 1, (name, errors)
        key = name.split()[0]
        assert errors[0]["message"].startswith(f"{key} must be a number in ["), (name, errors[0])
        r = send(http, {"queries": [{"descriptor": dm}, {"descriptor": wire_desc(True)}]}, True,
                 path="/v1/match/batch")
        assert r.status_code == 200, r.content[:300]
        slots = msgpack.unpackb(r.content)["results"]
        assert slots[0] == {"error": errors[0], "status": 422} and "entry_id" in slots[1], (name, slots)


def test_malformed_bodies(http):
    cases = [
        (b"{", "application/json", 400, "malformed_body"),
        (b"", "application/json", 400, "malformed_body"),
        (b'{"mesh": NaN}', "application/json", 400, "malformed_body"),
        (b'{"k": Infinity}', "application/json", 400, "malformed_body"),
        (b"\xff\xfe\x00", "application/json", 400, "malformed_body"),
        (b"[" * 100000 + b"]" * 100000, "application/json", 400, "malformed_body"),
        (b"\xc1", MSGPACK, 400, "malformed_body"),
        (b"\x92\x01", MSGPACK, 400, "malformed_body"),
        (msgpack.packb({"a": 1}) + b"\x00", MSGPACK, 400, "malformed_body"),
        (msgpack.packb({1: 2}), MSGPACK, 400, "malformed_body"),
        (b"hello", "text/plain", 415, "unsupported_media_type"),
        (b"solid x", "application/octet-stream", 422, "invalid_request"),
        (b"not an obj file at all \x00\x01", "model/obj", 422, None),
        (b"\x00" * 100, "model/stl", 422, None),
        (b"garbage", "model/gltf-binary", 422, "mesh_file"),
    ]
    for body, ctype, status, code in cases:
        for accept in ("application/json", MSGPACK):
            r = http.post("/v1/match", content=body, headers={"Content-Type": ctype, "Accept": accept})
            err = check_error(r, status, code)
            assert r.headers["content-type"].startswith(accept), (body[:20], err)


def test_body_over_the_limit_is_refused_while_reading(http):
    big = b'{"mesh": {"vertices": [' + b"[0.0, 0.0, 0.0], " * 20000 + b"[0, 0, 0]], \"faces\": []}}"
    check_error(http.post("/v1/match", content=big, headers={"Content-Type": "application/json"}),
                413, "body_too_large")

    def chunks():  # no Content-Length: chunked transfer, counted while reading
        for _ in range(1000):
            yield b" " * 1000
    check_error(http.post("/v1/match", content=chunks(), headers={"Content-Type": "application/json"}),
                413, "body_too_large")
    check_error(http.post("/v1/match/batch", content=big, headers={"Content-Type": "application/json"}),
                413, "body_too_large")
    # the server still answers afterwards
    assert http.get("/healthz").status_code == 200


def test_mesh_file_over_the_face_limit(http):
    m = trimesh.creation.icosphere(5)  # 20480 faces > 6000
    data = m.export(file_type="stl")
    if len(data) > 200000:  # then the body limit answers first, also a 413
        check_error(http.post("/v1/match", content=data, headers={"Content-Type": "model/stl"}), 413)
    m = trimesh.creation.icosphere(4)  # 5120 faces, 2562 vertices after merge, STL: 15360 corners
    data = trimesh.Trimesh(m.vertices, m.faces).export(file_type="obj").encode()
    r = http.post("/v1/match", content=data, headers={"Content-Type": "model/obj"})
    assert r.status_code == 200
    m = trimesh.creation.icosphere(5)
    data = trimesh.Trimesh(m.vertices, m.faces).export(file_type="ply")
    if len(data) <= 200000:
        check_error(http.post("/v1/match", content=data, headers={"Content-Type": "model/x-ply"}),
                    413, "mesh_too_large")


def test_bad_file_query_params(http):
    data = trimesh.creation.box().export(file_type="stl")
    for params in ({"k": "zero"}, {"kind": "nope"}, {"include_physics": "perhaps"}, {"colour": "red"},
                   {"format": "dwg"}, {"density": "nan"}, {"density": "inf"}):
        check_error(http.post("/v1/match", content=data, params=params, headers={"Content-Type": "model/stl"}),
                    422, "invalid_request")


def test_batch_errors(http):
    d = wire_desc(True)
    check_error(send(http, {"queries": [{"descriptor": d}] * 5}, True, "/v1/match/batch"), 413, "batch_too_large")
    check_error(send(http, {"queries": {"a": 1}}, True, "/v1/match/batch"), 422, "invalid_request")
    check_error(send(http, {"q": []}, False, "/v1/match/batch"), 422, "invalid_request")
    check_error(http.post("/v1/match/batch", content=b"x", headers={"Content-Type": "model/stl"}),
                415, "unsupported_media_type")
    r = send(http, {"queries": [{"descriptor": d, "include_physics": False}, 7, {"descriptor": {}}]}, True,
             "/v1/match/batch")
    assert r.status_code == 200
    res = msgpack.unpackb(r.content)["results"]
    assert "entry_id" in res[0]
    assert res[1]["status"] == 422 and res[1]["error"]["code"] == "invalid_request"
    assert res[2]["status"] == 422 and res[2]["error"]["code"] == "invalid_descriptor"


def test_routes_and_methods(http):
    check_error(http.get("/v1/nothing"), 404, "not_found")
    check_error(http.get("/v1/match"), 405, "method_not_allowed")
    check_error(http.get("/v1/nothing", headers={"Accept": MSGPACK}), 404, "not_found")
    check_error(http.get("/v1/_empty"), 404, "not_found")  # bench route off by default


# ---------------------------------------------------------------- fuzzing

KEYS = ["mesh", "descriptor", "vertices", "faces", "kind", "occupancy", "mode", "radius", "k",
        "include_physics", "frame", "density", "dtype", "shape", "data", "protocol", "grid", "frames",
        "T", "bits", "centroids", "volume", "center", "scale", "moments", "flags", "queries", "open_mesh"]
scalars = (st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=True, allow_infinity=True)
           | st.sampled_from(["moment", "voxel", "improved_voxel", "surface", "nodes", "exact", "paper", "query",
                              "<f8", "|u1", "<i4", "AAAA", ""]) | st.text(max_size=8) | st.binary(max_size=24))
trees = st.recursive(scalars, lambda kids: st.lists(kids, max_size=5)
                     | st.dictionaries(st.sampled_from(KEYS) | st.text(max_size=5), kids, max_size=6),
                     max_leaves=30)


def _json_safe(x):
    if isinstance(x, bytes):
        return base64.b64encode(x).decode()
    if isinstance(x, float) and x != x:
        return "NaN"
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_json_safe(v) for v in x]
    return x


def _assert_no_5xx(r):
    assert r.status_code < 500, (r.status_code, r.content[:500])
    if r.status_code >= 400:
        check_error(r, r.status_code)


@FUZZ
@given(tree=trees, path=st.sampled_from(["/v1/match", "/v1/match/batch"]))
def test_fuzz_msgpack_bodies(http, tree, path):
    try:
        body = msgpack.packb(tree, use_bin_type=True)
    except (OverflowError, ValueError):
        return
    _assert_no_5xx(http.post(path, content=body, headers={"Content-Type": MSGPACK, "Accept": MSGPACK}))


@FUZZ
@given(tree=trees, path=st.sampled_from(["/v1/match", "/v1/match/batch"]))
def test_fuzz_json_bodies(http, tree, path):
    body = json.dumps(_json_safe(tree), allow_nan=True).encode()
    _assert_no_5xx(http.post(path, content=body, headers={"Content-Type": "application/json"}))


@FUZZ
@given(tree=trees)
def test_fuzz_structured_queries(http, tree):
    """Valid skeletons with fuzzed leaves: reach the SDK's and the index's validation."""
    v, f = box()
    d = wire_desc(True)
    bodies = [{"mesh": {"vertices": tree, "faces": f.tolist()}},
              {"mesh": {"vertices": v.tolist(), "faces": tree}},
              {"descriptor": dict(d, frames=[dict(d["frames"][0], centroids=tree)])},
              {"descriptor": dict(d, frames=tree)},
              {"descriptor": d, "k": tree},
              {"mesh": {"vertices": v.tolist(), "faces": f.tolist()}, "density": tree, "frame": "query"}]
    for body in bodies:
        try:
            raw = msgpack.packb(body, use_bin_type=True)
        except (OverflowError, ValueError):
            continue
        _assert_no_5xx(http.post("/v1/match", content=raw, headers={"Content-Type": MSGPACK, "Accept": MSGPACK}))


@FUZZ
@given(data=st.binary(max_size=300), ctype=st.sampled_from(
    ["application/json", MSGPACK, "model/obj", "model/stl", "model/x-ply", "model/gltf-binary", "text/html", ""]))
def test_fuzz_raw_bytes(http, data, ctype):
    _assert_no_5xx(http.post("/v1/match", content=data, headers={"Content-Type": ctype}))
    _assert_no_5xx(http.post("/v1/match", content=data, params={"format": "off"},
                             headers={"Content-Type": "application/octet-stream"}))
