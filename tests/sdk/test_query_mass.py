"""The query's own rigid-body properties: from the mesh and from the descriptor, against trimesh.

Reference: trimesh's mass properties (unit density, inertia about the centre
of mass) of the same mesh. A mesh query (``describe``) and a descriptor query
(the wire form, decoded as the service decodes it) must both give them, to
1e-9 relative. A descriptor without the exact inertia (older clients) falls
back on the moments and the canonical frame: exact for distinct moments,
approximate in a degenerate plane (measured here, and the reason the wire
form carries the inertia).
"""

import numpy as np
import pytest
import trimesh
from scipy.spatial import Voronoi

from shapedb.geometry import describe, query_mass
from shapedb.geometry.tolerances import DEGENERATE_GAP
from shapedb.wire import descriptor_from_wire, descriptor_to_wire
from tests.conftest import rotation_from_quaternion

REL = 1e-9


def _pose(mesh, q, scale, shift):
    R = rotation_from_quaternion(q)
    return np.asarray(mesh.vertices, dtype=np.float64) @ R.T * scale + np.asarray(shift), np.asarray(mesh.faces)


def voronoi_fragment(seed=3):
    """One bounded Voronoi cell of random seeds in a box (a convex fracture fragment)."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1.0, 1.0, size=(60, 3)) * [2.0, 1.0, 0.5]
    vor = Voronoi(pts)
    centre = int(np.argmin(np.linalg.norm(pts, axis=1)))
    region = vor.regions[vor.point_region[centre]]
    assert -1 not in region and len(region) >= 4
    return trimesh.convex.convex_hull(vor.vertices[region])


def ellipsoid(axes, subdivisions=3):
    m = trimesh.creation.icosphere(subdivisions)
    return trimesh.Trimesh(m.vertices * np.asarray(axes, dtype=np.float64), m.faces, process=False)


SHAPES = {
    "box": (trimesh.creation.box((2.0, 1.0, 0.5)), (0.3, -0.2, 0.9, 0.1), 1.7, (3.0, -7.0, 11.0)),
    "box_small": (trimesh.creation.box((1e-2, 3e-2, 2e-2)), (0.1, 0.7, -0.2, 0.4), 1.0, (0.5, 0.0, -0.2)),
    "ellipsoid": (ellipsoid((1.5, 1.0, 0.6)), (0.5, 0.5, -0.5, 0.2), 0.4, (-2.0, 1.0, 0.0)),
    "torus": (trimesh.creation.torus(1.0, 0.3), (0.2, 0.1, 0.3, 0.9), 2.5, (1.0, 1.0, 1.0)),
    "fragment": (voronoi_fragment(), (0.9, 0.1, -0.3, 0.2), 3.0, (10.0, -4.0, 2.0)),
}
#: Near-degenerate: in-plane axes from harmonics, not eigenvectors.
NEAR_DEGENERATE = {
    "elliptic_disc": (ellipsoid((1.0, 1.004, 0.1)), (0.4, -0.3, 0.2, 0.8), 1.3, (0.0, 2.0, -1.0)),
    "slightly_oval_beam": (ellipsoid((3.0, 1.0, 1.002)), (0.7, 0.2, 0.1, -0.3), 0.8, (1.0, 0.0, 0.0)),
}


def trimesh_mass(v, f):
    m = trimesh.Trimesh(v, f, process=False)
    return m.volume, m.center_mass, m.moment_inertia


def _close(got, volume, center, inertia, rel=REL):
    length = volume ** (1.0 / 3.0)
    assert abs(got.volume - volume) <= rel * volume
    assert np.max(np.abs(got.center - center)) <= rel * length
    assert np.max(np.abs(got.inertia - inertia)) <= rel * np.max(np.abs(inertia))


def _wire_round_trip(desc, binary):
    return descriptor_from_wire(descriptor_to_wire(desc, binary))


@pytest.mark.parametrize("name", sorted({**SHAPES, **NEAR_DEGENERATE}))
@pytest.mark.parametrize("kind", ["moment", "improved_voxel"])
def test_mesh_and_descriptor_queries_give_trimesh_mass(name, kind):
    v, f = _pose(*{**SHAPES, **NEAR_DEGENERATE}[name])
    volume, center, inertia = trimesh_mass(v, f)
    desc = describe(v, f, kind=kind)
    mesh_q = query_mass(desc)
    _close(mesh_q, volume, center, inertia)
    for binary in (True, False):
        wire_q = query_mass(_wire_round_trip(desc, binary))
        _close(wire_q, volume, center, inertia)
        assert wire_q.volume == mesh_q.volume
        assert np.array_equal(wire_q.center, mesh_q.center) and np.array_equal(wire_q.inertia, mesh_q.inertia)


def _without_inertia(desc):
    wire = descriptor_to_wire(desc, True)
    del wire["inertia"]
    return descriptor_from_wire(wire)


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_descriptor_without_inertia_is_exact_for_distinct_moments(name):
    v, f = _pose(*SHAPES[name])
    desc = describe(v, f)
    if desc.flags["degenerate"] != "none":
        pytest.skip("equal moments: see the near-degenerate test")
    volume, center, inertia = trimesh_mass(v, f)
    old = _without_inertia(desc)
    assert old.inertia is None
    _close(query_mass(old), volume, center, inertia)


def test_descriptor_without_inertia_near_degenerate_is_approximate():
    """For near-equal moments the fallback is off by up to about DEGENERATE_GAP * l3: more than 0.1 %
    on a slightly elliptic disc (why the wire form carries the exact inertia), within the bound."""
    errors = {}
    for name, spec in NEAR_DEGENERATE.items():
        v, f = _pose(*spec)
        desc = describe(v, f)
        assert desc.flags["degenerate"] != "none", name
        _, _, inertia = trimesh_mass(v, f)
        err = np.max(np.abs(query_mass(_without_inertia(desc)).inertia - inertia)) / np.max(np.abs(inertia))
        assert err <= DEGENERATE_GAP, name
        errors[name] = err
    assert errors["elliptic_disc"] > 1e-3


def test_mass_scaled_by_density():
    v, f = _pose(*SHAPES["box"])
    m = query_mass(describe(v, f))
    mass, inertia = m.scaled(7850.0)
    assert mass == pytest.approx(7850.0 * m.volume, rel=1e-15)
    assert np.allclose(inertia, 7850.0 * m.inertia, rtol=1e-15, atol=0)
