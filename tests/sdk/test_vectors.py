"""The SDK reproduces the shared vectors (which the C client reproduces too)."""

import glob
import os

import msgpack
import numpy as np
import pytest

from shapedb.errors import DescriptorError, MeshError, WireError
from shapedb.geometry import describe, distance, native, prepare_solid, surface_topology
from shapedb.wire import decode_array, descriptor_from_wire

HERE = os.path.join(os.path.dirname(__file__), "..", "vectors")
FILES = sorted(f for f in glob.glob(os.path.join(HERE, "*.msgpack")) if not f.endswith("pairs.msgpack"))


def _load(path):
    with open(path, "rb") as fh:
        return msgpack.unpackb(fh.read())


def test_vectors_exist():
    assert len(FILES) >= 12


@pytest.mark.parametrize("path", FILES, ids=[os.path.basename(f) for f in FILES])
def test_vector(path):
    vec = _load(path)
    v, f = decode_array(vec["vertices"]), decode_array(vec["faces"])
    solid = prepare_solid(v, f)
    assert solid.mass.volume == pytest.approx(vec["volume"], rel=1e-9)
    assert np.allclose(solid.mass.center, decode_array(vec["center"]), atol=1e-9 * solid.mass.volume ** (1 / 3))
    inertia = decode_array(vec["inertia"])
    assert np.max(np.abs(solid.mass.inertia - inertia)) <= 1e-9 * np.max(np.abs(inertia))
    assert surface_topology(solid.faces, len(solid.vertices)) == (vec["components"], vec["genus"])
    for key, wire in vec["descriptors"].items():
        kind, occ = key.split("/")
        expected = descriptor_from_wire(wire)
        got = describe(v, f, kind=kind, occupancy=occ, grid=expected.grid)
        assert got.genus == expected.genus == vec["genus"], key
        assert np.max(np.abs(got.inertia - expected.inertia)) <= 1e-9 * np.max(np.abs(inertia)), key
        assert len(got.frames) == len(expected.frames), key
        assert got.flags == expected.flags
        assert np.allclose(got.moments, expected.moments, atol=1e-9)
        for a, b in zip(got.frames, expected.frames):
            assert np.allclose(a.T, b.T, atol=1e-9), key
            if b.bits is not None:
                assert np.array_equal(a.bits, b.bits), key
            if b.centroids is not None:
                assert np.allclose(a.centroids, b.centroids, atol=1e-9), key


def test_pairwise_distances():
    pairs = _load(os.path.join(HERE, "pairs.msgpack"))
    names = pairs["names"]
    descs = {}
    for n in names:
        vec = _load(os.path.join(HERE, f"{n}.msgpack"))
        descs[n] = {k: descriptor_from_wire(w) for k, w in vec["descriptors"].items()}
    for key, table in pairs["pairs"].items():
        dist, frame = decode_array(table["distance"]), decode_array(table["frame"])
        for i, a in enumerate(names):
            for j, b in enumerate(names):
                d, fi = distance(descs[a][key], descs[b][key].canonical())
                assert d == pytest.approx(dist[i, j], abs=1e-9)
                assert fi == frame[i, j]
        assert np.allclose(np.diag(dist), 0.0, atol=1e-9)  # each vector matches itself


@pytest.mark.parametrize("backend", [pytest.param("c", marks=pytest.mark.skipif(
    not native.compiled(), reason="shapedb was installed without its compiled describe")), "numpy"])
def test_rejections(backend):
    # errors/errors.msgpack: the meshes refused, with the code and message the C client gives too
    cases = _load(os.path.join(HERE, "errors", "errors.msgpack"))["cases"]
    assert len(cases) >= 5
    for case in cases:
        v, f = decode_array(case["vertices"]), decode_array(case["faces"])
        with pytest.raises(MeshError) as exc:
            describe(v, f, backend=backend)
        assert (exc.value.code, str(exc.value)) == (case["code"], case["message"]), case["name"]


def test_wire_ranges():
    # errors/descriptors.msgpack: descriptors around each range of the wire form; the C decoder
    # reads the same cases (clients/c/tests/test_vectors.c)
    cases = _load(os.path.join(HERE, "errors", "descriptors.msgpack"))["cases"]
    assert sum(c["code"] == "ok" for c in cases) >= 3 and sum(c["code"] != "ok" for c in cases) >= 15
    for case in cases:
        wire = msgpack.unpackb(case["descriptor"], raw=False)
        if case["code"] == "ok":
            descriptor_from_wire(wire)
            continue
        with pytest.raises((DescriptorError, WireError)) as exc:
            descriptor_from_wire(wire)
        field = case["field"]
        assert exc.value.code == case["code"], case["name"]
        assert str(exc.value)[:len(field) + 1] in (field + " ", field + ":"), (case["name"], str(exc.value))
