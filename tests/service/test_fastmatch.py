"""The compiled match path (service/fastpath) against the Python path it stands in for.

The reference is the Python path itself: ``codecs.decode_body`` ->
``matching.parse_request`` (the MatchRequest model and the SDK's
``descriptor_from_wire``) -> ``matching.run`` -> ``codecs.dumps``. Wherever
the compiled path answers, its bytes must equal the reference's, with the
measured ``search.micros`` copied over; where the reference raises, the
compiled path must decline (None). Requests: descriptors of the reference
shapes on the tiny database (every kind and occupancy, option sets, other
valid msgpack encodings), corrupted and unusual bodies, random byte
mutations, and random synthetic indexes on a grid with padding bits, where
distances tie.
"""

from __future__ import annotations

import struct

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given
from hypothesis import settings as hsettings
from hypothesis import strategies as st
from support import tiny_db

from service import fastpath, matching
from service.codecs import MSGPACK, decode_body, dumps
from service.errors import error_body
from service.index import MomentIndex, VoxelIndex
from service.indexes import VariantIndex
from service.settings import Settings
from service.state import LoadedDatabase
from shapedb.geometry import describe
from shapedb.geometry.tolerances import SIMILARITY_TOL
from shapedb.wire import (
    CENTER_RANGE,
    FRAME_ORIGIN_MAX,
    MOMENT_RANGE,
    SCALE_RANGE,
    VOLUME_RANGE,
    descriptor_to_wire,
)
from tests.conftest import reference_shapes

SETTINGS = Settings()


@pytest.fixture(scope="module")
def db():
    d = LoadedDatabase(tiny_db(), max_readers=8)
    yield d
    d.retire()


@pytest.fixture(scope="module")
def descriptors(db):
    """Wire descriptors of the reference shapes: (name, kind, occupancy) -> dict."""
    out = {}
    for name, (v, f) in reference_shapes().items():
        for kind in ("moment", "voxel", "improved_voxel"):
            for occ in ("surface", "nodes"):
                d = describe(v, f, kind=kind, grid=db.grid, occupancy=occ)
                out[name, kind, occ] = descriptor_to_wire(d, True)
    return out


def python_path(db, raw: bytes):
    """(status, body bytes or error dict) of the Python path, micros as measured."""
    try:
        obj = decode_body(raw, MSGPACK)
        tree = matching.run(db, matching.parse_request(obj, db, SETTINGS), SETTINGS)
    except Exception as exc:  # noqa: BLE001 - the reference's typed error, judged by the caller
        return error_body(exc)
    return 200, tree


def fast_path(db, raw: bytes):
    return fastpath.respond(db, raw, SETTINGS, lambda *a: None)


def assert_same(db, raw: bytes, must_accept: bool = True) -> bytes | None:
    """The compiled answer of ``raw``: equal to the Python path's, or None where that one fails."""
    fast = fast_path(db, raw)
    status, ref = python_path(db, raw)
    if status != 200:
        assert 400 <= status < 500, ref
        assert fast is None, f"the compiled path answered a request the Python path refuses: {ref}"
        return None
    if fast is None:
        assert not must_accept, "the compiled path declined a plain request"
        return None
    got = msgpack.unpackb(fast, raw=False)
    ref["search"]["micros"] = got["search"]["micros"]
    expected = dumps(ref, True)
    assert fast == expected, _diff(got, msgpack.unpackb(expected, raw=False))
    return fast


def _diff(a: dict, b: dict) -> str:
    keys = [k for k in dict.fromkeys([*a, *b]) if a.get(k) != b.get(k)]
    return "differs at " + ", ".join(f"{k}: {a.get(k)!r:.120} != {b.get(k)!r:.120}" for k in keys) if keys \
        else "same values, other bytes"


def body(descriptor: dict, **options) -> bytes:
    return msgpack.packb({"descriptor": descriptor, **options}, use_bin_type=True)


# ----------------------------------------------------------- plain requests

OPTIONS = [
    {},
    {"include_physics": False},
    {"k": 5, "include_physics": False},
    {"k": 100, "include_physics": False},
    {"mode": "paper", "include_physics": False},
    {"mode": "paper", "radius": 40, "k": 3, "include_physics": False},
    {"kind": None, "occupancy": None, "radius": None, "frame": "normalized", "open_mesh": "reject"},
]


@pytest.mark.parametrize("name", sorted(reference_shapes()))
def test_equal_to_python_path(db, descriptors, name):
    answered = 0
    for (shape, kind, occ), desc in descriptors.items():
        if shape != name:
            continue
        for opts in OPTIONS:
            if assert_same(db, body(desc, **opts), must_accept=opts.get("mode") != "paper") is not None:
                answered += 1
        assert assert_same(db, body(desc, kind=kind, occupancy=occ, include_physics=False)) is not None
    assert answered >= 6 * 5


