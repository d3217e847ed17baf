"""Wire forms round-trip, and malformed input gets a typed error."""

import base64
import re

import msgpack
import numpy as np
import pytest
import trimesh

from shapedb.errors import DescriptorError, WireError
from shapedb.geometry import describe, distance, native
from shapedb.geometry.descriptor import query_mass
from shapedb.geometry.frames import similarity_mask
from shapedb.geometry.tolerances import COORD_MAX, EXTENT_MIN, SIMILARITY_TOL, VOLUME_MIN_REL
from shapedb.wire import (
    CENTER_RANGE,
    DESCRIPTOR_FIELDS,
    FRAME_FIELDS,
    FRAME_ORIGIN_MAX,
    MOMENT_RANGE,
    SCALE_RANGE,
    VOLUME_RANGE,
    decode_array,
    descriptor_from_wire,
    descriptor_to_wire,
    encode_array,
)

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
    (("frames", 0, "bits"),
     {"dtype": "|u1", "shape": [124], "data": base64.b64encode(b"\1" * 124).decode()}, r"\(125,\)"),
    (("frames", 0, "bits"),
     {"dtype": "|u1", "shape": [125], "data": base64.b64encode(b"\0" * 125).decode()}, "no occupied"),
    (("frames", 0, "centroids"),
     {"dtype": "<f8", "shape": [1, 3], "data": base64.b64encode(b"\0" * 24).decode()}, "shape"),
    (("frames", 0, "T"),
     {"dtype": "<f8", "shape": [4, 4], "data": base64.b64encode(np.full(16, np.nan).tobytes()).decode()}, "NaN"),
    (("inertia",), {"dtype": "<f8", "shape": [3, 3], "data": base64.b64encode(np.arange(9.0).tobytes()).decode()},
     "symmetric"),
    (("inertia",), {"dtype": "<f8", "shape": [3, 3], "data": base64.b64encode(np.full(9, np.inf).tobytes()).decode()},
     "NaN or infinite"),
    (("inertia",), {"dtype": "<f8", "shape": [9], "data": base64.b64encode(np.eye(3).tobytes()).decode()}, "shape"),
    (("inertia",), [[1.0, 0.0, 0.0]] * 2, "shape must be"),  # nested lists are read, of the right shape only
    (("inertia",), [[1.0, 0.0, 0.0], [0.0, True, 0.0], [0.0, 0.0, 1.0]], "numbers"),
    (("genus",), -1, "genus"),
    (("genus",), 1.0, "genus"),
    (("genus",), True, "genus"),
    (("genus",), None, "genus"),
    (("genus",), 2**31, "genus"),
])
def test_descriptor_rejects(path, value, msg):
    with pytest.raises((DescriptorError, WireError), match=msg):
        descriptor_from_wire(_mutate(path, value))


@pytest.mark.parametrize("binary", [True, False])
def test_optional_fields_round_trip_and_may_be_absent(binary):
    """inertia and genus travel exactly; a descriptor without them (older writers) still decodes."""
    d = describe(BOX.vertices, BOX.faces)
    wire = descriptor_to_wire(d, binary)
    back = descriptor_from_wire(wire)
    assert np.array_equal(back.inertia, d.inertia) and back.genus == d.genus == 0
    bare = descriptor_from_wire({k: v for k, v in wire.items() if k not in ("inertia", "genus")})
    assert bare.inertia is None and bare.genus is None
    assert "inertia" not in descriptor_to_wire(bare, binary) and "genus" not in descriptor_to_wire(bare, binary)


def test_descriptor_rejects_padding_bits():
    d = describe(BOX.vertices, BOX.faces, kind="voxel", grid=5)  # 125 cells in 16 bytes
    w = descriptor_to_wire(d)
    bits = bytearray(w["frames"][0]["bits"]["data"])
    bits[-1] |= 0x80
    w["frames"][0]["bits"]["data"] = bytes(bits)
    with pytest.raises(DescriptorError, match="padding"):
        descriptor_from_wire(w)


def _t(m, b=(0.1, -2.0, 3.0), last=(0.0, 0.0, 0.0, 1.0)):
    t = np.zeros((4, 4))
    t[:3, :3], t[:3, 3], t[3] = m, b, last
    return t


