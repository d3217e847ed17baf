"""The affine adaptation (shapedb.adapt) on entries built by the builder's own pipeline.

References: the query's own solid (its exact volume, its surface for IoU) and a
direct quadratic-element solve on the query's own tetrahedra.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from builder.pipeline import run_task
from builder.shapes import Task, make_shape
from shapedb.adapt import MAX_LOG_STRETCH, entry_genus, stretch_physics, stretch_primitive, stretch_primitives
from shapedb.geometry import describe, prepare_solid
from shapedb.payload import decode_physics
from tests.conftest import rotation_from_quaternion

FREQ_REL_TOL = 0.015
"""Measured: the first six within 0.25 % except the cylinder's sixth, 1.2 % (a near-degenerate pair of the
entry that the stretch splits; the sensitivities are first order). Median asserted at FREQ_MEDIAN_TOL."""
FREQ_MEDIAN_TOL = 0.005
IOU_MIN = 0.99

# (family, entry params, query params): the query lies between grid points of the family.
CASES = [
    ("box", {"b": 0.5, "c": 0.25}, {"b": 0.55, "c": 0.23}),
    ("ellipsoid", {"b": 0.6, "c": 0.35}, {"b": 0.64, "c": 0.33}),
    ("cylinder", {"b": 0.7, "h": 1.5}, {"b": 0.75, "h": 1.4}),
]


def _task(family, params, i=0):
    v, f = make_shape(family, params)
    return Task(i, family, dict(params), f"{family}-{i}", v, f)


@pytest.fixture(scope="module", params=CASES, ids=[c[0] for c in CASES])
def case(request):
    family, entry_params, query_params = request.param
    res = run_task(_task(family, entry_params))
    assert res.ok, res.reason
    ph = decode_physics(res.records[2])
    qv, qf = make_shape(family, query_params)
    R = rotation_from_quaternion([0.3, -0.5, 0.2, 0.8])
    qv = (qv @ R.T) * 0.37 + np.array([0.4, -1.0, 2.5])
    desc = describe(qv, qf, kind="improved_voxel")
    return ph, qv, np.asarray(qf), desc


def _inside(points, vertices, faces):
    """Generalized winding number > 1/2: inside a closed, outward triangle mesh ((n,) bool)."""
    tri = vertices[faces]
    out = np.zeros(len(points))
    for chunk in range(0, len(points), 2000):
        p = points[chunk:chunk + 2000, None, None, :]
        a, b, c = (tri[None, :, k, :] - p[:, :, 0, :] for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        num = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ijk,ijk->ij", a, b) * lc + np.einsum("ijk,ijk->ij", b, c) * la
               + np.einsum("ijk,ijk->ij", c, a) * lb)
        out[chunk:chunk + 2000] = np.sum(np.arctan2(num, den), axis=1) / (2.0 * math.pi)
    return out > 0.5


def _iou(v1, f1, v2, f2, n=6000, seed=0):
    lo = np.minimum(v1.min(axis=0), v2.min(axis=0))
    hi = np.maximum(v1.max(axis=0), v2.max(axis=0))
    pts = lo + (hi - lo) * np.random.default_rng(seed).random((n, 3))
    a, b = _inside(pts, v1, f1), _inside(pts, v2, f2)
    return float(np.sum(a & b) / np.sum(a | b))


def test_affine_answer_is_the_query_solid(case):
    ph, qv, qf, desc = case
    T = desc.frames[0].T
    similarity = ph.in_query_frame(T, adapt="similarity")
    affine = ph.in_query_frame(T, moments=desc.moments)
    assert affine.adaptation.applied and not affine.adaptation.too_large
    assert 0.0 < np.max(np.abs(np.log(affine.adaptation.stretch))) < MAX_LOG_STRETCH
    iou_affine = _iou(affine.surface_vertices, affine.surface_faces, qv, qf)
    iou_similarity = _iou(similarity.surface_vertices, similarity.surface_faces, qv, qf)
    assert iou_affine >= IOU_MIN, (iou_affine, iou_similarity)
    assert iou_affine > iou_similarity
    # The volume is the query's, and the (stretched) entry's inertia is the query's to the
    # tet envelope's accuracy.
    direct = prepare_solid(qv, qf).mass
    assert affine.volume == pytest.approx(direct.volume, rel=1e-9)
    rho = ph.material["density"]
    scale = np.abs(direct.inertia).max() * rho
    assert np.max(np.abs(affine.inertia - rho * direct.inertia)) < 0.02 * scale
    assert np.max(np.abs(affine.inertia - rho * direct.inertia)) < np.max(
        np.abs(similarity.inertia - rho * direct.inertia))


def test_affine_frequencies_match_a_direct_solve_on_the_query(case):
    """The adapted frequencies equal the builder's own solve of the query (P2, same meshing rules).

    This isolates the adaptation: both sides carry the same discretization.
    The judgement against a finer, converged reference is the evaluation's
    (bench/evaluate.py); the builder's own accuracy is tests/builder/test_modal.py's.
    """
    ph, qv, qf, desc = case
    own = run_task(Task(1, "query", {}, "query", qv, qf))
    assert own.ok, own.reason
    direct = decode_physics(own.records[2]).frequencies_hz[:6] / desc.scale
    T = desc.frames[0].T
    affine = ph.in_query_frame(T, moments=desc.moments).frequencies_hz[:6]
    similarity = ph.in_query_frame(T, adapt="similarity").frequencies_hz[:6]
    err_affine = np.abs(affine / direct - 1.0)
    err_similarity = np.abs(similarity / direct - 1.0)
    assert np.all(err_affine < FREQ_REL_TOL), (err_affine, err_similarity)
    assert np.median(err_affine) < FREQ_MEDIAN_TOL, (err_affine, err_similarity)
    assert np.median(err_affine) < np.median(err_similarity)


def test_identity_stretch_changes_nothing_bit_for_bit(case):
    ph, _, _, desc = case
    T = desc.frames[0].T
    own = np.diag(ph.surface_inertia)  # the entry's own moments: the residual stretch is exactly 1
    a = ph.in_query_frame(T, moments=own)
    b = ph.in_query_frame(T, adapt="similarity")
    assert not a.adaptation.applied and np.all(a.adaptation.residual_stretch == 1.0)
    for name in ("surface_vertices", "tet_vertices", "center", "inertia", "frequencies_hz", "eigenvalues",
                 "mode_shapes"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for (va, _), (vb, _) in zip(a.pieces, b.pieces):
        assert np.array_equal(va, vb)


def test_stretched_modes_stay_mass_orthonormal(case):
    ph = case[0]
    a = np.array([1.1, 1.0, 1.0 / 1.1])
    out = stretch_physics(ph, a)
    # The mixing is orthogonal, so the stretched shapes are the same orthonormal set rotated:
    # their Gram matrix in any inner product is that of the stored shapes, rotated.
    old = ph.mode_shapes.astype(np.float64).reshape(len(ph.eigenvalues), -1)
    new = out.mode_shapes.astype(np.float64).reshape(len(ph.eigenvalues), -1)
    mixing, *_ = np.linalg.lstsq(old.T, new.T, rcond=None)
    np.testing.assert_allclose(mixing.T @ mixing, np.eye(len(ph.eigenvalues)), atol=1e-5)
    assert np.all(np.diff(out.eigenvalues) >= 0.0)
    # A volume-keeping stretch keeps every mode orthogonal to the translations (their sum over
    # the stored vertices is the same linear combination as before).
    np.testing.assert_allclose(new.reshape(len(ph.eigenvalues), -1, 3).sum(axis=1),
                               mixing.T @ old.reshape(len(ph.eigenvalues), -1, 3).sum(axis=1), atol=1e-6)


def test_large_stretch_is_flagged_and_not_applied(case):
    ph, _, _, desc = case
    own = np.diag(ph.surface_inertia).copy()
    own[0] *= 3.0  # far off the entry's shape
    out = ph.in_query_frame(desc.frames[0].T, moments=own)
    assert out.adaptation.too_large and not out.adaptation.applied
    assert np.array_equal(out.frequencies_hz, ph.in_query_frame(desc.frames[0].T, adapt="similarity").frequencies_hz)


def test_stretch_refuses_volume_change_and_bad_factors(case):
    ph = case[0]
    for bad in ([1.1, 1.0, 1.0], [0.0, 1.0, 1.0], [np.nan, 1.0, 1.0], [1.0, 1.0]):
        with pytest.raises(ValueError):
            stretch_physics(ph, bad)
    with pytest.raises(ValueError, match="adapt"):
        ph.in_query_frame(np.eye(4), adapt="conformal")


@pytest.mark.parametrize("a", [(1.2, 1.0, 1 / 1.2), (0.8, 1.3, 1 / (0.8 * 1.3))])
def test_stretched_primitives_bound_the_stretched_ones(a):
    a = np.asarray(a)
    rng = np.random.default_rng(3)
    rot = rotation_from_quaternion([0.1, 0.2, 0.3, 0.9])
    prims = [{"type": "sphere", "center": np.array([0.1, 0.2, 0.0]), "radius": 0.5},
             {"type": "box", "center": np.zeros(3), "rotation": rot, "half_extents": np.array([0.5, 0.3, 0.2])},
             {"type": "box", "center": np.zeros(3), "rotation": np.eye(3), "half_extents": np.array([0.5, 0.3, 0.2])},
             {"type": "capsule", "center": np.zeros(3), "rotation": rot, "radius": 0.2, "half_height": 0.4}]
    for prim in prims:
        # Points of the primitive, stretched, must lie in the refitted primitive.
        u = rng.normal(size=(4000, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        u *= rng.random((4000, 1)) ** (1 / 3)
        if prim["type"] == "sphere":
            pts = prim["center"] + prim["radius"] * u
        elif prim["type"] == "box":
            pts = prim["center"] + (rng.uniform(-1, 1, (4000, 3)) * prim["half_extents"]) @ prim["rotation"].T
        else:
            local = prim["radius"] * u
            local[:, 2] += rng.uniform(-prim["half_height"], prim["half_height"], 4000)
            pts = prim["center"] + local @ prim["rotation"].T
        q = stretch_primitive(prim, a)
        local = (pts * a - q["center"]) @ (q.get("rotation", np.eye(3)))
        if q["type"] == "sphere":
            ok = np.linalg.norm(local, axis=1) <= q["radius"] * (1 + 1e-12)
        elif q["type"] == "box":
            ok = np.all(np.abs(local) <= q["half_extents"] * (1 + 1e-12), axis=1)
        else:
            z = np.clip(local[:, 2], -q["half_height"], q["half_height"])
            ok = np.linalg.norm(local - np.c_[np.zeros((len(z), 2)), z], axis=1) <= q["radius"] * (1 + 1e-12)
        assert np.all(ok), prim["type"]
    # An axis-aligned box stays exactly the stretched box.
    q = stretch_primitive(prims[2], a)
    np.testing.assert_allclose(q["half_extents"], prims[2]["half_extents"] * a, rtol=1e-12)


def test_primitives_stretched_together_equal_one_by_one():
    """The stacked refit keeps the order of a mixed list and gives each primitive what it gets alone;
    a box keeps its axes (the polar rotation of A R is R)."""
    rng = np.random.default_rng(5)
    a = np.array([1.2, 0.9, 1.0 / (1.2 * 0.9)])
    prims = []
    for i in range(12):
        rot = rotation_from_quaternion(rng.normal(size=4))
        kind = ("box", "capsule", "sphere")[i % 3]
        p = {"type": kind, "center": rng.normal(size=3), "id": i}
        if kind == "box":
            p.update(rotation=rot, half_extents=rng.uniform(0.1, 0.5, 3))
        elif kind == "capsule":
            p.update(rotation=rot, radius=0.2, half_height=0.3)
        else:
            p.update(radius=0.4)
        prims.append(p)
    together = stretch_primitives(prims, a)
    assert [q["id"] for q in together] == list(range(12))
    for p, q in zip(prims, together):
        alone = stretch_primitive(p, a)
        assert set(alone) == set(q)
        for key in alone:
            np.testing.assert_array_equal(np.asarray(alone[key]), np.asarray(q[key]))
        if p["type"] == "box":
            np.testing.assert_array_equal(q["rotation"], p["rotation"])
        if p["type"] == "capsule":
            np.testing.assert_allclose(q["rotation"].T @ q["rotation"], np.eye(3), atol=1e-14)
            assert np.linalg.det(q["rotation"]) > 0
    assert stretch_primitives([], a) == []
    with pytest.raises(ValueError, match="unknown primitive type"):
        stretch_primitives([{"type": "cone", "center": np.zeros(3)}], a)


def test_a_far_match_is_not_stretched(case):
    """Beyond MAX_DISTANCE the entry is not the query's shape stretched: the similarity answers."""
    ph, _, _, desc = case
    T = desc.frames[0].T
    near = ph.in_query_frame(T, moments=desc.moments, kind="improved_voxel", distance=0.05)
    far = ph.in_query_frame(T, moments=desc.moments, kind="improved_voxel", distance=0.5)
    moment = ph.in_query_frame(T, moments=desc.moments, kind="moment", distance=0.5)  # no distance scale
    assert near.adaptation.applied and not near.adaptation.too_far
    assert far.adaptation.too_far and not far.adaptation.applied
    assert moment.adaptation.applied
    assert np.array_equal(far.frequencies_hz, ph.in_query_frame(T, adapt="similarity").frequencies_hz)