def test_moment_nodes_uses_the_moment_index(db, descriptors):
    """The tiny database has moment/surface only: moment/nodes falls back to it, as variant_of does."""
    assert "moment/nodes" not in db.indexes
    got = msgpack.unpackb(assert_same(db, body(descriptors["box", "moment", "nodes"], include_physics=False)))
    assert got["kind"] == "moment" and got["occupancy"] == "nodes"


def test_physics_blob_is_the_stored_payload(db, descriptors):
    got = msgpack.unpackb(assert_same(db, body(descriptors["torus", "improved_voxel", "surface"])))
    assert got["physics"] == db.reader.payload_bytes(got["entry_id"])


# ------------------------------------------------------------- field lists

def test_c_field_tables_are_the_python_field_lists():
    """Every key _fastmatch.c reads or writes is the Python list's, both ways: the descriptor's
    fields (shapedb.wire, with which are required), a frame's and a typed array's, the request's
    (a subset: this path declines mesh queries and their options) and the response's, nested
    models too (MatchResponse's fields but its last, link: this path answers no mesh query)."""
    from service.fastpath import _fastmatch as c
    from service.schemas import HitOut, MatchRequest, MatchResponse, QueryMassOut, SearchInfo, TypedArray
    from shapedb.wire import DESCRIPTOR_FIELDS, FRAME_FIELDS, encode_array

    assert c.DESCRIPTOR_FIELDS == tuple((f.name, f.required) for f in DESCRIPTOR_FIELDS)
    assert c.FRAME_FIELDS == tuple(f.name for f in FRAME_FIELDS)
    assert c.TYPED_ARRAY_KEYS == tuple(TypedArray.model_fields) == tuple(encode_array(np.zeros(1)))
    assert set(c.REQUEST_FIELDS) <= set(MatchRequest.model_fields) and "mesh" not in c.REQUEST_FIELDS
    assert c.RESPONSE_KEYS + ("link",) == tuple(MatchResponse.model_fields)
    assert c.QUERY_MASS_KEYS == tuple(QueryMassOut.model_fields)
    assert c.SEARCH_KEYS == tuple(SearchInfo.model_fields)
    assert c.HIT_KEYS == tuple(HitOut.model_fields)


@pytest.mark.parametrize("include_physics", [True, False])
def test_python_response_follows_the_model(db, descriptors, include_physics):
    """matching.run builds its tree in MatchResponse's field order, nested models too."""
    from service.schemas import HitOut, MatchResponse, QueryMassOut, SearchInfo

    raw = body(descriptors["box", "improved_voxel", "surface"], k=2, include_physics=include_physics)
    status, tree = python_path(db, raw)
    assert status == 200
    assert list(tree) == [k for k in MatchResponse.model_fields if k in tree]
    assert {"physics", "physics_ref"} & set(tree) == {"physics" if include_physics else "physics_ref"}
    assert list(tree["query_mass"]) == list(QueryMassOut.model_fields)
    assert list(tree["search"]) == list(SearchInfo.model_fields)
    assert all(list(h) == list(HitOut.model_fields) for h in tree["hits"])


# ------------------------------------------------------ other valid encodings

def pack_wide(obj) -> bytes:
    """Valid msgpack in the widest forms (int64, str32, bin32, map32, array32)."""
    if obj is None:
        return b"\xc0"
    if obj is True or obj is False:
        return b"\xc3" if obj else b"\xc2"
    if isinstance(obj, int):
        return b"\xd3" + struct.pack(">q", obj)
    if isinstance(obj, float):
        return b"\xcb" + struct.pack(">d", obj)
    if isinstance(obj, str):
        raw = obj.encode()
        return b"\xdb" + struct.pack(">I", len(raw)) + raw
    if isinstance(obj, bytes):
        return b"\xc6" + struct.pack(">I", len(obj)) + obj
    if isinstance(obj, list):
        return b"\xdd" + struct.pack(">I", len(obj)) + b"".join(pack_wide(x) for x in obj)
    if isinstance(obj, dict):
        return b"\xdf" + struct.pack(">I", len(obj)) + b"".join(pack_wide(k) + pack_wide(v) for k, v in obj.items())
    raise TypeError(type(obj))


def reversed_keys(obj):
    if isinstance(obj, dict):
        return {k: reversed_keys(obj[k]) for k in reversed(list(obj))}
    if isinstance(obj, list):
        return [reversed_keys(x) for x in obj]
    return obj


@pytest.mark.parametrize("kind", ["moment", "voxel", "improved_voxel"])
def test_other_encodings(db, descriptors, kind):
    req = {"descriptor": descriptors["fragment", kind, "surface"], "k": 3, "include_physics": False}
    req["descriptor"]["flags"] = {"closed": True, "n": 3, "neg": -5, "big": 2**40, "x": 1.5, "s": "abc",
                                  "none": None, "huge": 2**64 - 1, "min": -2**63}
    plain = assert_same(db, msgpack.packb(req, use_bin_type=True))
    wide = dict(req, descriptor=dict(req["descriptor"], flags={k: v for k, v in req["descriptor"]["flags"].items()
                                                                 if k != "huge"}))
    for raw in (pack_wide(wide), msgpack.packb(reversed_keys(req), use_bin_type=True),
                msgpack.packb(req, use_bin_type=True, use_single_float=True)):
        assert assert_same(db, raw) is not None
    assert msgpack.unpackb(plain)["flags"] == req["descriptor"]["flags"]


