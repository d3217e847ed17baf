"""Tests of builder.collision: convex pieces and primitive compounds."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from builder.collision import (
    CollisionShape,
    collision_shape,
    convex_hull,
    fit_primitive,
    mesh_volume,
    primitive_volume,
)

TORUS_MAJOR, TORUS_MINOR = 1.0, 0.3
N_SAMPLES = 200_000
# The faceted torus (trimesh, 32 x 32 sections) lies within ~0.5 % of the minor
# radius inside the analytic one; points of a slightly thinner analytic torus are
# therefore inside the mesh.
INNER_MINOR = 0.97 * TORUS_MINOR
MIN_COVERAGE = 0.97  # fraction of (inner) torus points inside some convex piece
MAX_UNION_EXCESS = 0.15  # union of pieces may exceed the torus volume by at most 15 %
CONTAINMENT_TOL = 1e-9


def _transform(rotation: np.ndarray, translation) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


ROTATION = Rotation.from_euler("xyz", [0.3, 0.5, 0.7]).as_matrix()


@pytest.fixture(scope="module")
def torus() -> tuple[trimesh.Trimesh, CollisionShape]:
    mesh = trimesh.creation.torus(major_radius=TORUS_MAJOR, minor_radius=TORUS_MINOR)
    return mesh, collision_shape(mesh.vertices, mesh.faces)


def _inside_piece(points: np.ndarray, piece_vertices: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull

    eq = ConvexHull(piece_vertices).equations
    return np.all(points @ eq[:, :3].T + eq[:, 3] <= 1e-12, axis=1)


def _inside_primitive(points: np.ndarray, prim: dict) -> np.ndarray:
    c = prim["center"]
    if prim["type"] == "sphere":
        return np.linalg.norm(points - c, axis=1) <= prim["radius"] + CONTAINMENT_TOL
    local = (points - c) @ prim["rotation"]
    if prim["type"] == "box":
        return np.all(np.abs(local) <= prim["half_extents"] + CONTAINMENT_TOL, axis=1)
    z = np.clip(local[:, 2], -prim["half_height"], prim["half_height"])
    dist = np.linalg.norm(local - np.column_stack([0 * z, 0 * z, z]), axis=1)
    return dist <= prim["radius"] + CONTAINMENT_TOL


def test_box_is_its_own_hull():
    box = trimesh.creation.box(extents=[2.0, 1.0, 0.5])
    box.apply_transform(_transform(ROTATION, [1.0, 2.0, 3.0]))
    shape = collision_shape(box.vertices, box.faces)
    assert shape.method == "hull"
    assert len(shape.pieces) == 1 and len(shape.primitives) == 1
    verts, faces = shape.pieces[0]
    assert verts.dtype == np.float64 and faces.dtype == np.int64
    assert np.allclose(np.sort(verts, axis=0), np.sort(box.vertices, axis=0))
    assert mesh_volume(verts, faces) == pytest.approx(box.volume, rel=1e-12)  # outward faces


def test_box_piece_fits_a_box():
    box = trimesh.creation.box(extents=[2.0, 1.0, 0.5])
    box.apply_transform(_transform(ROTATION, [1.0, 2.0, 3.0]))
    prim = fit_primitive(*convex_hull(box.vertices)[:2])
    assert prim["type"] == "box"
    np.testing.assert_allclose(prim["center"], [1.0, 2.0, 3.0], atol=1e-9)
    np.testing.assert_allclose(np.sort(prim["half_extents"]), [0.25, 0.5, 1.0], atol=1e-9)
    rot = prim["rotation"]
    assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    # Each box axis is parallel to the box edge of the matching length.
    for axis, half in zip(rot.T, prim["half_extents"]):
        edge = ROTATION[:, int(np.argmin(np.abs(np.array([1.0, 0.5, 0.25]) - half)))]
        assert abs(abs(axis @ edge) - 1.0) < 1e-9


def test_cube_piece_fits_a_box_despite_isotropic_pca():
    cube = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    prim = fit_primitive(*convex_hull(cube.vertices)[:2])
    assert prim["type"] == "box"
    np.testing.assert_allclose(prim["half_extents"], [0.5, 0.5, 0.5], atol=1e-9)


def test_sphere_piece_fits_a_sphere():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.7)
    sphere.apply_translation([1.0, -2.0, 0.5])
    shape = collision_shape(sphere.vertices, sphere.faces)
    assert shape.method == "hull"
    (prim,) = shape.primitives
    assert prim["type"] == "sphere"
    assert prim["radius"] == pytest.approx(0.7, rel=1e-9)
    np.testing.assert_allclose(prim["center"], [1.0, -2.0, 0.5], atol=1e-9)


def test_capsule_piece_fits_a_capsule_along_local_z():
    capsule = trimesh.creation.capsule(height=2.0, radius=0.3, count=[32, 32])
    capsule.apply_transform(_transform(ROTATION, [0.0, 1.0, 0.0]))
    prim = fit_primitive(*convex_hull(capsule.vertices)[:2])
    assert prim["type"] == "capsule"
    assert prim["radius"] == pytest.approx(0.3, rel=1e-6)
    assert prim["half_height"] == pytest.approx(1.0, rel=1e-6)
    # trimesh's capsule axis is its local z; ours is rotation[:, 2].
    assert abs(abs(prim["rotation"][:, 2] @ ROTATION[:, 2]) - 1.0) < 1e-9
    np.testing.assert_allclose(prim["center"], [0.0, 1.0, 0.0], atol=1e-9)


def test_torus_is_decomposed(torus):
    mesh, shape = torus
    assert shape.method == "coacd"
    assert 2 <= len(shape.pieces) <= 16
    assert len(shape.primitives) == len(shape.pieces)
    for verts, faces in shape.pieces:
        assert verts.dtype == np.float64 and faces.dtype == np.int64
        assert mesh_volume(verts, faces) > 0.0


def test_torus_pieces_cover_the_torus(torus):
    mesh, shape = torus
    rng = np.random.default_rng(0)
    lo, hi = mesh.bounds
    points = rng.uniform(lo, hi, size=(N_SAMPLES, 3))
    box_volume = float(np.prod(hi - lo))
    ring = np.hypot(points[:, 0], points[:, 1]) - TORUS_MAJOR
    in_torus = ring**2 + points[:, 2] ** 2 <= INNER_MINOR**2
    in_union = np.zeros(len(points), dtype=bool)
    for verts, _ in shape.pieces:
        in_union |= _inside_piece(points, verts)
    coverage = in_union[in_torus].mean()
    union_volume = in_union.mean() * box_volume
    assert coverage >= MIN_COVERAGE, coverage
    assert union_volume <= (1.0 + MAX_UNION_EXCESS) * mesh.volume, union_volume / mesh.volume


def test_primitives_bound_their_pieces(torus):
    _, shape = torus
    for (verts, faces), prim in zip(shape.pieces, shape.primitives):
        assert prim["type"] in {"sphere", "box", "capsule"}
        assert np.all(_inside_primitive(verts, prim))
        assert primitive_volume(prim) >= mesh_volume(verts, faces) * (1.0 - 1e-9)
        if "rotation" in prim:
            assert np.linalg.det(prim["rotation"]) == pytest.approx(1.0)


def test_decomposition_is_deterministic(torus):
    mesh, shape = torus
    again = collision_shape(mesh.vertices, mesh.faces)
    assert len(again.pieces) == len(shape.pieces)
    for (va, fa), (vb, fb) in zip(shape.pieces, again.pieces):
        np.testing.assert_array_equal(va, vb)
        np.testing.assert_array_equal(fa, fb)


def test_inward_surface_rejected():
    box = trimesh.creation.box()
    with pytest.raises(ValueError, match="outward"):
        collision_shape(box.vertices, box.faces[:, ::-1])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"max_pieces": 0}, "max_pieces"), ({"seed": -1}, "seed")],
)
def test_bad_arguments(kwargs, message):
    box = trimesh.creation.box()
    with pytest.raises(ValueError, match=message):
        collision_shape(box.vertices, box.faces, **kwargs)


def test_primitive_volume_formulas():
    assert primitive_volume({"type": "sphere", "radius": 2.0}) == pytest.approx(32 * math.pi / 3)
    assert primitive_volume({"type": "box", "half_extents": np.array([1, 2, 3])}) == 48.0
    cap = {"type": "capsule", "radius": 1.0, "half_height": 1.0}
    assert primitive_volume(cap) == pytest.approx(2 * math.pi + 4 * math.pi / 3)