def test_an_entry_of_another_genus_is_not_stretched(case):
    """A stretch keeps the topology: with the query's genus known and different from the entry's
    (the genus of its stored surface), the similarity answers and the adaptation says why; the same
    genus, or an unknown one, is stretched as before."""
    ph, _, _, desc = case
    T = desc.frames[0].T
    assert desc.genus == 0 and entry_genus(ph) == 0
    kw = dict(moments=desc.moments, kind="improved_voxel", distance=0.05)
    same = ph.in_query_frame(T, genus=desc.genus, **kw)
    unknown = ph.in_query_frame(T, **kw)
    other = ph.in_query_frame(T, genus=1, **kw)
    assert same.adaptation.applied and not same.adaptation.topology_mismatch
    assert np.array_equal(same.frequencies_hz, unknown.frequencies_hz)
    assert other.adaptation.topology_mismatch and not other.adaptation.applied
    assert other.adaptation.as_dict()["topology_mismatch"] is True
    assert np.array_equal(other.frequencies_hz, ph.in_query_frame(T, adapt="similarity").frequencies_hz)


def test_entry_genus_counts_the_holes_of_the_stored_surface():
    """entry_genus against the surface's own Euler characteristic: a torus entry has genus 1."""
    res = run_task(_task("torus", {"r": 0.5, "b": 1.0}))
    assert res.ok, res.reason
    torus = decode_physics(res.records[2])
    assert entry_genus(torus) == 1
    broken = replace(torus, surface_faces=torus.surface_faces[1:])  # no longer closed
    assert entry_genus(broken) is None