@pytest.mark.parametrize("kind", ["moment", "improved_voxel"])
@pytest.mark.parametrize("name", ["disc", "torus", "fragment"])
def test_optional_fields(db, descriptors, kind, name):
    """Without the exact inertia (older clients) query_mass comes from the moments and the canonical
    frame, computed alike; without the genus the search is unfiltered; both paths agree byte for byte."""
    desc = descriptors[name, kind, "surface"]
    bare = {k: v for k, v in desc.items() if k not in ("inertia", "genus")}
    for d in (desc, bare, {**bare, "genus": 0}, {**bare, "genus": 7}, {**desc, "genus": 2**31 - 1}):
        got = msgpack.unpackb(assert_same(db, body(d, k=5, include_physics=False)))
        assert set(got["query_mass"]) == {"volume", "center", "inertia"}
    with_j = msgpack.unpackb(assert_same(db, body(desc, include_physics=False)))["query_mass"]
    without = msgpack.unpackb(assert_same(db, body(bare, include_physics=False)))["query_mass"]
    assert with_j["inertia"]["data"] == desc["inertia"]["data"]
    j0 = np.frombuffer(with_j["inertia"]["data"], "<f8")
    j1 = np.frombuffer(without["inertia"]["data"], "<f8")
    assert np.max(np.abs(j1 - j0)) <= 1e-2 * np.max(np.abs(j0))  # exact unless the moments are near-equal


def test_fifteen_flags_and_long_strings(db, descriptors):
    desc = dict(descriptors["cube", "voxel", "surface"])
    desc["flags"] = {f"flag_{i:02d}_" + "x" * (2 * i): "v" * (20 * i) for i in range(15)}
    assert assert_same(db, body(desc, include_physics=False)) is not None


# ------------------------------------------------------------- refused bodies

