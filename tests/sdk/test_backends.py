"""The two backends of ``describe`` (compiled C, numpy) give the same descriptor and the same errors.

References: the shared vectors (``tests/vectors``, which the C client's own
tests reproduce too) and each backend against the other on random meshes.
Without the compiled extension the C half is skipped, unless
SHAPEDB_REQUIRE_C=1 (``make test``), which makes its absence a failure.
"""

import concurrent.futures
import glob
import os

import msgpack
import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import shapedb
from shapedb.errors import (
    DegenerateMeshError,
    DescriptorError,
    EmptyMeshError,
    FaceIndexError,
    MeshError,
    MeshShapeError,
    NonFiniteError,
    NotWatertightError,
)
from shapedb.geometry import describe, native
from shapedb.wire import decode_array, descriptor_from_wire
from tests.conftest import reference_shapes, rotation_from_quaternion

HERE = os.path.join(os.path.dirname(__file__), "..", "vectors")
VECTORS = sorted(f for f in glob.glob(os.path.join(HERE, "*.msgpack")) if not f.endswith("pairs.msgpack"))

if not native.compiled() and os.environ.get("SHAPEDB_REQUIRE_C") == "1":
    raise ImportError("SHAPEDB_REQUIRE_C=1 but shapedb._cdescribe is not installed (pip install clients/python)")
needs_c = pytest.mark.skipif(not native.compiled(), reason="shapedb was installed without its compiled describe")
BACKENDS = [pytest.param("c", marks=needs_c), "numpy"]


def assert_same(a, b, what=""):
    """The vectors' expectations: identical bits, frame counts, flags, genus; the rest within 1e-9."""
    assert (a.kind, a.grid, a.occupancy) == (b.kind, b.grid, b.occupancy), what
    assert len(a.frames) == len(b.frames), what
    assert a.flags == b.flags, what
    assert a.genus == b.genus, what
    assert a.volume == pytest.approx(b.volume, rel=1e-9), what
    assert a.scale == pytest.approx(b.scale, rel=1e-9), what
    assert np.max(np.abs(a.center - b.center)) <= 1e-9 * b.scale, what
    assert np.max(np.abs(a.moments - b.moments)) <= 1e-9, what
    assert np.max(np.abs(a.inertia - b.inertia)) <= 1e-9 * np.max(np.abs(b.inertia)), what
    for i, (fa, fb) in enumerate(zip(a.frames, b.frames)):
        assert fa.T.shape == fb.T.shape == (4, 4) and fa.T.dtype == fb.T.dtype == np.float64, (what, i)
        assert np.max(np.abs(fa.T - fb.T)) <= 1e-9, (what, i)
        assert (fa.bits is None) == (fb.bits is None), (what, i)
        if fb.bits is not None:
            assert fa.bits.dtype == fb.bits.dtype == np.uint8, (what, i)
            assert np.array_equal(fa.bits, fb.bits), (what, i)
        assert (fa.centroids is None) == (fb.centroids is None), (what, i)
        if fb.centroids is not None:
            assert fa.centroids.shape == fb.centroids.shape, (what, i)
            assert fa.centroids.shape[0] == fa.count, (what, i)
            assert np.max(np.abs(fa.centroids - fb.centroids), initial=0.0) <= 1e-9, (what, i)


def _load(path):
    with open(path, "rb") as fh:
        return msgpack.unpackb(fh.read())


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("path", VECTORS, ids=[os.path.basename(f) for f in VECTORS])
def test_vectors(path, backend):
    vec = _load(path)
    v, f = decode_array(vec["vertices"]), decode_array(vec["faces"])
    for key, wire in vec["descriptors"].items():
        kind, occ = key.split("/")
        expected = descriptor_from_wire(wire)
        got = describe(v, f, kind=kind, occupancy=occ, grid=expected.grid, backend=backend)
        assert got.volume == pytest.approx(vec["volume"], rel=1e-9), key
        assert got.genus == vec["genus"], key
        assert_same(got, expected, key)


def _posed(v, rng):
    R = rotation_from_quaternion(rng.normal(size=4))
    return (np.asarray(v, float) @ R.T) * np.exp(rng.uniform(np.log(0.1), np.log(10.0))) + rng.uniform(-5, 5, 3)


def _bumpy(v, f, rng, amount):
    """The mesh with each vertex moved radially (a closed, oriented, non-convex surface)."""
    v = np.asarray(v, float)
    c = v.mean(axis=0)
    return c + (v - c) * rng.uniform(1.0 - amount, 1.0 + amount, (len(v), 1)), np.asarray(f, np.int64)