def test_moments_no_solid_has_are_not_stretched(case):
    """A descriptor may carry l3 > l1 + l2 or a zero moment (the wire checks order and sign only):
    the answer is the similarity, not an error."""
    ph, _, _, desc = case
    T = desc.frames[0].T
    for moments in ([0.0, 0.1, 0.2], [0.01, 0.02, 0.5]):
        out = ph.in_query_frame(T, moments=moments)
        assert not out.adaptation.applied
        assert np.array_equal(out.frequencies_hz, ph.in_query_frame(T, adapt="similarity").frequencies_hz)
    assert out.sensitivities is None  # they describe the entry along its normalized axes, not the query's


def test_corrupt_sensitivities_are_a_wire_error(case):
    import msgpack

    from shapedb.errors import WireError
    from shapedb.payload import encode_physics

    ph = case[0]
    tree = msgpack.unpackb(msgpack.packb(encode_physics(ph)))
    tree["modes"]["sensitivities"] = {"dtype": "<f8", "shape": [3, 2, 2], "data": bytes(8 * 12)}
    with pytest.raises(WireError, match="sensitivities"):
        decode_physics(tree)


def test_the_databases_genus_stands_for_the_surfaces(case):
    """``db_genus`` (the index's genus of the entry) is used in place of the stored surface's: the
    surface's own value gives the same answer, another value declines, an unknown (-1) one is computed."""
    ph, _, _, desc = case
    T = desc.frames[0].T
    kw = dict(moments=desc.moments, kind="improved_voxel", distance=0.05, genus=desc.genus)
    computed = ph.in_query_frame(T, **kw)
    given = ph.in_query_frame(T, db_genus=entry_genus(ph), **kw)
    assert computed.adaptation.applied and given.adaptation.applied
    assert np.array_equal(given.frequencies_hz, computed.frequencies_hz)
    assert np.array_equal(given.mode_shapes, computed.mode_shapes)
    other = ph.in_query_frame(T, db_genus=desc.genus + 1, **kw)
    assert other.adaptation.topology_mismatch and not other.adaptation.applied
    assert ph.in_query_frame(T, db_genus=-1, **kw).adaptation.applied
