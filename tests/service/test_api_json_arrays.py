"""``arrays=lists``: the small arrays of a JSON answer as nested lists, on a real uvicorn server.

Reference: the same request answered in the default typed form, whose base64
data this test decodes itself (``np.frombuffer``). The lists must hold the
same float64 values, bit for bit (JSON writes the shortest repr, which reads
back exactly); every other key is unchanged; msgpack answers keep the typed
form whatever the option says. Requests may give small arrays (a descriptor's
``T`` and ``inertia``) as nested lists: the answer equals the typed request's.
"""

from __future__ import annotations

import base64

import msgpack
import numpy as np
import pytest
import trimesh
from support import post_json, post_msgpack, strip_timing

from shapedb import messages
from shapedb.geometry import describe
from shapedb.wire import descriptor_to_wire
from tests.conftest import reference_shapes

MSGPACK = "application/msgpack"
#: The key paths the option turns into lists (docs/api.md, "Arrays"), written out here independently.
MATCH_PATHS = [("T",), ("T_inv",), ("query_mass", "center"), ("query_mass", "inertia")]
QUERY_PHYSICS_PATHS = [("physics", "mass", "center"), ("physics", "mass", "inertia"),
                       ("physics", "mass", "surface_inertia"), ("physics", "modes", "frequencies_hz"),
                       ("physics", "modes", "eigenvalues")]


def typed_to_list(typed):
    """A JSON typed array {dtype, shape, data: base64} as nested lists (the test's own decoding)."""
    assert set(typed) == {"dtype", "shape", "data"}, typed
    return np.frombuffer(base64.b64decode(typed["data"]), dtype=np.dtype(typed["dtype"])) \
        .reshape(typed["shape"]).tolist()


def get(tree, path):
    for key in path:
        tree = tree[key]
    return tree


def put(tree, path, value):
    for key in path[:-1]:
        tree = tree[key]
    tree[path[-1]] = value


def expected_lists(typed_answer, paths):
    """The typed answer with the arrays at ``paths`` decoded to lists by this test."""
    want = strip_timing(typed_answer)
    for path in paths:
        put(want, path, typed_to_list(get(want, path)))
    return want


def shape_bodies():
    for name in ("l_shape", "fragment", "torus"):
        v, f = reference_shapes()[name]
        d = describe(v, f)
        yield name, {"descriptor": descriptor_to_wire(d, False)}
        yield name + "-mesh", {"mesh": {"vertices": v.tolist(), "faces": f.tolist()}}


@pytest.mark.parametrize("frame", ["normalized", "query"])
def test_lists_hold_exactly_the_typed_values(http, frame):
    paths = MATCH_PATHS + (QUERY_PHYSICS_PATHS if frame == "query" else [])
    for name, body in shape_bodies():
        opts = {"frame": frame, "k": 2}
        typed = post_json(http, {**body, **opts})
        lists = post_json(http, {**body, **opts, "arrays": "lists"})
        assert typed.status_code == lists.status_code == 200, (name, lists.text)
        got = strip_timing(lists.json())
        assert got == expected_lists(typed.json(), paths), name
        T = np.array(got["T"])
        assert T.shape == (4, 4) and T.dtype == np.float64
        assert np.array(got["query_mass"]["inertia"]).shape == (3, 3)
        assert len(got["query_mass"]["center"]) == 3
        if frame == "query":
            assert all(isinstance(x, float) for x in got["physics"]["modes"]["frequencies_hz"])
            # the stretch was plain lists already; the big arrays stay typed
            assert len(got["physics"]["adaptation"]["stretch"]) == 3
            assert set(got["physics"]["tets"]["vertices"]) == {"dtype", "shape", "data"}
            assert set(got["physics"]["modes"]["shapes"]) == {"dtype", "shape", "data"}
        if "link" in got:
            assert set(got["link"]["weights"]) == {"dtype", "shape", "data"}


def test_normalized_physics_stays_the_raw_blob(http):
    v, f = reference_shapes()["fragment"]
    body = {"mesh": {"vertices": v.tolist(), "faces": f.tolist()}, "arrays": "lists"}
    got = post_json(http, body).json()
    assert isinstance(got["physics"], str)  # base64 of the payload blob, as without the option
    assert got["physics"] == post_json(http, {**body, "arrays": "typed"}).json()["physics"]


def test_msgpack_keeps_the_typed_form(http):
    for name, body in shape_bodies():
        binary = {k: v for k, v in body.items()}
        if "descriptor" in body:
            v, f = reference_shapes()[name]
            binary = {"descriptor": descriptor_to_wire(describe(v, f), True)}
        a = post_msgpack(http, {**binary, "arrays": "lists", "frame": "query"})
        b = post_msgpack(http, {**binary, "frame": "query"})
        assert a.status_code == b.status_code == 200, a.content[:200]
        assert strip_timing(msgpack.unpackb(a.content)) == strip_timing(msgpack.unpackb(b.content)), name