def _random_mesh(rng, family):
    if family == "hull":
        pts = rng.normal(size=(int(rng.integers(8, 60)), 3)) * rng.uniform(0.3, 2.0, 3)
        m = trimesh.convex.convex_hull(pts)
        return np.asarray(m.vertices), np.asarray(m.faces)
    if family == "bumpy_sphere":
        m = trimesh.creation.icosphere(int(rng.integers(1, 3)))
        return _bumpy(m.vertices * rng.uniform(0.5, 2.0, 3), m.faces, rng, 0.3)
    if family == "bumpy_torus":
        m = trimesh.creation.torus(1.0, float(rng.uniform(0.2, 0.5)), major_sections=24, minor_sections=12)
        return _bumpy(m.vertices, m.faces, rng, 0.1)
    # boxes, some with equal sides: degenerate planes and every frame rule of a symmetric solid
    dims = rng.choice([1.0, 1.0, 2.0, float(rng.uniform(0.5, 3.0))], size=3)
    m = trimesh.creation.box(dims)
    return np.asarray(m.vertices), np.asarray(m.faces)


@needs_c
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), family=st.sampled_from(["hull", "bumpy_sphere", "bumpy_torus", "box"]),
       kind=st.sampled_from(["moment", "voxel", "improved_voxel"]), occupancy=st.sampled_from(["surface", "nodes"]),
       grid=st.sampled_from([4, 7, 10, 16]), inverted=st.booleans())
def test_backends_agree_on_random_meshes(seed, family, kind, occupancy, grid, inverted):
    rng = np.random.default_rng(seed)
    v, f = _random_mesh(rng, family)
    v = _posed(v, rng)
    if inverted:
        f = f[:, ::-1]
    a = describe(v, f, kind=kind, grid=grid, occupancy=occupancy, backend="c")
    b = describe(v, f, kind=kind, grid=grid, occupancy=occupancy, backend="numpy")
    assert_same(a, b, (family, kind, occupancy, grid))


@needs_c
@pytest.mark.parametrize("name", sorted(reference_shapes()))
def test_backends_agree_on_reference_shapes(name):
    v, f = reference_shapes()[name]
    rng = np.random.default_rng(3)
    v = _posed(v, rng)
    # duplicated vertices (an STL soup) and a repeated vertex in a face are cleaned alike
    soup_v = v[f].reshape(-1, 3)
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    for vv, ff in ((v, f), (soup_v, soup_f)):
        assert_same(describe(vv, ff, backend="c"), describe(vv, ff, backend="numpy"), name)


BOX = trimesh.creation.box((1.0, 2.0, 3.0))
V, F = np.asarray(BOX.vertices), np.asarray(BOX.faces)


def _with(a, index, value):
    a = np.array(a, dtype=float if np.asarray(a).dtype.kind == "f" else np.int64)
    a[index] = value
    return a


BAD = {
    "empty": (np.zeros((0, 3)), np.zeros((0, 3), dtype=int), {}, EmptyMeshError),
    "nan": (_with(V, (3, 1), np.nan), F, {}, NonFiniteError),
    "inf": (_with(V, (0, 0), -np.inf), F, {}, NonFiniteError),
    "index_high": (V, _with(F, (5, 2), 8), {}, FaceIndexError),
    "index_negative": (V, _with(F, (0, 0), -1), {}, FaceIndexError),
    "vertices_2d": (np.zeros((8, 2)), F, {}, MeshShapeError),
    "faces_2_columns": (V, F[:, :2], {}, MeshShapeError),
    "faces_fractional": (V, F + 0.5, {}, MeshShapeError),
    "vertices_strings": ([["a", "b", "c"]], F, {}, MeshShapeError),
    "faces_strings": (V, np.array([["a", "b", "c"]]), {}, MeshShapeError),
    "three_faces": (V, F[:3], {}, DegenerateMeshError),
    "repeated_vertex_faces": (V, np.repeat(F[:, :1], 3, axis=1), {}, DegenerateMeshError),
    "flat": (V * [1.0, 1.0, 0.0], F, {}, DegenerateMeshError),
    "flat_pillow": (np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]),  # closed, volume 0
                    np.array([[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]]), {}, DegenerateMeshError),
    "open_reject": (V, F[:-1], {"open_mesh": "reject"}, NotWatertightError),
    "huge": (V * 1e300, F, {}, MeshError),  # beyond the coordinate bound, or no finite volume
    "tiny": (V * 1e-300, F, {}, DegenerateMeshError),
    "bad_kind": (V, F, {"kind": "voxels"}, DescriptorError),
    "bad_occupancy": (V, F, {"occupancy": "volume"}, DescriptorError),
    "bad_grid": (V, F, {"grid": 3}, DescriptorError),
    "bool_grid": (V, F, {"grid": True}, DescriptorError),
    "bad_policy": (V, F, {"open_mesh": "fill"}, ValueError),
}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", sorted(BAD))
def test_same_typed_error(name, backend):
    v, f, opts, cls = BAD[name]
    with pytest.raises(cls):
        describe(v, f, backend=backend, **opts)


@needs_c
@pytest.mark.parametrize("name", sorted(BAD))
def test_same_error_class_and_message(name):
    v, f, opts, _ = BAD[name]
    got = []
    for backend in ("c", "numpy"):
        with pytest.raises(Exception) as exc:
            describe(v, f, backend=backend, **opts)
        got.append(exc.value)
    assert type(got[0]) is type(got[1])
    # the volume printed by the degenerate ones differs in its last digits (or the sign of a NaN)
    if name not in ("huge", "flat", "flat_pillow", "tiny"):
        assert str(got[0]) == str(got[1])