def _mutations(desc):
    """(label, request dict or raw bytes) that the Python path refuses."""
    f0 = desc["frames"][0]
    nan_t = np.frombuffer(f0["T"]["data"], "<f8").copy()
    nan_t[5] = np.nan
    yield "nan in T", {"descriptor": {**desc, "frames": [{**f0, "T": {**f0["T"], "data": nan_t.tobytes()}}]}}
    yield "short T", {"descriptor": {**desc, "frames": [{**f0, "T": {**f0["T"], "data": f0["T"]["data"][:-8]}}]}}
    yield "T shape", {"descriptor": {**desc, "frames": [{**f0, "T": {**f0["T"], "shape": [16]}}]}}
    yield "T dtype", {"descriptor": {**desc, "frames": [{**f0, "T": {**f0["T"], "dtype": "<f4"}}]}}
    t0 = np.frombuffer(f0["T"]["data"], "<f8").reshape(4, 4)
    for what, change in (("T shear", lambda t: t.__setitem__((0, 1), t[0, 1] + 1e-3 * abs(t[0, 0]))),
                         ("T zero block", lambda t: t.__setitem__((slice(0, 3), slice(0, 3)), 0.0)),
                         ("T non-uniform scale", lambda t: t.__setitem__(2, t[2] * 1.001)),
                         ("T last row", lambda t: t.__setitem__((3, 3), 2.0))):
        t = t0.copy()
        change(t)
        yield what, {"descriptor": {**desc, "frames": [{**f0, "T": {**f0["T"], "data": t.tobytes()}}]}}
    for what, factor in (("T scaled by 1e140", 1e140), ("T scaled by 1e-140", 1e-140),
                         ("T scaled by 1 + 2 SIMILARITY_TOL", np.sqrt(1 + 2 * SIMILARITY_TOL))):
        yield what, {"descriptor": {**desc, "frames": [{**f0, "T": {**f0["T"], "data": rescaled(f0["T"]["data"],
                                                                                                factor)}}]}}
    far = t0.copy()
    far[1, 3] = 2 * FRAME_ORIGIN_MAX / desc["scale"]
    yield "T origin beyond the range", {"descriptor": {**desc, "frames": [{**f0, "T": {**f0["T"],
                                                                                        "data": far.tobytes()}}]}}
    yield "no frames", {"descriptor": {**desc, "frames": []}}
    yield "17 frames", {"descriptor": {**desc, "frames": [f0] * 17}}
    yield "grid", {"descriptor": {**desc, "grid": desc["grid"] + 1}}
    yield "protocol", {"descriptor": {**desc, "protocol": 2}}
    yield "protocol bool", {"descriptor": {**desc, "protocol": True}}
    yield "kind", {"descriptor": {**desc, "kind": "voxels"}}
    yield "occupancy", {"descriptor": {**desc, "occupancy": "volume"}}
    yield "scale 0", {"descriptor": {**desc, "scale": 0.0}}
    no_inertia = {k: v for k, v in desc.items() if k != "inertia"}
    for key, (lo, hi) in NUMBER_RANGES.items():
        for x in (float(np.nextafter(lo, -np.inf)), float(np.nextafter(hi, np.inf)), 1e300, -1e300):
            if not lo <= x <= hi:
                value = [x] * 3 if key in ("center", "moments") else x
                yield f"{key} {x!r}", {"descriptor": {**desc, key: value}}
                yield f"{key} {x!r}, no inertia", {"descriptor": {**no_inertia, key: value}}
    yield "scale negative", {"descriptor": {**desc, "scale": -1.0}}
    yield "scale 0, no inertia", {"descriptor": {**no_inertia, "scale": 0.0}}
    yield "moment 2 beyond the range", {"descriptor": {**desc, "moments": [0.1, 0.2, 2 * MOMENT_RANGE[1]]}}
    yield "volume int 0", {"descriptor": {**desc, "volume": 0}}
    yield "scale int negative", {"descriptor": {**desc, "scale": -3}}
    yield "moments int beyond the range", {"descriptor": {**desc, "moments": [0, 1, 2**40]}}
    yield "volume inf", {"descriptor": {**desc, "volume": float("inf")}}
    yield "volume bool", {"descriptor": {**desc, "volume": True}}
    yield "center 2", {"descriptor": {**desc, "center": [0.0, 1.0]}}
    yield "moments unsorted", {"descriptor": {**desc, "moments": [3.0, 2.0, 1.0]}}
    yield "moments negative", {"descriptor": {**desc, "moments": [-1.0, 2.0, 3.0]}}
    yield "flags list", {"descriptor": {**desc, "flags": [1]}}
    j = np.frombuffer(desc["inertia"]["data"], "<f8").reshape(3, 3).copy()
    skew = j.copy()
    skew[0, 1] += 1e-9 * abs(j).max()
    yield "inertia asymmetric", {"descriptor": {**desc, "inertia": {**desc["inertia"], "data": skew.tobytes()}}}
    nan_j = j.copy()
    nan_j[1, 1] = np.nan
    yield "inertia nan", {"descriptor": {**desc, "inertia": {**desc["inertia"], "data": nan_j.tobytes()}}}
    yield "inertia shape", {"descriptor": {**desc, "inertia": {**desc["inertia"], "shape": [9]}}}
    yield "inertia of 9 numbers", {"descriptor": {**desc, "inertia": j.ravel().tolist()}}
    yield "genus negative", {"descriptor": {**desc, "genus": -1}}
    yield "genus float", {"descriptor": {**desc, "genus": 1.0}}
    yield "genus bool", {"descriptor": {**desc, "genus": True}}
    yield "genus nil", {"descriptor": {**desc, "genus": None}}
    yield "genus too large", {"descriptor": {**desc, "genus": 2**31}}
    yield "k 0", {"descriptor": desc, "k": 0}
    yield "k over max", {"descriptor": desc, "k": SETTINGS.max_k + 1}
    yield "k float", {"descriptor": desc, "k": 1.0}
    yield "k bool", {"descriptor": desc, "k": True}
    yield "radius negative", {"descriptor": desc, "radius": -1}
    yield "mode", {"descriptor": desc, "mode": "fast"}
    yield "mode nil", {"descriptor": desc, "mode": None}
    yield "physics int", {"descriptor": desc, "include_physics": 1}
    yield "frame", {"descriptor": desc, "frame": "world"}
    yield "open_mesh", {"descriptor": desc, "open_mesh": "fill"}
    yield "extra key", {"descriptor": desc, "colour": "red"}
    yield "kind differs", {"descriptor": desc, "kind": "moment" if desc["kind"] != "moment" else "voxel"}
    yield "occupancy differs", {"descriptor": desc, "occupancy": "nodes"}
    yield "descriptor list", {"descriptor": [desc]}
    yield "no descriptor", {"k": 1}
    yield "mesh and descriptor", {"descriptor": desc, "mesh": {"vertices": [], "faces": []}}
    if desc["kind"] != "moment":
        bits = bytearray(f0["bits"]["data"])
        yield "no bits", {"descriptor": {**desc, "frames": [{"T": f0["T"]}]}}
        yield "empty bits", {"descriptor": {**desc, "frames": [{**f0, "bits": {**f0["bits"],
                                                                                 "data": bytes(len(bits))}}]}}
        yield "bits shape", {"descriptor": {**desc, "frames": [{**f0, "bits": {**f0["bits"], "shape": [1, 125]}}]}}
        if desc["kind"] == "improved_voxel":
            c = np.frombuffer(f0["centroids"]["data"], "<f8").copy()
            bits[0] ^= 1  # one cell more or less: the centroid rows no longer match
            yield "row count", {"descriptor": {**desc, "frames": [{**f0, "bits": {**f0["bits"], "data": bytes(bits)}}]}}
            c[4] = 1.5
            yield "centroid out of cell", {"descriptor": {**desc, "frames": [
                {**f0, "centroids": {**f0["centroids"], "data": c.tobytes()}}]}}
            c[4] = np.nan
            yield "centroid nan", {"descriptor": {**desc, "frames": [
                {**f0, "centroids": {**f0["centroids"], "data": c.tobytes()}}]}}
    good = msgpack.packb({"descriptor": desc}, use_bin_type=True)
    yield "trailing byte", good + b"\x00"
    yield "truncated", good[:-1]
    yield "duplicate key", b"\x82" + msgpack.packb("k") + b"\x01" + msgpack.packb("k") + b"\x00"
    yield "not a map", msgpack.packb([desc], use_bin_type=True)
    yield "bad utf-8", good.replace(b"\xa4kind", b"\xa4k\xffnd", 1)


