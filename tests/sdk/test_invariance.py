"""Descriptors are invariant under rotation, translation and uniform scale.

Tolerances: shapes whose frames the protocol fixes exactly (finite symmetry,
or none) must give distance ~0 to rounding; rotationally symmetric shapes
(cylinder, disc, sphere, torus) have an in-plane angle chosen from the input
frame, so their surface samples move relative to the grid and a small
distance remains (bench/bench_protocol.py measures up to 0.03; hypothesis has
found 0.032 for the improved torus; different shapes are 0.4 and more apart).
The `nodes` rule is only exact for the first group.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shapedb.geometry import describe, distance
from tests.conftest import reference_shapes, rotation_from_quaternion

SHAPES = reference_shapes()
EXACT = ["box", "square_beam", "cube", "fragment", "l_shape"]
SYMMETRIC = ["cylinder", "disc", "sphere", "torus"]
SURFACE_TOL = {"voxel": 0.06, "improved_voxel": 0.05}

poses = st.tuples(
    st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1),
    st.lists(st.floats(-100, 100), min_size=3, max_size=3),
    st.floats(0.01, 100.0),
)


def _posed(name, pose):
    q, t, s = pose
    v, f = SHAPES[name]
    return (v @ rotation_from_quaternion(q).T) * s + np.array(t), f


REFERENCE = {}


def _reference(name, kind, occ):
    key = (name, kind, occ)
    if key not in REFERENCE:
        REFERENCE[key] = describe(*SHAPES[name], kind=kind, occupancy=occ).canonical()
    return REFERENCE[key]


@pytest.mark.parametrize("name", EXACT + SYMMETRIC)
@settings(max_examples=12, deadline=None)
@given(pose=poses)
def test_moment_invariant(name, pose):
    d = describe(*_posed(name, pose), kind="moment")
    ref = _reference(name, "moment", "surface")
    assert distance(d, ref)[0] <= 1e-20 + 1e-18 * float(ref.moments @ ref.moments)
    assert abs(d.scale / pose[2] - ref.scale) <= 1e-9 * ref.scale


@pytest.mark.parametrize("occ", ["surface", "nodes"])
@pytest.mark.parametrize("kind", ["voxel", "improved_voxel"])
@pytest.mark.parametrize("name", EXACT)
@settings(max_examples=10, deadline=None)
@given(pose=poses)
def test_voxel_exactly_invariant(name, kind, occ, pose):
    d = describe(*_posed(name, pose), kind=kind, occupancy=occ)
    assert distance(d, _reference(name, kind, occ))[0] <= 1e-9


@pytest.mark.parametrize("kind", ["voxel", "improved_voxel"])
@pytest.mark.parametrize("name", SYMMETRIC)
@settings(max_examples=10, deadline=None)
@given(pose=poses)
def test_voxel_nearly_invariant_for_symmetric_shapes(name, kind, pose):
    d = describe(*_posed(name, pose), kind=kind)
    assert distance(d, _reference(name, kind, "surface"))[0] <= SURFACE_TOL[kind]


@settings(max_examples=20, deadline=None)
@given(pose=poses)
def test_transform_maps_query_onto_normalized_solid(pose):
    """T sends the query to volume 1, centre 0, inertia diagonal ascending."""
    from shapedb.geometry import prepare_solid

    v, f = _posed("fragment", pose)
    d = describe(v, f, kind="moment")
    T = d.frames[0].T
    vn = v @ T[:3, :3].T + T[:3, 3]
    m = prepare_solid(vn, f).mass
    assert m.volume == pytest.approx(1.0, rel=1e-9)
    assert np.allclose(m.center, 0.0, atol=1e-9)
    assert np.allclose(m.inertia, np.diag(d.moments), atol=1e-9)
    assert np.linalg.det(T[:3, :3]) > 0
    assert np.allclose(d.frames[0].T_inv @ T, np.eye(4), atol=1e-9)


def test_sign_ambiguity_gives_admissible_frames(shapes):
    """A box's three skews vanish: the four proper flips are all admissible."""
    d = describe(*shapes["box"], kind="voxel")
    assert d.flags["degenerate"] == "none" and len(d.frames) == 4
    rots = np.array([f.T[:3, :3] for f in d.frames])
    assert np.allclose(np.abs(rots), np.abs(rots[0]), atol=1e-12)
    assert np.allclose([np.linalg.det(r) for r in rots], 1.0)


def test_degeneracy_classes(shapes):
    cls = {n: describe(*shapes[n], kind="moment").flags["degenerate"] for n in shapes}
    assert cls["square_beam"] == "yz" and cls["cylinder"] == "yz"
    assert cls["disc"] == "xy" and cls["torus"] == "xy"
    assert cls["cube"] == "xyz" and cls["sphere"] == "xyz"
    assert cls["fragment"] == "none" and cls["l_shape"] == "none"
