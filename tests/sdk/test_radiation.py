"""shapedb.radiation against the pulsating sphere (monopole) and the oscillating rigid sphere (dipole).

References are the exact solutions for a sphere of radius a in air (e^{iwt}, outgoing h_1^(2)):
pulsating with normal velocity U, W = 2 pi a^2 rho0 c U^2 (ka)^2 / (1 + (ka)^2); oscillating
with velocity U, W = (2 pi / 3) rho0 c U^2 / (k^2 |h_1'(ka)|^2), -> (pi / 6) rho0 c k^4 a^6 U^2.
"""

from dataclasses import replace

import numpy as np
import pytest
import trimesh

from shapedb.errors import ShapedbError
from shapedb.link import link_points
from shapedb.payload import decode_physics
from shapedb.radiation import (
    C_AIR,
    DIPOLE_FACTOR,
    RHO_AIR,
    SoundInputError,
    physics_moments,
    radiation,
    radiation_moments,
    surface_mode_shapes,
    triangle_geometry,
)
from store.reader import DatabaseReader
from tests.tinydb import tiny_db_path

A = 0.7  # sphere radius, m


def sphere(subdivisions):
    m = trimesh.creation.icosphere(subdivisions, radius=A)
    return np.asarray(m.vertices), np.asarray(m.faces)


def h1_prime(x):
    """Derivative of the spherical Hankel function h_1^(2) = j_1 - i y_1."""
    j0, y0 = np.sin(x) / x, -np.cos(x) / x
    j1 = np.sin(x) / x**2 - np.cos(x) / x
    y1 = -np.cos(x) / x**2 - np.sin(x) / x
    return (j0 - 2 * j1 / x) - 1j * (y0 - 2 * y1 / x)


def pulsating_power(ka, u):
    return 2 * np.pi * A**2 * RHO_AIR * C_AIR * u**2 * ka**2 / (1 + ka**2)


def oscillating_power(ka, u):
    k = ka / A
    return 2 * np.pi / 3 * RHO_AIR * C_AIR * u**2 / (k**2 * abs(h1_prime(ka)) ** 2)


def modes_of(v):
    """Two unit-amplitude 'modes' at the vertices: radial (pulsating) and rigid z translation."""
    rhat = v / np.linalg.norm(v, axis=1)[:, None]
    return np.stack([rhat, np.tile([0.0, 0.0, 1.0], (len(v), 1))])


def relative_errors(subdivisions, ka, dipole_factor=DIPOLE_FACTOR):
    v, f = sphere(subdivisions)
    w = ka / A * C_AIR
    rad = radiation(radiation_moments(v, f, modes_of(v), np.zeros(3)), np.array([w, w]), dipole_factor=dipole_factor)
    return (rad.power_multipole[0] / pulsating_power(ka, w) - 1,
            rad.power_multipole[1] / oscillating_power(ka, w) - 1, rad)


def test_pulsating_sphere_converges_to_the_exact_power():
    e2, _, _ = relative_errors(2, 0.01)
    e3, _, _ = relative_errors(3, 0.01)
    assert abs(e3) < 0.02
    assert abs(e2) / abs(e3) > 3.5  # second order in the edge length (an inscribed polyhedron)


def test_oscillating_sphere_converges_with_the_added_mass_factor():
    _, e2, _ = relative_errors(2, 0.01)
    _, e3, _ = relative_errors(3, 0.01)
    assert abs(e3) < 0.02
    assert abs(e2) / abs(e3) > 3.5
    # Without the factor 1 + C_a = 3/2 the volume-velocity dipole radiates (2/3)^2 of the exact power.
    _, bare, _ = relative_errors(3, 0.01, dipole_factor=1.0)
    assert bare + 1 == pytest.approx((e3 + 1) * (2 / 3) ** 2, rel=1e-9)


@pytest.mark.parametrize("ka", [0.02, 0.1, 0.3])
def test_small_ka_limit(ka):
    """The compact-source powers follow the exact ones to O((ka)^2) (plus the mesh's error)."""
    mesh_p, mesh_d, _ = relative_errors(3, 1e-3)
    e_p, e_d, _ = relative_errors(3, ka)
    assert abs((e_p + 1) / (mesh_p + 1) - 1) <= 1.2 * ka**2
    assert abs((e_d + 1) / (mesh_d + 1) - 1) <= 1.2 * ka**2