def rescaled(data: bytes, factor: float) -> bytes:
    """The <f8 (4, 4) T of ``data`` with its first three rows times ``factor``."""
    t = np.frombuffer(data, "<f8").reshape(4, 4).copy()
    t[:3] *= factor
    return t.tobytes()


#: The descriptor's numbers and their ranges (shapedb.wire).
NUMBER_RANGES = {"volume": VOLUME_RANGE, "scale": SCALE_RANGE, "center": CENTER_RANGE, "moments": MOMENT_RANGE}


@pytest.mark.parametrize("kind", ["moment", "voxel", "improved_voxel"])
def test_refused_bodies_are_declined(db, descriptors, kind):
    desc = descriptors["l_shape", kind, "surface"]
    for label, req in _mutations(desc):
        raw = req if isinstance(req, bytes) else msgpack.packb(req, use_bin_type=True)
        status, err = python_path(db, raw)
        assert 400 <= status < 500, f"{label}: the reference accepts it, the case tests nothing"
        assert fast_path(db, raw) is None, f"{label}: answered by the compiled path"


@pytest.mark.parametrize("kind", ["moment", "improved_voxel"])
@pytest.mark.parametrize("inertia", [True, False])
def test_numbers_at_the_ends_of_their_range(db, descriptors, kind, inertia):
    """At each end of a number's range both paths answer, with the same bytes and finite arrays;
    one step beyond it, the Python path's typed 422 (invalid_descriptor, naming the number and
    its range) is the answer and the compiled path declines."""
    desc = descriptors["box", kind, "surface"]
    if not inertia:
        desc = {k: v for k, v in desc.items() if k != "inertia"}
    for key, (lo, hi) in NUMBER_RANGES.items():
        for end, beyond in ((lo, np.nextafter(lo, -np.inf)), (hi, np.nextafter(hi, np.inf))):
            for x, inside in ((end, True), (float(beyond), False)):
                value = [x] * 3 if key in ("center", "moments") else x
                changed = {**desc, key: value}
                if key == "scale":  # T scales by 1 / scale: rescaled with it
                    changed["frames"] = [{**fr, "T": {**fr["T"], "data": rescaled(fr["T"]["data"], desc["scale"] / x)}}
                                         for fr in desc["frames"]]
                raw = body(changed, include_physics=False)
                if inside:
                    got = msgpack.unpackb(assert_same(db, raw))
                    for name, arr in (("T_inv", got["T_inv"]), ("inertia", got["query_mass"]["inertia"])):
                        assert np.all(np.isfinite(np.frombuffer(arr["data"], "<f8"))), (key, x, name)
                else:
                    status, err = python_path(db, raw)
                    assert status == 422 and err["error"]["code"] == "invalid_descriptor", (key, x, err)
                    msg = f"{key} must be a number in [{float(lo)!r}, {float(hi)!r}], got"
                    assert err["error"]["message"].startswith(msg), err
                    assert fast_path(db, raw) is None, (key, x)


@pytest.mark.parametrize("kind", ["moment", "improved_voxel"])
def test_frame_scale_and_origin_decided_as_the_python_path_decides(db, descriptors, kind):
    """T's three rows times sqrt(1 + x SIMILARITY_TOL) (then s2 scale^2 - 1 is about x SIMILARITY_TOL),
    or its origin moved to y FRAME_ORIGIN_MAX / scale, x and y around 1 (the edges): the compiled path
    answers exactly when the Python path does, with its bytes."""
    desc = descriptors["box", kind, "surface"]
    f0 = desc["frames"][0]
    t0 = np.frombuffer(f0["T"]["data"], "<f8").reshape(4, 4)
    for edge in ("scale", "origin"):
        seen = set()
        for x in (0.0, 0.5, 0.999, 0.9999999, 1.0, 1.0000001, 1.001, 2.0, -0.5, -1.0000001, -2.0):
            t = t0.copy()
            if edge == "scale":
                t[:3, :3] *= np.sqrt(1.0 + x * SIMILARITY_TOL)
            else:
                t[0, 3] = x * FRAME_ORIGIN_MAX / desc["scale"]
            raw = body({**desc, "frames": [{**f0, "T": {**f0["T"], "data": t.tobytes()}}]}, include_physics=False)
            seen.add(python_path(db, raw)[0])
            assert_same(db, raw)  # answered and equal where the Python path answers, declined where it refuses
        assert seen == {200, 422}, edge  # both sides of the edge are tried