def _rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.diag(r))  # orthogonal, det +-1


@pytest.mark.parametrize("seed", range(20))
def test_similarity_mask_accepts_scaled_rotations_and_reflections(seed):
    rng = np.random.default_rng(seed)
    s = 10.0 ** rng.uniform(-6, 6)
    ts = np.stack([_t(s * _rotation(seed)), _t(s * _rotation(seed) * [1, -1, 1]), _t(s * np.eye(3))])
    assert similarity_mask(ts).all()


@pytest.mark.parametrize("what,t", [
    ("zero block", _t(np.zeros((3, 3)))),
    ("rank 2", _t(np.diag([1.0, 1.0, 0.0]))),
    ("non-uniform scale", _t(np.diag([1.0, 1.0, 1.0 + 1e-4]))),
    ("shear", _t(np.array([[1.0, 1e-4, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))),
    ("projective last row", _t(np.eye(3), last=(0.0, 0.0, 1e-9, 1.0))),
    ("last row scaled", _t(np.eye(3), last=(0.0, 0.0, 0.0, 2.0))),
    ("overflowing scale", _t(1e200 * np.eye(3))),
])
def test_similarity_mask_refuses(what, t):
    assert not similarity_mask(t[None])[0], what


def test_similarity_tolerance_is_relative_to_the_scale():
    """A deviation just inside SIMILARITY_TOL * s2 passes, one well outside fails, at any scale."""
    for s in (1e-3, 1.0, 1e3):
        inside = s * np.diag([1.0, 1.0, np.sqrt(1 + 0.5 * SIMILARITY_TOL)])
        outside = s * np.diag([1.0, 1.0, np.sqrt(1 + 2.0 * SIMILARITY_TOL)])
        assert similarity_mask(_t(inside)[None])[0] and not similarity_mask(_t(outside)[None])[0]


@pytest.mark.parametrize("binary", [True, False])
def test_descriptor_rejects_a_frame_that_is_not_a_similarity(binary):
    """The decoder refuses it, in any frame, and names the frame."""
    d = describe(BOX.vertices, BOX.faces, kind="improved_voxel")
    for f in range(len(d.frames)):
        w = descriptor_to_wire(d, binary)
        t = decode_array(w["frames"][f]["T"]).copy()
        t[0, 1] += 1e-3 * abs(t[0, 0])  # a shear
        w["frames"][f]["T"] = encode_array(t, binary)
        if binary:
            w = msgpack.unpackb(msgpack.packb(w))
        with pytest.raises(DescriptorError, match=rf"frames\[{f}\]\.T is not a similarity"):
            descriptor_from_wire(w)


@pytest.mark.parametrize("binary", [True, False])
def test_the_encoder_writes_the_field_list(binary):
    """descriptor_to_wire writes DESCRIPTOR_FIELDS in their order (every one, for a descriptor with
    inertia and genus), and each frame FRAME_FIELDS, by kind."""
    names = [f.name for f in FRAME_FIELDS]
    for kind, n_frame_keys in [("moment", 1), ("voxel", 2), ("improved_voxel", 3)]:
        w = descriptor_to_wire(describe(BOX.vertices, BOX.faces, kind=kind), binary)
        assert list(w) == [f.name for f in DESCRIPTOR_FIELDS]
        assert all(list(fr) == names[:n_frame_keys] for fr in w["frames"])


@pytest.mark.parametrize("kind", ["moment", "voxel", "improved_voxel"])
def test_the_decoder_requires_what_the_field_list_requires(kind):
    """Without a required field a descriptor gets a typed error; without an optional one it decodes.
    Frames: each field a kind's frames carry (T always, bits and centroids by kind) is required."""
    w = descriptor_to_wire(describe(BOX.vertices, BOX.faces, kind=kind), binary=True)
    for field in DESCRIPTOR_FIELDS:
        bare = {k: v for k, v in w.items() if k != field.name}
        if field.required:
            with pytest.raises((DescriptorError, WireError), match=field.name):
                descriptor_from_wire(bare)
        else:
            descriptor_from_wire(bare)
    for field in FRAME_FIELDS:
        if field.name in w["frames"][0]:  # the fields this kind's frames carry: each one needed
            bare = {**w, "frames": [{k: v for k, v in fr.items() if k != field.name} for fr in w["frames"]]}
            with pytest.raises(DescriptorError, match=field.name):
                descriptor_from_wire(bare)


# ------------------------------------------------ the ranges of the numbers

#: Each number of a descriptor and its range; vectors have three numbers in it.
RANGES = {"volume": VOLUME_RANGE, "scale": SCALE_RANGE, "center": CENTER_RANGE, "moments": MOMENT_RANGE}
BACKENDS = ["numpy"] + (["c"] if native.compiled() else [])


def _with(key, x):
    """The box's wire descriptor with ``key`` set to x (each of three for a vector); a new scale
    takes T along (T scales by 1 / scale) when x is a float."""
    w = _wire()
    if key == "scale" and isinstance(x, float) and np.isfinite(x) and x > 0:
        w["frames"] = [{**fr, "T": _times(fr["T"], w["scale"] / x)} for fr in w["frames"]]
    w[key] = [x, x, x] if isinstance(w[key], list) else x
    return w


def _times(typed, factor, rows=slice(0, 3), cols=slice(0, 4)):
    """The JSON typed (4, 4) array ``typed`` with ``[rows, cols]`` times ``factor``."""
    t = decode_array(typed, "T", "<f8", (4, 4)).copy()
    t[rows, cols] *= factor
    return encode_array(t, binary=False)


def test_the_ranges_follow_from_the_mesh_limits():
    """Written out from docs/descriptors.md, sections 1 and 5, independently of shapedb.wire."""
    assert (VOLUME_MIN_REL, EXTENT_MIN, COORD_MAX) == (1e-9, 1e-40, 1e40)
    assert VOLUME_RANGE == pytest.approx((1e-129, 8e120), rel=1e-13)
    assert SCALE_RANGE == pytest.approx((1e-43, 2e40), rel=1e-13)
    assert CENTER_RANGE == (-COORD_MAX, COORD_MAX)
    assert MOMENT_RANGE == pytest.approx((0.0, 1e6), rel=1e-13)


@pytest.mark.parametrize("key", sorted(RANGES))
@pytest.mark.parametrize("end", [0, 1])
def test_numbers_at_the_ends_of_their_range_decode(key, end):
    x = RANGES[key][end]
    d = descriptor_from_wire(_with(key, x))
    assert np.all(np.asarray(getattr(d, key)) == x)
    m = query_mass(d)  # what the service answers as query_mass: finite at the ends
    assert np.all(np.isfinite(m.inertia)) and np.isfinite(m.volume) and np.all(np.isfinite(m.center))


@pytest.mark.parametrize("key", sorted(RANGES))
@pytest.mark.parametrize("binary", [True, False])
def test_numbers_outside_their_range_are_refused(key, binary):
    lo, hi = RANGES[key]
    outside = [float(np.nextafter(lo, -np.inf)), float(np.nextafter(hi, np.inf)), 1e300, -1e300, float("inf"),
               float("nan"), True, "1"] + ([-1.0] if lo >= 0 else []) + ([0.0] if lo > 0 else [])
    huge = [10**400, -(10**400)]  # JSON integers beyond float64 (msgpack has none)
    for x in outside + ([] if binary else huge):
        w = _with(key, x)
        if binary:
            w = msgpack.unpackb(msgpack.packb(w))
        msg = f"{key} must be a number in [{float(lo)!r}, {float(hi)!r}], got"
        with pytest.raises(DescriptorError, match=re.escape(msg)):
            descriptor_from_wire(w)


def test_scale_out_of_range_is_refused_with_or_without_inertia():
    """A scale of 1e300 would give an infinite inertia L^7 M^T diag(l) M without the exact inertia."""
    w = _wire()
    for bare in (w, {k: v for k, v in w.items() if k != "inertia"}):
        for x in (1e300, 0.0, -1.0, 1e-300):
            with pytest.raises(DescriptorError, match="scale must be a number in"):
                descriptor_from_wire({**bare, "scale": x})


def _box(sides, center=(0.0, 0.0, 0.0)):
    m = trimesh.creation.box((1.0, 1.0, 1.0))
    return m.vertices * np.asarray(sides) + np.asarray(center), m.faces


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name,sides,center", [
    ("the largest cube", (2 * COORD_MAX,) * 3, (0.0, 0.0, 0.0)),
    ("a needle across the whole range", (2 * COORD_MAX, 3.2e-5 * 2 * COORD_MAX, 3.2e-5 * 2 * COORD_MAX), (0, 0, 0)),
    ("a small cube at the corner", (COORD_MAX / 4,) * 3, (COORD_MAX * 7 / 8,) * 3),
    ("the smallest cube", (EXTENT_MIN,) * 3, (0.0, 0.0, 0.0)),
    # largest side EXTENT_MIN, volume 1.024 VOLUME_MIN_REL diagonal^3: near both lower ends
    ("the thinnest needle", (EXTENT_MIN, 3.2e-5 * EXTENT_MIN, 3.2e-5 * EXTENT_MIN), (0.0, 0.0, 0.0)),
])
def test_every_mesh_the_sdk_accepts_gives_numbers_in_range(backend, name, sides, center):
    """Meshes at the edges of section 1's limits: their descriptors decode (both describe backends)."""
    v, f = _box(sides, center)
    assert np.abs(v).max() <= COORD_MAX
    for kind in ("moment", "improved_voxel"):
        d = describe(v, f, kind=kind, backend=backend)
        back = descriptor_from_wire(msgpack.unpackb(msgpack.packb(descriptor_to_wire(d))))
        assert back.scale == d.scale and back.volume == d.volume, name
        assert np.all(np.isfinite(query_mass(back).inertia)), name