def test_moments_of_symmetric_modes():
    v, f = sphere(3)
    w = 100.0
    rad = radiation(radiation_moments(v, f, modes_of(v), np.zeros(3)), np.array([w, w]))
    area = triangle_geometry(v, f)[0].sum()
    # rigid translation: no volume velocity; pulsation: no dipole (about the centre)
    assert abs(rad.monopole[1]) < 1e-12 * w * area
    assert np.all(np.abs(rad.dipole[0]) < 1e-12 * w * area * A)
    # the translation's dipole is gamma i w V e_z, V the polyhedron's volume
    vol = trimesh.Trimesh(v, f).volume
    np.testing.assert_allclose(rad.dipole[1], [0, 0, 1j * w * vol * DIPOLE_FACTOR], atol=1e-9 * w * vol)


def test_pressure_integrates_to_the_power():
    """The listener pressure over a far sphere carries the stated power (derivation check)."""
    v, f = sphere(2)
    rng = np.random.default_rng(3)
    disp = rng.normal(size=(3, len(v), 3))
    w = np.array([20.0, 60.0, 150.0])  # ka = 0.04 .. 0.31: compact
    rad = radiation(radiation_moments(v, f, disp, np.zeros(3)), w)
    assert rad.compact.all()
    n = 4000  # Fibonacci sphere of listeners at r = 50 m
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    dirs = np.stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z], axis=1)
    r = 50.0
    p2 = np.array([np.abs(rad.pressure(r * d)) ** 2 for d in dirs])  # (n, k)
    power = p2.mean(axis=0) * 4 * np.pi * r**2 / (2 * RHO_AIR * C_AIR)
    np.testing.assert_allclose(power, rad.power, rtol=2e-3)


def test_beyond_ka_max_is_flagged_and_capped():
    v, f = sphere(3)
    ka = np.array([0.5, 5.0])
    w = ka / A * C_AIR
    rad = radiation(radiation_moments(v, f, np.stack([modes_of(v)[0]] * 2), np.zeros(3)), w)
    assert rad.compact.tolist() == [True, False]
    assert rad.power[1] == rad.power_cap[1]
    # the cap is the pulsating sphere's large-ka limit: exact power is 25/26 of it at ka = 5
    assert rad.power[1] == pytest.approx(pulsating_power(5.0, w[1]), rel=0.02 + 1 / 26)
    assert rad.power[0] == min(rad.power_multipole[0], rad.power_cap[0])
    # omnidirectional there: same |p| in every direction
    p1 = np.abs(rad.pressure([10.0, 0, 0])[1])
    p2 = np.abs(rad.pressure([0, 0, -10.0])[1])
    assert p1 == pytest.approx(p2, rel=1e-12)
    assert p1 == pytest.approx(np.sqrt(RHO_AIR * C_AIR * rad.power[1] / (2 * np.pi)) / 10.0, rel=1e-12)


def test_inward_winding_gives_the_same_result():
    v, f = sphere(2)
    w = np.array([50.0, 50.0])
    a = radiation(radiation_moments(v, f, modes_of(v), np.zeros(3)), w)
    b = radiation(radiation_moments(v, f[:, ::-1], modes_of(v), np.zeros(3)), w)
    np.testing.assert_allclose(a.monopole, b.monopole, rtol=1e-12, atol=1e-12 * abs(a.monopole[0]))
    np.testing.assert_allclose(a.power, b.power, rtol=1e-12)


def test_surface_mode_shapes_reproduce_linear_fields():
    """The barycentric link interpolates a field linear on the tets exactly at points inside."""
    rng = np.random.default_rng(5)
    tv = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=float)
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    lin = rng.normal(size=(2, 3, 3))
    off = rng.normal(size=(2, 3))
    shapes = np.einsum("kab,pb->kpa", lin, tv) + off[:, None, :]
    pts = np.array([[0.1, 0.2, 0.3], [0.5, 0.5, 0.5], [0.2, 0.2, 0.1]])
    got = surface_mode_shapes(pts, tv, tets, shapes)
    np.testing.assert_allclose(got, np.einsum("kab,pb->kpa", lin, pts) + off[:, None, :], atol=1e-12)


