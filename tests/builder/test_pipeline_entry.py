"""builder.pipeline.run_task on single shapes: records per docs/database.md."""

import hashlib

import msgpack
import numpy as np
import pytest

from builder.pipeline import VARIANTS, BuildOptions, run_task
from builder.shapes import Task, make_shape, shape_name
from shapedb.payload import decode_physics
from shapedb.wire import decode_array


def _task(family, params, i=0):
    v, f = make_shape(family, params)
    return Task(i, family, params, shape_name(family, params), v, f)


@pytest.fixture(scope="module", params=[("box", {"b": 0.5, "c": 0.2}), ("torus", {"r": 0.3, "b": 0.7}),
                                        ("ellipsoid", {"b": 1.0, "c": 1.0})], ids=["box", "torus", "ball"])
def result(request):
    return run_task(_task(*request.param, i=7), BuildOptions(n_modes=8))


def test_records_decode(result):
    assert result.ok, result.reason
    meta_raw, desc_raw, payload_raw = result.records
    ph = decode_physics(payload_raw)
    assert ph.entry_id == 7
    meta = msgpack.unpackb(meta_raw, raw=False)
    assert meta["payload_sha256"] == hashlib.sha256(payload_raw).hexdigest()
    assert meta["payload_bytes"] == len(payload_raw)
    assert meta["counts"]["tets"] == len(ph.tets) and meta["counts"]["pieces"] == len(ph.pieces)
    assert ph.mode_shapes.shape == (8, len(ph.tet_vertices), 3) and ph.mode_shapes.dtype == np.float32
    assert np.all(np.diff(ph.frequencies_hz) >= 0) and ph.frequencies_hz[0] > 0
    assert len(ph.primitives) == len(ph.pieces) >= 1
    assert set(result.timings) >= {"prepare", "normalize", "tetrahedralize", "describe", "modal", "collision"}


def test_normalized_tet_mass(result):
    ph = decode_physics(result.records[2])
    assert abs(ph.volume - 1.0) < 0.03
    assert np.linalg.norm(ph.center) < 5e-3
    inertia = ph.inertia
    off = inertia - np.diag(np.diag(inertia))
    assert np.abs(off).max() < 5e-3 * np.abs(inertia).max()
    assert np.all(np.diff(np.diag(inertia)) >= -5e-3 * inertia.max())


def test_descriptors_canonical_frame(result):
    desc = msgpack.unpackb(result.records[1], raw=False)
    assert set(desc) == set(VARIANTS)
    for variant, rec in desc.items():
        T = decode_array(rec["T"], dtype="<f8", shape=(4, 4))
        R = T[:3, :3]
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) > 0
        assert np.allclose(T, np.eye(4), atol=1e-9)
        if variant.startswith("voxel") or variant.startswith("improved"):
            bits = decode_array(rec["bits"], dtype="|u1")
            assert bits.shape == (125,) and np.unpackbits(bits).sum() > 0
        if variant.startswith("improved"):
            cents = decode_array(rec["centroids"], dtype="<f8")
            assert cents.shape == (int(np.unpackbits(bits).sum()), 3)


def test_open_mesh_fails_at_prepare():
    v, f = make_shape("box", {"b": 1.0, "c": 1.0})
    task = Task(3, "user", {}, "open", v, f[:-2])
    r = run_task(task)
    assert not r.ok and r.stage == "prepare" and "closed" in r.reason
    rec = msgpack.unpackb(r.failure, raw=False)
    assert rec["task"] == 3 and rec["stage"] == "prepare" and rec["reason"] == r.reason