@pytest.mark.parametrize("kind", ["moment", "improved_voxel"])
def test_similarity_decided_as_the_python_path_decides(db, descriptors, kind):
    """T scaled along one row by sqrt(1 + x * SIMILARITY_TOL), x around 1 (the tolerance's edge):
    the compiled path answers exactly when the Python path does, with its bytes."""
    desc = descriptors["box", kind, "surface"]
    f0 = desc["frames"][0]
    t0 = np.frombuffer(f0["T"]["data"], "<f8").reshape(4, 4)
    seen = set()
    for x in (0.0, 0.5, 0.999, 0.9999999, 1.0, 1.0000001, 1.001, 2.0, -0.5, -1.0000001, -2.0):
        t = t0.copy()
        t[1, :3] *= np.sqrt(1.0 + x * SIMILARITY_TOL)
        raw = msgpack.packb({"descriptor": {**desc, "frames": [{**f0, "T": {**f0["T"], "data": t.tobytes()}}]},
                             "include_physics": False}, use_bin_type=True)
        seen.add(python_path(db, raw)[0])
        assert_same(db, raw)  # answered and equal where the Python path answers, declined where it refuses
    assert seen == {200, 422}  # both sides of the edge are tried


@pytest.mark.parametrize("kind", ["voxel", "improved_voxel"])
def test_unusual_valid_bodies_fall_back(db, descriptors, kind):
    """Accepted by the Python path, declined here: the route then answers with the Python path."""
    import base64

    desc = descriptors["disc", kind, "surface"]
    f0 = desc["frames"][0]
    cases = {
        "extra descriptor key": {"descriptor": {**desc, "comment": "hi"}},
        "extra frame key": {"descriptor": {**desc, "frames": [{**f0, "note": 1}]}},
        "base64 data": {"descriptor": {**desc, "frames": [{**f0, "T": {**f0["T"], "data":
                                                                       base64.b64encode(f0["T"]["data"]).decode()}}]}},
        "nested flags": {"descriptor": {**desc, "flags": {"list": [1, 2]}}},
        "density": {"descriptor": desc, "density": 1000.0},
        "inertia as lists": {"descriptor": {**desc, "inertia": np.frombuffer(desc["inertia"]["data"], "<f8")
                                            .reshape(3, 3).tolist()}},
        "T as lists": {"descriptor": {**desc, "frames": [{**f0, "T": np.frombuffer(f0["T"]["data"], "<f8")
                                                          .reshape(4, 4).tolist()}]}},
        "arrays option": {"descriptor": desc, "arrays": "lists"},
    }
    for label, req in cases.items():
        raw = msgpack.packb(req, use_bin_type=True)
        assert python_path(db, raw)[0] == 200, label
        assert fast_path(db, raw) is None, label


# ----------------------------------------------------------------- fuzzing