@needs_c
def test_open_mesh_hull_policy_agrees():
    # The C path hands an open mesh to numpy's convex hull: same descriptor, flagged.
    a, b = (describe(V, F[:-2], backend=bk) for bk in ("c", "numpy"))
    assert a.flags["hull_fallback"] and not a.flags["closed"]
    assert_same(a, b)


@needs_c
def test_c_limit_hands_over_to_numpy(monkeypatch):
    def declined(*args):
        raise native._cdescribe.Error(10, "limit_exceeded", "the surface needs more than 16777216 samples")

    monkeypatch.setattr(native._cdescribe, "describe", declined)
    assert_same(describe(V, F, backend="c"), describe(V, F, backend="numpy"))


@needs_c
def test_input_forms_agree():
    # lists, float32 vertices, int32 and uint16 faces, Fortran order, non-contiguous views
    variants = [(V.tolist(), F.tolist()), (V.astype(np.float32), F.astype(np.int32)),
                (np.asfortranarray(V), F.astype(np.uint16)), (np.hstack([V, V])[:, ::2], np.asfortranarray(F))]
    ref = describe(V, F, backend="numpy")
    for v, f in variants:
        assert_same(describe(v, f, backend="c"), describe(v, f, backend="numpy"))
    assert_same(describe(*variants[0], backend="c"), ref)


@needs_c
def test_arrays_are_owned_and_writable():
    d = describe(V, F, backend="c")
    for arr in (d.center, d.moments, d.inertia, d.frames[0].T, d.frames[0].bits, d.frames[0].centroids):
        assert arr.flags.writeable
    d.frames[0].T[0, 0] = 5.0  # one descriptor's arrays are its own
    assert describe(V, F, backend="c").frames[0].T[0, 0] != 5.0


@needs_c
def test_threads_share_nothing():
    meshes = [reference_shapes()[k] for k in ("box", "torus", "l_shape", "fragment")] * 3
    serial = [describe(v, f, backend="numpy") for v, f in meshes]
    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        parallel = list(pool.map(lambda m: describe(*m, backend="c"), meshes))
    for a, b in zip(parallel, serial):
        assert_same(a, b)


def test_backend_selection(monkeypatch):
    monkeypatch.delenv(native.ENV_VAR, raising=False)
    default = "c" if native.compiled() else "numpy"
    assert shapedb.describe_backend == default
    monkeypatch.setenv(native.ENV_VAR, "numpy")
    assert shapedb.describe_backend == "numpy"
    monkeypatch.setenv(native.ENV_VAR, "fortran")
    with pytest.raises(ValueError, match="SHAPEDB_DESCRIBE"):
        describe(V, F)
    monkeypatch.delenv(native.ENV_VAR)
    try:
        assert shapedb.set_describe_backend("numpy") is None
        assert shapedb.describe_backend == "numpy"
        monkeypatch.setenv(native.ENV_VAR, default)  # the function wins over the environment
        assert shapedb.describe_backend == "numpy"
        assert shapedb.set_describe_backend(None) == "numpy"
        assert shapedb.describe_backend == default
    finally:
        shapedb.set_describe_backend(None)
    with pytest.raises(ValueError, match="one of"):
        shapedb.set_describe_backend("gpu")
    with pytest.raises(ValueError, match="backend"):
        describe(V, F, backend="gpu")


def test_forcing_c_without_the_extension(monkeypatch):
    monkeypatch.setattr(native, "_cdescribe", None)
    monkeypatch.delenv(native.ENV_VAR, raising=False)
    assert shapedb.describe_backend == "numpy"
    assert describe(V, F).kind == "improved_voxel"  # the numpy path, silently
    with pytest.raises(ImportError, match="not installed"):
        describe(V, F, backend="c")
    with pytest.raises(ImportError, match="not installed"):
        shapedb.set_describe_backend("c")
    monkeypatch.setenv(native.ENV_VAR, "c")
    with pytest.raises(ImportError, match="not installed"):
        describe(V, F)


@needs_c
@pytest.mark.parametrize("mesh", ["valid", "degenerate"])
def test_extension_does_not_leak(mesh):
    import tracemalloc

    v = np.ascontiguousarray(V if mesh == "valid" else V * [1.0, 1.0, 0.0])
    f = np.ascontiguousarray(F, dtype=np.int64)

    def run(n):
        for _ in range(n):
            try:
                native._cdescribe.describe(v, f, "improved_voxel", 10, "surface")
            except native._cdescribe.Error:
                pass

    run(50)
    tracemalloc.start()
    try:
        run(10)
        before = tracemalloc.get_traced_memory()[0]
        run(2000)
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert grown < 20_000, f"{grown} bytes kept after 2000 calls"
