"""Validation of builder.modal against analytic free-free references.

References
----------
* Euler-Bernoulli free-free beam: f_n = (beta_n L)^2 / (2 pi L^2) sqrt(E I / (rho A))
  with beta_1 L = 4.7300, beta_2 L = 7.8532.
* Free elastic sphere, lowest torsional mode (l = 2, n = 0): omega R / c_s = 2.5011,
  c_s = sqrt(mu / rho); 5-fold degenerate (m = -2..2), purely tangential
  displacement (u . x = 0).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from skfem import MeshTet

from builder.errors import ModalAnalysisError
from builder.materials import STEEL, Material
from builder.modal import (
    ModalResult,
    _assemble,
    modal_analysis,
    rigid_basis,
    scale_frequencies,
)
from builder.tetra import signed_volumes, tetrahedralize

BEAM_LENGTH = 1.0
BEAM_SIDE = 0.05  # square section; slenderness L/h = 20
BETA_L = (4.7300, 7.8532)

# P1 tets are too stiff in bending (shear locking), with an O(h^2) frequency error:
# measured +17 % / +23 % (mode 1, pair) at 40x4x4 hexes and +3.9 % / +6.0 % at
# 80x8x8. Timoshenko effects (shear + rotary inertia) at L/h = 20 lower the
# exact 3D frequencies by about 1 % (mode 1) and 2.6 % (mode 2) w.r.t.
# Euler-Bernoulli, so the remaining error at the finest mesh is the sum of both.
BEAM_FINE_REL_TOL = 0.08
# Richardson extrapolation (p = 2, ratio 2) removes the discretization error; what is
# left is the Timoshenko offset (<= 2.6 %) plus higher-order terms.
BEAM_EXTRAPOLATED_REL_TOL = 0.03
# O(h^2) means a factor ~4 per halving; require a clear decrease.
BEAM_MIN_REFINEMENT_RATIO = 2.5

SPHERE_ETA = 2.5011
# Measured on the icosphere(3) / edge_length_fac=0.06 mesh (~5.2k tets): +1.6 %.
# P1 stiffness makes the discrete eigenvalue high (upper bound on its own
# polyhedral domain); the radius is the volume-equivalent one of the tet mesh, so
# faceting contributes only at second order. A small negative margin allows for that.
SPHERE_REL_TOL_HIGH = 0.03
SPHERE_REL_TOL_LOW = -0.005
TORSIONAL_RADIAL_FRACTION = 0.01

ORTHONORMALITY_TOL = 1e-8
RIGID_ORTHOGONALITY_TOL = 1e-8
SCALE_REL_TOL = 1e-6


def _beam(nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    mesh = MeshTet.init_tensor(
        np.linspace(0.0, BEAM_LENGTH, nx + 1),
        np.linspace(0.0, BEAM_SIDE, ny + 1),
        np.linspace(0.0, BEAM_SIDE, ny + 1),
    )
    return mesh.p.T.copy(), mesh.t.T.astype(np.int64)


def _euler_bernoulli(beta_l: float) -> float:
    area = BEAM_SIDE**2
    inertia = BEAM_SIDE**4 / 12.0
    return (
        beta_l**2
        / (2.0 * math.pi * BEAM_LENGTH**2)
        * math.sqrt(STEEL.young * inertia / (STEEL.density * area))
    )


@pytest.fixture(scope="module")
def beam_results() -> dict[int, tuple[ModalResult, np.ndarray]]:
    out = {}
    for nx, ny in ((40, 4), (80, 8)):
        verts, tets = _beam(nx, ny)
        out[nx] = (modal_analysis(verts, tets, STEEL, n_modes=6), verts)
    return out


def _bending_pairs(result: ModalResult) -> np.ndarray:
    """Mean frequency of each of the two lowest bending pairs, (2,) float64.

    For a square section each bending frequency appears twice (bending in y and
    in z); the structured mesh splits the pair slightly, so its mean is used.
    The four lowest modes are checked to be transverse (bending), not axial or
    torsional (the first torsional and axial modes are near 1.5 kHz and 2.5 kHz).
    """
    for k in range(4):
        u = result.modes[k]
        transverse = np.sum(u[:, 1:] ** 2) / np.sum(u**2)
        assert transverse > 0.9, f"mode {k} is not a bending mode"
    f = result.frequencies_hz
    return np.array([(f[0] + f[1]) / 2.0, (f[2] + f[3]) / 2.0])


def test_beam_fine_mesh_close_to_euler_bernoulli(beam_results):
    ref = np.array([_euler_bernoulli(b) for b in BETA_L])
    fine = _bending_pairs(beam_results[80][0])
    rel = fine / ref - 1.0
    assert np.all(np.abs(rel) < BEAM_FINE_REL_TOL), rel


def test_beam_error_decreases_under_refinement(beam_results):
    ref = np.array([_euler_bernoulli(b) for b in BETA_L])
    coarse = _bending_pairs(beam_results[40][0])
    fine = _bending_pairs(beam_results[80][0])
    err_coarse, err_fine = coarse / ref - 1.0, fine / ref - 1.0
    # P1 is stiff: both approximations lie above the reference, the fine one closer.
    assert np.all(err_coarse > err_fine) and np.all(err_fine > 0.0)
    assert np.all(err_coarse / err_fine > BEAM_MIN_REFINEMENT_RATIO), (err_coarse, err_fine)
    extrapolated = fine + (fine - coarse) / 3.0
    assert np.all(np.abs(extrapolated / ref - 1.0) < BEAM_EXTRAPOLATED_REL_TOL), extrapolated / ref


@pytest.fixture(scope="module")
def sphere() -> tuple[np.ndarray, np.ndarray, ModalResult]:
    surface = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    verts, tets = tetrahedralize(surface.vertices, surface.faces, edge_length_fac=0.06)
    return verts, tets, modal_analysis(verts, tets, STEEL, n_modes=20)


def test_sphere_l2_torsional_mode(sphere):
    verts, tets, result = sphere
    radius = (3.0 * signed_volumes(verts, tets).sum() / (4.0 * math.pi)) ** (1.0 / 3.0)
    x = verts - verts.mean(axis=0)
    # Fraction of each mode's nodal displacement that is radial, sum (u.x)^2/|x|^2 over
    # sum |u|^2 (unweighted nodal sums): 0 for a torsional mode.
    along_x = np.einsum("kpi,pi->kp", result.modes, x) ** 2
    radial = np.sum(along_x / np.maximum(np.sum(x**2, axis=1), 1e-30), axis=1)
    radial = radial / np.sum(result.modes**2, axis=(1, 2))
    torsional = np.flatnonzero(radial < TORSIONAL_RADIAL_FRACTION)
    # The l=1 torsional "mode" is the rigid rotation (removed), so the lowest torsional
    # cluster is l=2: exactly 5 modes, well separated from the next (l=3, eta=3.865).
    assert len(torsional) >= 6
    eta = 2.0 * math.pi * result.frequencies_hz * radius / STEEL.shear_wave_speed
    cluster = eta[torsional[:5]]
    assert eta[torsional[5]] > 1.3 * cluster.max()
    assert cluster.max() - cluster.min() < 0.02 * cluster.mean()
    rel = cluster.mean() / SPHERE_ETA - 1.0
    assert SPHERE_REL_TOL_LOW < rel < SPHERE_REL_TOL_HIGH, rel


def test_modes_mass_orthonormal_and_rigid_free(sphere):
    verts, tets, result = sphere
    assert result.n_rigid_removed == 6
    assert result.modes.shape == (20, len(verts), 3)
    assert result.modes.dtype == np.float64 and result.eigenvalues.dtype == np.float64
    assert np.all(np.diff(result.eigenvalues) >= 0.0) and result.eigenvalues[0] > 0.0
    np.testing.assert_allclose(
        result.frequencies_hz, np.sqrt(result.eigenvalues) / (2 * math.pi), rtol=1e-12
    )
    stiffness, mass, dofs = _assemble(verts, tets, STEEL)
    phi = np.zeros((3 * len(verts), 20))
    for c in range(3):
        phi[dofs[c]] = result.modes[:, :, c].T
    gram = phi.T @ (mass @ phi)
    assert np.max(np.abs(gram - np.eye(20))) < ORTHONORMALITY_TOL
    kgram = phi.T @ (stiffness @ phi)
    np.testing.assert_allclose(np.diag(kgram), result.eigenvalues, rtol=1e-8)
    rigid = rigid_basis(verts, dofs)
    rigid = rigid / np.sqrt(np.einsum("ij,ij->j", rigid, mass @ rigid))
    assert np.max(np.abs(rigid.T @ (mass @ phi))) < RIGID_ORTHOGONALITY_TOL


def test_disconnected_mesh_rejected():
    verts, tets = _beam(4, 1)
    shifted = verts + np.array([2.0, 0.0, 0.0])
    both_v = np.vstack([verts, shifted])
    both_t = np.vstack([tets, tets + len(verts)])
    with pytest.raises(ModalAnalysisError, match="rigid"):
        modal_analysis(both_v, both_t, STEEL, n_modes=4)


def test_frequencies_scale_as_inverse_length():
    verts, tets = _beam(10, 2)
    base = modal_analysis(verts, tets, STEEL, n_modes=8)
    scaled = modal_analysis(2.5 * verts, tets, STEEL, n_modes=8)
    np.testing.assert_allclose(
        scaled.frequencies_hz, scale_frequencies(base.frequencies_hz, 2.5), rtol=SCALE_REL_TOL
    )


def test_scale_frequencies_helper():
    f = np.array([1.0, 2.0, 5.0])
    np.testing.assert_allclose(scale_frequencies(f, 2.0), [0.5, 1.0, 2.5])
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            scale_frequencies(f, bad)


def test_frequencies_scale_as_sqrt_stiffness():
    verts, tets = _beam(6, 1)
    soft = Material("soft", 50e9, 0.3, 7850.0)
    f_steel = modal_analysis(verts, tets, STEEL, n_modes=4).frequencies_hz
    f_soft = modal_analysis(verts, tets, soft, n_modes=4).frequencies_hz
    np.testing.assert_allclose(f_soft, f_steel / 2.0, rtol=1e-6)


@pytest.mark.parametrize(
    ("verts", "tets", "message"),
    [
        (np.zeros((4, 2)), np.array([[0, 1, 2, 3]]), "tet_vertices must have shape"),
        (np.eye(4, 3), np.array([[0, 1, 2, 9]]), "out of range"),
        (np.vstack([np.eye(4, 3), [[5, 5, 5]]]), np.array([[0, 1, 2, 3]]), "referenced"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float),
         np.array([[0, 1, 2, 3]]), "degenerate"),
    ],
)
def test_bad_mesh_raises_value_error(verts, tets, message):
    with pytest.raises(ValueError, match=message):
        modal_analysis(verts, tets, STEEL)


def test_bad_arguments_raise_value_error():
    verts, tets = _beam(2, 1)
    with pytest.raises(ValueError, match="n_modes"):
        modal_analysis(verts, tets, STEEL, n_modes=0)
    with pytest.raises(ValueError, match="too few"):
        modal_analysis(verts, tets, STEEL, n_modes=100)
    with pytest.raises(ValueError, match="Material"):
        modal_analysis(verts, tets, "steel")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"young": 0.0},
        {"young": -1.0},
        {"poisson": 0.5},
        {"poisson": -1.0},
        {"density": 0.0},
        {"density": math.nan},
        {"name": ""},
    ],
)
def test_material_validation(kwargs):
    values = {"name": "x", "young": 1e9, "poisson": 0.3, "density": 1000.0} | kwargs
    with pytest.raises(ValueError):
        Material(**values)