@hsettings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_bodies(db, descriptors, data):
    """Random byte edits: the compiled path never errs and never answers what the Python path would not."""
    key = data.draw(st.sampled_from(sorted(k for k in descriptors if k[0] in ("box", "fragment"))))
    raw = bytearray(body(descriptors[key], include_physics=False, k=2))
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["flip", "set", "insert", "delete", "truncate"]))
        i = data.draw(st.integers(0, len(raw) - 1))
        if op == "flip":
            raw[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "set":
            raw[i] = data.draw(st.integers(0, 255))
        elif op == "insert":
            raw.insert(i, data.draw(st.integers(0, 255)))
        elif op == "delete" and len(raw) > 1:
            del raw[i]
        else:
            del raw[max(i, 1):]
    assert_same(db, bytes(raw), must_accept=False)


# ------------------------------------------------- synthetic indexes, grid 5

GRID = 5  # 125 cells: 16 bytes, 3 padding bits
NB = (GRID ** 3 + 7) // 8


class SyntheticDB:
    """What the match paths read of a database (no store: include_physics=false only)."""

    variant = LoadedDatabase.variant

    def __init__(self, rng, n: int, genus=None):
        self.grid = GRID
        self.ref = {"name": "synthetic", "version": "v1"}
        bits = rng.integers(0, 256, size=(n, NB), dtype=np.uint8) & rng.integers(0, 256, size=(n, NB),
                                                                                 dtype=np.uint8)
        bits[:, -1] &= 0x1F  # clear the padding bits
        bits[:, 0] |= 1      # at least one cell
        if n > 3:
            bits[1] = bits[0]  # equal descriptors: tied distances
        counts = np.unpackbits(bits, axis=1, count=GRID ** 3, bitorder="little").sum(axis=1)
        offsets = np.zeros(n + 1, dtype=np.int64)
        offsets[1:] = np.cumsum(counts)
        cents = rng.random((int(offsets[-1]), 3)).astype(np.float32)
        moments = np.sort(rng.random((n, 3)), axis=1)
        ids = np.arange(0, 3 * n, 3, dtype=np.int64)  # entry ids with gaps
        self.indexes = {
            "voxel/surface": VariantIndex("voxel/surface", "voxel", "surface", VoxelIndex(bits, GRID, genus=genus),
                                          ids),
            "improved_voxel/surface": VariantIndex("improved_voxel/surface", "improved_voxel", "surface",
                                                   VoxelIndex(bits, GRID, cents, offsets, genus), ids),
            "moment/surface": VariantIndex("moment/surface", "moment", "surface", MomentIndex(moments, genus), ids),
        }
        self.entry_bits = bits
        self.fast = fastpath.build(self)


def synthetic_query(rng, kind: str, n_frames: int, near_bits=None) -> dict:
    frames = []
    scale = float(rng.uniform(0.1, 3.0))
    for _ in range(n_frames):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        T = np.eye(4)
        T[:3, :3] = q / scale
        T[:3, 3] = rng.normal(size=3)
        fr = {"T": {"dtype": "<f8", "shape": [4, 4], "data": T.tobytes()}}
        if kind != "moment":
            b = near_bits.copy() if near_bits is not None else rng.integers(0, 256, NB, dtype=np.uint8)
            b[rng.integers(0, NB)] ^= np.uint8(1 << rng.integers(0, 8))
            b[-1] &= 0x1F
            b[0] |= 1
            fr["bits"] = {"dtype": "|u1", "shape": [NB], "data": b.tobytes()}
            if kind == "improved_voxel":
                a = int(np.unpackbits(b, count=GRID ** 3, bitorder="little").sum())
                fr["centroids"] = {"dtype": "<f8", "shape": [a, 3], "data": rng.random((a, 3)).tobytes()}
        frames.append(fr)
    return {"protocol": 1, "kind": kind, "grid": GRID, "occupancy": "surface", "volume": 1.0,
            "center": [0.0, 0.0, 0.0], "scale": scale,
            "moments": sorted(rng.random(3).tolist()), "frames": frames}


@hsettings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 80), kind=st.sampled_from(["moment", "voxel",
                                                                                     "improved_voxel"]),
       n_frames=st.integers(1, 4), k=st.integers(1, 12), paper=st.booleans(), radius=st.integers(0, 20),
       topology=st.booleans())
def test_synthetic_indexes(seed, n, kind, n_frames, k, paper, radius, topology):
    """Random indexes; with ``topology`` the entries have genera (-1, 0, 1) and the query one (0 or 1),
    and k often exceeds the entries of the query's genus (the others then follow)."""
    rng = np.random.default_rng(seed)
    genus = rng.choice([-1, 0, 1], size=n, p=[0.1, 0.6, 0.3]) if topology else None
    sdb = SyntheticDB(rng, n, genus)
    near = sdb.entry_bits[rng.integers(0, n)] if rng.random() < 0.5 else None
    opts = {"k": k, "include_physics": False, **({"mode": "paper", "radius": radius} if paper else {})}
    query = synthetic_query(rng, kind, n_frames, near)
    if topology:
        query["genus"] = int(rng.integers(0, 2))
    assert_same(sdb, body(query, **opts), must_accept=not paper)


def test_padding_bits_are_refused():
    rng = np.random.default_rng(3)
    sdb = SyntheticDB(rng, 10)
    desc = synthetic_query(rng, "voxel", 1)
    b = bytearray(desc["frames"][0]["bits"]["data"])
    b[-1] |= 0x80
    desc["frames"][0]["bits"]["data"] = bytes(b)
    raw = body(desc, include_physics=False)
    assert 400 <= python_path(sdb, raw)[0] < 500
    assert fast_path(sdb, raw) is None


