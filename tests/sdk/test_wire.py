"""Wire forms round-trip, and malformed input gets a typed error."""

import base64

import msgpack
import numpy as np
import pytest
import trimesh

from shapedb.errors import DescriptorError, WireError
from shapedb.geometry import describe, distance
from shapedb.wire import decode_array, descriptor_from_wire, descriptor_to_wire, encode_array

BOX = trimesh.creation.box((2.0, 1.0, 0.5))


@pytest.mark.parametrize("arr", [np.arange(12.0).reshape(4, 3), np.arange(7, dtype=np.uint8),
                                 np.arange(6, dtype=np.int64).reshape(2, 3), np.zeros((0, 3)),
                                 np.arange(6, dtype=">f8")])
@pytest.mark.parametrize("binary", [True, False])
def test_array_round_trip(arr, binary):
    out = decode_array(encode_array(arr, binary))
    assert np.array_equal(out, arr) and out.dtype.byteorder in "=|<"


@pytest.mark.parametrize("obj,msg", [
    ({"dtype": "<f8", "shape": [2], "data": b"\0" * 15}, "needs 16"),
    ({"dtype": "<c16", "shape": [1], "data": b"\0" * 16}, "dtype"),
    ({"dtype": "<f8", "shape": [-1], "data": b""}, "shape"),
    ({"dtype": "<f8", "shape": [2], "data": "!!notbase64"}, "base64"),
    ({"dtype": "<f8", "shape": [2]}, "exactly"),
    ({"dtype": "<f8", "shape": [2 ** 39, 2 ** 39], "data": b""}, "shape"),
    ("not a dict", "object"),
])
def test_array_rejects(obj, msg):
    with pytest.raises(WireError, match=msg):
        decode_array(obj)


def test_array_size_limit():
    with pytest.raises(WireError, match="over the limit"):
        decode_array({"dtype": "<f8", "shape": [1000, 1000], "data": b""}, max_bytes=1000)


@pytest.mark.parametrize("kind", ["moment", "voxel", "improved_voxel"])
@pytest.mark.parametrize("binary", [True, False])
def test_descriptor_round_trip(kind, binary):
    d = describe(BOX.vertices, BOX.faces, kind=kind)
    wire = descriptor_to_wire(d, binary)
    if binary:
        wire = msgpack.unpackb(msgpack.packb(wire))
    back = descriptor_from_wire(wire)
    assert len(back.frames) == len(d.frames)
    assert distance(back, d.canonical()) == distance(d, d.canonical())
    assert all(np.array_equal(a.T, b.T) for a, b in zip(back.frames, d.frames))


def _wire():
    return descriptor_to_wire(describe(BOX.vertices, BOX.faces), binary=False)


def _mutate(path, value):
    w = _wire()
    target = w
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return w


@pytest.mark.parametrize("path,value,msg", [
    (("protocol",), 2, "protocol"),
    (("kind",), "spheres", "kind"),
    (("grid",), 3, "grid"),
    (("volume",), -1.0, "volume"),
    (("volume",), float("nan"), "volume"),
    (("moments",), [3.0, 2.0, 1.0], "sorted"),
    (("frames",), [], "frames"),
    (("frames", 0, "bits"), {"dtype": "|u1", "shape": [124], "data": base64.b64encode(b"\1" * 124).decode()}, r"\(125,\)"),
    (("frames", 0, "bits"), {"dtype": "|u1", "shape": [125], "data": base64.b64encode(b"\0" * 125).decode()}, "no occupied"),
    (("frames", 0, "centroids"), {"dtype": "<f8", "shape": [1, 3], "data": base64.b64encode(b"\0" * 24).decode()}, "shape"),
    (("frames", 0, "T"), {"dtype": "<f8", "shape": [4, 4], "data": base64.b64encode(np.full(16, np.nan).tobytes()).decode()}, "NaN"),
])
def test_descriptor_rejects(path, value, msg):
    with pytest.raises((DescriptorError, WireError), match=msg):
        descriptor_from_wire(_mutate(path, value))


def test_descriptor_rejects_padding_bits():
    d = describe(BOX.vertices, BOX.faces, kind="voxel", grid=5)  # 125 cells in 16 bytes
    w = descriptor_to_wire(d)
    bits = bytearray(w["frames"][0]["bits"]["data"])
    bits[-1] |= 0x80
    w["frames"][0]["bits"]["data"] = bytes(bits)
    with pytest.raises(DescriptorError, match="padding"):
        descriptor_from_wire(w)