def test_frames_scale_by_one_over_scale():
    """T = [[R / L, -R c / L], [0, 1]]: a frame whose scale is not 1 / scale is refused (a T of 1e140
    with a scale of 1e10 would give an infinite inertia), within SIMILARITY_TOL either way."""
    w = _wire()
    bare = {k: v for k, v in w.items() if k != "inertia"}
    for factor, ok in ((1e140, False), (1e-140, False), (10.0, False),
                       (np.sqrt(1 + 2 * SIMILARITY_TOL), False), (np.sqrt(1 - 2 * SIMILARITY_TOL), False),
                       (np.sqrt(1 + SIMILARITY_TOL / 2), True), (np.sqrt(1 - SIMILARITY_TOL / 2), True)):
        for base in (w, bare):
            changed = {**base, "frames": [{**fr, "T": _times(fr["T"], factor)} for fr in base["frames"]]}
            if ok:
                assert np.all(np.isfinite(query_mass(descriptor_from_wire(changed)).inertia))
            else:
                with pytest.raises(DescriptorError, match=r"frames\[0\]\.T must scale by 1 / scale"):
                    descriptor_from_wire(changed)


def test_frame_origins_within_the_range():
    """|T[i, 3]| scale <= FRAME_ORIGIN_MAX (sqrt(3) COORD_MAX with the tolerance): the query frame's origin
    is a point whose offset from the centre is within the coordinate range."""
    w = _wire()
    scale = w["scale"]
    for row in range(3):
        for x, ok in ((FRAME_ORIGIN_MAX * 0.999, True), (-FRAME_ORIGIN_MAX * 0.999, True),
                      (FRAME_ORIGIN_MAX * 1.001, False), (-FRAME_ORIGIN_MAX * 1.001, False), (1e300, False)):
            t = decode_array(w["frames"][0]["T"], "T", "<f8", (4, 4)).copy()
            t[row, 3] = x / scale
            changed = {**w, "frames": [{**w["frames"][0], "T": encode_array(t, binary=False)}]}
            if ok:
                back = descriptor_from_wire(changed)
                assert np.all(np.isfinite(back.frames[0].T_inv))
            else:
                with pytest.raises(DescriptorError, match=r"frames\[0\]\.T moves the origin beyond"):
                    descriptor_from_wire(changed)