def test_build_checks_its_inputs(db):
    from service.fastpath._fastmatch import FastMatch

    vi = db.indexes["voxel/surface"]
    good = (vi.index.scan, vi.row_ids, 1, vi.variant)
    kinds, occs = ("moment", "voxel", "improved_voxel"), ("surface", "nodes")
    ref = b"/v1/entries/{}/physics"
    LIMITS = SIMILARITY_TOL, VOLUME_RANGE, SCALE_RANGE, CENTER_RANGE, MOMENT_RANGE, FRAME_ORIGIN_MAX
    FastMatch(db.grid, kinds, occs, (None, None, good, None, None, None), b"\x80", ref, *LIMITS)
    with pytest.raises(ValueError):  # a voxel scan offered as improved
        FastMatch(db.grid, kinds, occs, (None, None, None, None, (vi.index.scan, vi.row_ids, 2, "x"), None),
                  b"\x80", ref, *LIMITS)
    with pytest.raises(ValueError):  # row ids of another length
        FastMatch(db.grid, kinds, occs, (None, None, (vi.index.scan, vi.row_ids[:-1], 1, "x"), None, None, None),
                  b"\x80", ref, *LIMITS)
    with pytest.raises(ValueError):  # another grid
        FastMatch(db.grid + 1, kinds, occs, (None, None, good, None, None, None), b"\x80", ref, *LIMITS)
    with pytest.raises(ValueError):
        FastMatch(db.grid, ("voxel", "moment", "improved_voxel"), occs, (None,) * 6, b"\x80", ref, *LIMITS)
    with pytest.raises(ValueError):  # no place for the id
        FastMatch(db.grid, kinds, occs, (None,) * 6, b"\x80", b"/v1/entries/physics", *LIMITS)
    for bad in (-1e-6, 1.0, float("nan")):
        with pytest.raises(ValueError, match="similarity_tol"):
            FastMatch(db.grid, kinds, occs, (None,) * 6, b"\x80", ref, bad, *LIMITS[1:])
    for i, name in enumerate(("volume_range", "scale_range", "center_range", "moment_range")):
        for bad in ((1.0, 0.0), (float("nan"), 1.0), (0.0, float("inf"))):
            ranges = list(LIMITS[1:])
            ranges[i] = bad
            with pytest.raises(ValueError, match=name):
                FastMatch(db.grid, kinds, occs, (None,) * 6, b"\x80", ref, SIMILARITY_TOL, *ranges)
    for bad in (0.0, -1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="frame_origin_max"):
            FastMatch(db.grid, kinds, occs, (None,) * 6, b"\x80", ref, *LIMITS[:-1], bad)


# -------------------------------------------------------------------- batch

class _Metrics:
    @staticmethod
    def observe_search(*args):
        pass


def test_batch_equals_python_path(db, descriptors):
    """Answered, declined-but-valid, refused and mesh queries in one batch: the Python path's bytes."""
    from service.routers.match import _batch_item

    good = [descriptors[k] for k in [("box", "improved_voxel", "surface"), ("torus", "voxel", "nodes"),
                                     ("sphere", "moment", "surface")]]
    nan_frames = [dict(good[0]["frames"][0], T={**good[0]["frames"][0]["T"], "data": b"\xff" * 128})]
    box_v, box_f = reference_shapes()["box"]
    queries = [
        {"descriptor": good[0], "include_physics": False, "k": 3},
        {"descriptor": good[1]},                                  # with the physics blob
        {"descriptor": {**good[2], "comment": "extra key"}},      # valid, declined: Python path
        {"descriptor": {**good[0], "frames": nan_frames}},        # refused: a typed error in its slot
        {"mesh": {"vertices": box_v.tolist(), "faces": box_f.tolist()}, "include_physics": False},
        {"descriptor": good[2], "mode": "paper", "include_physics": False},
    ]
    raw = msgpack.packb({"queries": queries}, use_bin_type=True)
    fast = fastpath.respond_batch(db, raw, SETTINGS, lambda *a: None,
                                   lambda item: _batch_item(db, item, SETTINGS, _Metrics))
    assert fast is not None
    ref = {"database": db.ref, "results": [_batch_item(db, q, SETTINGS, _Metrics) for q in queries]}
    got = msgpack.unpackb(fast, raw=False)
    assert [("error" in r) for r in got["results"]] == [False, False, False, True, False, False]
    for g, r in zip(got["results"], ref["results"]):
        if "search" in r:
            r["search"]["micros"] = g["search"]["micros"]
    assert fast == dumps(ref, True)
    # every answered slot is what a single query answers
    for q, g in zip(queries, got["results"]):
        if "error" not in g:
            status, single = python_path(db, msgpack.packb(q, use_bin_type=True))
            single["search"]["micros"] = g["search"]["micros"]
            assert status == 200 and g == msgpack.unpackb(dumps(single, True))


def test_batch_shapes_left_to_the_python_path(db, descriptors):
    from service.routers.match import _batch_item

    one = {"descriptor": descriptors["box", "voxel", "surface"]}
    fallback = lambda item: _batch_item(db, item, SETTINGS, _Metrics)  # noqa: E731
    for req in ({"queries": [one] * (SETTINGS.max_batch + 1)}, {"queries": [one], "extra": 1}, {"queries": one},
                [one]):
        raw = msgpack.packb(req, use_bin_type=True)
        assert fastpath.respond_batch(db, raw, SETTINGS, lambda *a: None, fallback) is None
    empty = fastpath.respond_batch(db, msgpack.packb({"queries": []}), SETTINGS, lambda *a: None, fallback)
    assert msgpack.unpackb(empty) == {"database": db.ref, "results": []}
