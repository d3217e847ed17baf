"""Mass properties against analytic values and against each other."""

import numpy as np
import pytest
import trimesh

from shapedb.geometry import prepare_solid, surface_mass_properties, tet_mass_properties
from tests.conftest import rotation_from_quaternion


def box_inertia(a, b, c):
    v = a * b * c
    return v, np.diag([v * (b * b + c * c), v * (a * a + c * c), v * (a * a + b * b)]) / 12.0


@pytest.mark.parametrize("dims", [(1, 1, 1), (2.0, 1.0, 0.5), (10.0, 0.1, 0.3), (1e-3, 2e-3, 5e-4)])
def test_box_exact(dims):
    R = rotation_from_quaternion([0.3, -0.2, 0.9, 0.1])
    shift = np.array([3.0, -7.0, 11.0])
    m = trimesh.creation.box(dims)
    v = m.vertices @ R.T + shift
    mass = prepare_solid(v, m.faces).mass
    vol, inertia = box_inertia(*dims)
    assert abs(mass.volume - vol) <= 1e-9 * vol
    assert np.allclose(mass.center, shift, rtol=0, atol=1e-9 * max(dims))
    expected = R @ inertia @ R.T
    assert np.max(np.abs(mass.inertia - expected)) <= 1e-9 * np.max(np.abs(inertia))


def _errors(meshes, volume, inertia_diag):
    out = []
    for m in meshes:
        mp = prepare_solid(m.vertices, m.faces).mass
        out.append((abs(mp.volume - volume) / volume,
                    np.max(np.abs(np.sort(np.linalg.eigvalsh(mp.inertia)) - inertia_diag)) / inertia_diag.max()))
    return np.array(out)


def test_sphere_converges_quadratically():
    r = 1.3
    vol = 4.0 / 3.0 * np.pi * r**3
    inertia = np.full(3, 0.4 * vol * r * r)
    err = _errors([trimesh.creation.icosphere(k, radius=r) for k in range(1, 6)], vol, inertia)
    ratios = err[:-1] / err[1:]
    # Inscribed polyhedra: error O(h^2), h halves per subdivision -> ratio ~4.
    assert np.all(ratios > 3.5), ratios
    assert err[-1, 0] < 1e-3 and err[-1, 1] < 2e-3


def test_cylinder_converges_quadratically():
    r, h = 0.5, 2.0
    vol = np.pi * r * r * h
    inertia = np.array([0.5 * vol * r * r, vol * (3 * r * r + h * h) / 12, vol * (3 * r * r + h * h) / 12])
    meshes = [trimesh.creation.cylinder(r, h, sections=n) for n in (8, 16, 32, 64, 128)]
    err = _errors(meshes, vol, np.sort(inertia))
    ratios = err[:-1, 0] / err[1:, 0]
    assert np.all(ratios > 3.8), ratios  # polygon area error ~ (2 pi / n)^2 / 6
    assert err[-1, 0] < 5e-4


def _fan_tets(vertices, faces):
    """Tetrahedralize a star-shaped closed mesh by a fan from its vertex centroid."""
    apex = vertices.mean(axis=0)
    v = np.vstack([vertices, apex])
    tets = np.c_[np.full(len(faces), len(vertices)), faces]
    return v, tets


@pytest.mark.parametrize("name", ["box", "fragment", "sphere", "cylinder"])
def test_tets_agree_with_surface(shapes, name):
    v, f = shapes[name]
    solid = prepare_solid(v, f)
    tv, tt = _fan_tets(solid.vertices, solid.faces)
    a, b = solid.mass, tet_mass_properties(tv, tt)
    assert abs(a.volume - b.volume) <= 1e-12 * a.volume
    assert np.allclose(a.center, b.center, atol=1e-12)
    assert np.max(np.abs(a.inertia - b.inertia)) <= 1e-12 * np.max(np.abs(a.inertia))


def test_inward_surface_has_negative_volume():
    m = trimesh.creation.box((1, 2, 3))
    assert surface_mass_properties(m.vertices, m.faces[:, ::-1]).volume == pytest.approx(-6.0)


def test_tet_mass_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"\(k>0, 4\)"):
        tet_mass_properties(np.zeros((4, 3)), np.zeros((0, 4), dtype=np.int64))