def test_the_sdk_reads_both_forms(http):
    for name, body in shape_bodies():
        typed = messages.parse_match(post_json(http, body).json())
        lists = messages.parse_match(post_json(http, {**body, "arrays": "lists"}).json())
        for field in ("entry_id", "distance", "kind", "frame", "scale"):
            assert getattr(typed, field) == getattr(lists, field), (name, field)
        assert np.array_equal(typed.T, lists.T) and np.array_equal(typed.T_inv, lists.T_inv)
        assert typed.T.dtype == lists.T.dtype == np.float64
        assert np.array_equal(typed.query_mass.inertia, lists.query_mass.inertia)
        assert np.array_equal(typed.query_mass.center, lists.query_mass.center)


def test_batch_applies_each_querys_option(http):
    bodies = [b for _, b in shape_bodies()][:3]
    queries = [{**bodies[0], "arrays": "lists"}, bodies[1], {**bodies[2], "arrays": "lists"}]
    r = post_json(http, {"queries": queries}, path="/v1/match/batch")
    assert r.status_code == 200, r.text
    results = r.json()["results"]
    assert [isinstance(res["T"], list) for res in results] == [True, False, True]
    for res, body in zip(results, queries):
        assert strip_timing(res) == strip_timing(post_json(http, body).json())


def test_mesh_file_query_parameter(http):
    v, f = reference_shapes()["fragment"]
    data = trimesh.Trimesh(v, f, process=False).export(file_type="stl")
    params = {"include_physics": "false"}
    typed = http.post("/v1/match", content=data, params=params, headers={"Content-Type": "model/stl"})
    lists = http.post("/v1/match", content=data, params={**params, "arrays": "lists"},
                      headers={"Content-Type": "model/stl"})
    assert typed.status_code == lists.status_code == 200, lists.text
    assert strip_timing(lists.json()) == expected_lists(typed.json(), MATCH_PATHS)


def test_requests_may_give_T_and_inertia_as_lists(http):
    for name in ("l_shape", "box", "torus"):
        v, f = reference_shapes()[name]
        wire = descriptor_to_wire(describe(v, f), False)
        plain = {**wire, "inertia": typed_to_list(wire["inertia"]),
                 "frames": [{**fr, "T": typed_to_list(fr["T"])} for fr in wire["frames"]]}
        a = post_json(http, {"descriptor": wire, "frame": "query"})
        b = post_json(http, {"descriptor": plain, "frame": "query"})
        assert a.status_code == b.status_code == 200, (name, b.text)
        assert strip_timing(a.json()) == strip_timing(b.json()), name


@pytest.mark.parametrize("what,mutate,code", [
    ("T of 3 rows", lambda fr: fr.update(T=fr["T"][:3]), "invalid_encoding"),
    ("T ragged", lambda fr: fr.update(T=[fr["T"][0][:3]] + fr["T"][1:]), "invalid_encoding"),
    ("T with a bool", lambda fr: fr["T"][3].__setitem__(3, True), "invalid_encoding"),
    ("T with a string", lambda fr: fr["T"][0].__setitem__(0, "1.0"), "invalid_encoding"),
    ("T with an integer beyond float64", lambda fr: fr["T"][0].__setitem__(0, 10**400), "invalid_encoding"),
    ("T not a similarity", lambda fr: fr["T"][0].__setitem__(0, fr["T"][0][0] * 2.0), "invalid_descriptor"),
])
def test_bad_lists_are_refused_with_a_typed_422(http, what, mutate, code):
    v, f = reference_shapes()["l_shape"]
    wire = descriptor_to_wire(describe(v, f), False)
    frame = {**wire["frames"][0], "T": typed_to_list(wire["frames"][0]["T"])}
    mutate(frame)
    r = post_json(http, {"descriptor": {**wire, "frames": [frame]}})
    assert r.status_code == 422, (what, r.text)
    assert r.json()["error"]["code"] == code, (what, r.text)


def test_unknown_arrays_value_is_refused(http):
    v, f = reference_shapes()["fragment"]
    r = post_json(http, {"mesh": {"vertices": v.tolist(), "faces": f.tolist()}, "arrays": "base64"})
    assert r.status_code == 422 and r.json()["error"]["code"] == "invalid_request", r.text
    assert http.get("/v1/entries/0", params={"arrays": "columns"}).status_code == 422


def test_entry_metadata(http):
    entry_id = post_json(http, {"mesh": {"vertices": reference_shapes()["box"][0].tolist(),
                                         "faces": reference_shapes()["box"][1].tolist()},
                                "include_physics": False}).json()["entry_id"]
    typed = http.get(f"/v1/entries/{entry_id}", headers={"Accept": "application/json"})
    lists = http.get(f"/v1/entries/{entry_id}", params={"arrays": "lists"}, headers={"Accept": "application/json"})
    assert typed.status_code == lists.status_code == 200, lists.text
    got = lists.json()
    assert got == expected_lists(typed.json(), [("meta", "source", "T"), ("meta", "frequencies_hz")])
    assert np.array(got["meta"]["source"]["T"]).shape == (4, 4) and len(got["meta"]["frequencies_hz"]) > 0
    packed = http.get(f"/v1/entries/{entry_id}", params={"arrays": "lists"}, headers={"Accept": MSGPACK})
    assert msgpack.unpackb(packed.content) == msgpack.unpackb(
        http.get(f"/v1/entries/{entry_id}", headers={"Accept": MSGPACK}).content)