@pytest.mark.parametrize("change", [
    {"displacement": np.zeros((2, 5, 3))},
    {"center": np.zeros(2)},
    {"faces": np.array([[0, 1, 99999]])},
    {"faces": np.array([[0, 0, 1]])},
    {"vertices": np.full((162, 3), np.nan)},
    {"displacement": np.ones((2, 162, 3), dtype=complex)},
])
def test_bad_geometry_is_typed(change):
    v, f = sphere(2)
    args = {"vertices": v, "faces": f, "displacement": modes_of(v), "center": np.zeros(3)} | change
    with pytest.raises(SoundInputError) as exc:
        radiation_moments(**args)
    assert isinstance(exc.value, ShapedbError) and isinstance(exc.value, ValueError)
    assert exc.value.code == "invalid_sound_input"


@pytest.mark.parametrize("change", [
    {"omega": np.array([1.0, -1.0])},
    {"omega": np.array([1.0, np.nan])},
    {"omega": np.array([1.0])},
    {"rho0": 0.0},
    {"c": np.inf},
    {"dipole_factor": -1.0},
])
def test_bad_radiation_input_is_typed(change):
    v, f = sphere(1)
    args = {"moments": radiation_moments(v, f, modes_of(v), np.zeros(3)), "omega": np.array([1.0, 2.0])} | change
    with pytest.raises(SoundInputError):
        radiation(**args)


def test_moments_of_a_physics_scale_with_the_amplitude():
    reader = DatabaseReader(tiny_db_path())
    try:
        entry_id = next(reader.iter_descriptors())[0]
        ph = decode_physics(reader.payload_bytes(entry_id))
    finally:
        reader.close()
    m = physics_moments(ph, 4)
    assert m.flux.shape == (4,) and m.first.shape == (4, 3) and np.all(m.square >= 0)
    twice = physics_moments(replace(ph, mode_shapes=2 * ph.mode_shapes), 4)
    np.testing.assert_allclose(twice.flux, m.scaled(2).flux, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(twice.square, m.scaled(2).square, rtol=1e-12)
    # the payload's stored link (float32 weights) gives the moments of a fresh float64 link
    link = link_points(ph.surface_vertices, ph.tet_vertices, ph.tets)[:2]
    from_link = physics_moments(ph, 4, link)
    np.testing.assert_allclose(from_link.first, m.first, rtol=0, atol=1e-6 * np.abs(m.first).max())
    # a link computed once (here in the frame of the entry) holds in the query frame
    # (barycentric weights are affine-invariant)
    c, s_ = np.cos(0.7), np.sin(0.7)
    T = np.eye(4)
    T[:3, :3] = 0.5 * np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]])
    T[:3, 3] = [0.3, -0.2, 1.0]
    q = ph.in_query_frame(T, density=2500.0, adapt="similarity")
    stored = physics_moments(q, 4, link)
    fresh = physics_moments(q, 4, link_points(q.surface_vertices, q.tet_vertices, q.tets)[:2])
    np.testing.assert_allclose(stored.flux, fresh.flux, rtol=1e-9, atol=1e-12 * np.abs(fresh.flux).max())
    np.testing.assert_allclose(stored.square, fresh.square, rtol=1e-9)
    # Cauchy-Schwarz: |flux|^2 <= area * square
    area = triangle_geometry(ph.surface_vertices, ph.surface_faces)[0].sum()
    assert np.all(m.flux**2 <= area * m.square * (1 + 1e-12))


def test_listener_inside_the_body_is_refused():
    v, f = sphere(1)
    rad = radiation(radiation_moments(v, f, modes_of(v), np.zeros(3)), np.array([1.0, 1.0]))
    with pytest.raises(SoundInputError):
        rad.pressure([0.1, 0.0, 0.0])
