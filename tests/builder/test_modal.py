"""Validation of builder.modal against independent references.

References (tests/builder/analytic.py)
--------------------------------------
* Free-free Timoshenko beam of square section (a converged 1D model, Cowper's
  shear coefficient): the 3D quadratic-element frequencies on the builder's
  own meshes are held to it at L/h = 10 and 20.
* Free square Kirchhoff plate (Leissa): a thin plate (t/a = 0.05, where the
  3D and Kirchhoff frequencies differ by well under 1 %).
* Free elastic sphere, lowest torsional mode (l = 2, n = 0): omega R / c_s = 2.5011,
  c_s = sqrt(mu / rho); 5-fold degenerate, purely tangential displacement.
* Exactness: the stretch stiffness matrices against an assembly on the
  stretched tets, the sensitivities against finite differences of direct
  solves, the fast assembly against scikit-fem's generic one.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from skfem import BilinearForm, MeshTet, asm
from skfem.helpers import dot
from skfem.models.elasticity import linear_elasticity

from builder.errors import ModalAnalysisError
from builder.materials import STEEL, Material
from builder.modal import (
    _assemble,
    _basis,
    dof_layout,
    modal_analysis,
    pair_stiffness,
    rigid_basis,
    scale_frequencies,
)
from builder.pipeline import BuildOptions
from builder.tetra import signed_volumes, tetrahedralize, thin_edge_length_fac
from shapedb.stretch import pair_weights, stretched_spectrum
from tests.builder.analytic import (
    LEISSA_FREE_SQUARE,
    SPHERE_TORSIONAL_L2_ETA,
    timoshenko_free_free,
)

OPTIONS = BuildOptions()
"""The builder's own meshing settings: every accuracy check below uses them."""

BEAM_REL_TOL = 0.02
PLATE_REL_TOL = 0.03
PLATE_THICKNESS = 0.05
SPHERE_REL_TOL = 0.01
TORSIONAL_RADIAL_FRACTION = 0.01
STRETCH_REL_TOL = 0.01
ORTHONORMALITY_TOL = 1e-8
RIGID_ORTHOGONALITY_TOL = 1e-8
SCALE_REL_TOL = 1e-6


def _builder_tets(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(mesh.vertices)
    edge = thin_edge_length_fac(v, OPTIONS.edge_length_fac, OPTIONS.thickness_fac)
    return tetrahedralize(v, np.asarray(mesh.faces), edge_length_fac=edge, epsilon=OPTIONS.epsilon)


def _box(extents) -> trimesh.Trimesh:
    return trimesh.creation.box(extents).subdivide().subdivide()


def _structured_beam(nx: int, ny: int, side: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    mesh = MeshTet.init_tensor(np.linspace(0.0, 1.0, nx + 1), np.linspace(0.0, side, ny + 1),
                               np.linspace(0.0, side, ny + 1))
    return mesh.p.T.copy(), mesh.t.T.astype(np.int64)


def _bending_pairs(result, n_pairs: int = 2, check: bool = True) -> np.ndarray:
    """Mean frequency of each of the lowest bending pairs of a square beam along x.

    Each bending frequency appears twice (bending in y and in z); the mesh splits
    the pair slightly, so its mean is compared. Only bending modes come in such
    pairs (torsion and extension are single), and they are mostly transverse.
    """
    f = result.frequencies_hz[: 2 * n_pairs].reshape(n_pairs, 2)
    if not check:  # a locking linear mesh splits the pairs far apart
        return f.mean(axis=1)
    assert np.all(np.abs(f[:, 1] - f[:, 0]) < 0.02 * f[:, 0]), f
    for k in range(2 * n_pairs):
        u = result.modes[k]
        assert np.sum(u[:, 1:] ** 2) / np.sum(u**2) > 0.75, f"mode {k} is not a bending mode"
    return f.mean(axis=1)


@pytest.mark.parametrize("slenderness", [10, 20])
def test_beam_on_builder_mesh_matches_timoshenko(slenderness):
    side = 1.0 / slenderness
    verts, tets = _builder_tets(_box((1.0, side, side)))
    result = modal_analysis(verts, tets, STEEL, n_modes=6)
    ref = timoshenko_free_free(1.0, side, STEEL.young, STEEL.poisson, STEEL.density, n_modes=2)
    rel = _bending_pairs(result) / ref - 1.0
    assert np.all(np.abs(rel) < BEAM_REL_TOL), (len(tets), rel)


def test_linear_elements_lock_and_quadratic_ones_converge():
    """On one structured beam mesh P1 is far too stiff; P2 converges at a high rate."""
    ref = timoshenko_free_free(1.0, 0.05, STEEL.young, STEEL.poisson, STEEL.density, n_modes=2)
    err = {}
    for nx, ny in ((10, 1), (20, 2)):
        verts, tets = _structured_beam(nx, ny)
        for order in (1, 2):
            res = modal_analysis(verts, tets, STEEL, n_modes=6, order=order)
            err[order, nx] = _bending_pairs(res, check=order == 2) / ref - 1.0
    assert np.all(err[1, 20] > 0.2), err  # linear tets lock: more than 20 % high
    assert np.all(np.abs(err[2, 20]) < 0.01), err
    # Eigenvalue error O(h^(2p)) = O(h^4) for P2: a halving divides the frequency error by ~16.
    assert np.all(np.abs(err[2, 10]) > 6.0 * np.abs(err[2, 20])), err


def test_square_plate_on_builder_mesh_matches_kirchhoff():
    t = PLATE_THICKNESS
    verts, tets = _builder_tets(_box((1.0, 1.0, t)))
    f = modal_analysis(verts, tets, STEEL, n_modes=8).frequencies_hz
    rigidity = STEEL.young * t**3 / (12.0 * (1.0 - STEEL.poisson**2))
    lam = 2.0 * math.pi * f[:5] * math.sqrt(STEEL.density * t / rigidity)
    rel = lam / np.asarray(LEISSA_FREE_SQUARE) - 1.0
    assert np.all(np.abs(rel) < PLATE_REL_TOL), (len(tets), rel)


@pytest.fixture(scope="module")
def sphere():
    surface = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    verts, tets = _builder_tets(surface)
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
    assert cluster.max() - cluster.min() < 0.01 * cluster.mean()
    rel = cluster.mean() / SPHERE_TORSIONAL_L2_ETA - 1.0
    assert abs(rel) < SPHERE_REL_TOL, rel


def test_assembly_equals_scikit_fem_generic_forms():
    verts, tets = _builder_tets(_box((1.0, 0.5, 0.3)))
    for order in (1, 2):
        stiffness, mass, _ = _assemble(verts, tets, STEEL, order)
        ref_basis = _basis(verts, tets, order)
        k_ref = asm(linear_elasticity(STEEL.lame_lambda, STEEL.shear_modulus), ref_basis)
        m_ref = asm(BilinearForm(lambda u, w, _: STEEL.density * dot(u, w)), ref_basis)
        assert abs(stiffness - k_ref).max() <= 1e-12 * abs(k_ref).max()
        assert abs(mass - m_ref).max() <= 1e-12 * abs(m_ref).max()


def test_linear_modes_mass_orthonormal_and_rigid_free():
    verts, tets = _builder_tets(_box((1.0, 0.6, 0.4)))
    result = modal_analysis(verts, tets, STEEL, n_modes=12, order=1)
    assert result.n_rigid_removed == 6 and result.order == 1
    assert result.modes.shape == (12, len(verts), 3)
    assert np.all(np.diff(result.eigenvalues) >= 0.0) and result.eigenvalues[0] > 0.0
    np.testing.assert_allclose(result.frequencies_hz, np.sqrt(result.eigenvalues) / (2 * math.pi), rtol=1e-12)
    stiffness, mass, basis = _assemble(verts, tets, STEEL, 1)
    phi = np.zeros((basis.N, 12))
    dofs = np.asarray(basis.nodal_dofs)
    for c in range(3):
        phi[dofs[c]] = result.modes[:, :, c].T
    assert np.max(np.abs(phi.T @ (mass @ phi) - np.eye(12))) < ORTHONORMALITY_TOL
    np.testing.assert_allclose(np.diag(phi.T @ (stiffness @ phi)), result.eigenvalues, rtol=1e-8)
    rigid = rigid_basis(*dof_layout(basis))
    rigid = rigid / np.sqrt(np.einsum("ij,ij->j", rigid, mass @ rigid))
    assert np.max(np.abs(rigid.T @ (mass @ phi))) < RIGID_ORTHOGONALITY_TOL


@pytest.fixture(scope="module")
def box_entry():
    verts, tets = _builder_tets(_box((2.0, 1.0, 0.5)))
    return verts, tets, modal_analysis(verts, tets, STEEL, n_modes=16, stretch=True)


def test_stretch_stiffness_is_exact(box_entry):
    """sum_p w_p(a) S_p equals the stiffness assembled on the stretched tets, projected."""
    verts, tets, _ = box_entry
    _, mass, basis = _assemble(verts, tets, STEEL)
    vectors = np.random.default_rng(1).standard_normal((basis.N, 5))
    pairs = pair_stiffness(basis, STEEL, vectors)
    for a in ((1.0, 1.0, 1.0), (1.3, 0.9, 1.0 / 1.17), (0.7, 1.0, 1.2)):
        stretched, _, _ = _assemble(verts * np.asarray(a), tets, STEEL)
        ref = vectors.T @ (stretched @ vectors)
        got = np.tensordot(pair_weights(a), pairs, axes=1)
        assert np.max(np.abs(got - ref)) <= 1e-12 * np.max(np.abs(ref)), a


def test_sensitivities_are_the_derivatives_of_direct_solves(box_entry):
    verts, tets, result = box_entry
    h = result.sensitivities
    assert h.shape == (3, 16, 16)
    np.testing.assert_allclose(h.sum(axis=0), -2.0 * np.eye(16), atol=1e-8)  # lambda ~ 1/L^2
    step = 1e-4
    for axis in range(3):
        a = np.ones(3)
        a[axis] = math.exp(step)
        up = modal_analysis(verts * a, tets, STEEL, n_modes=16).eigenvalues
        a[axis] = math.exp(-step)
        down = modal_analysis(verts * a, tets, STEEL, n_modes=16).eigenvalues
        fd = (np.log(up) - np.log(down)) / (2.0 * step)
        diag = np.diag(h[axis])
        # fTetWild's box can have two modes within a few per cent of each other. Within such a
        # cluster the eigensolver's vectors may be any rotation of the exact ones, which moves
        # the diagonal but not the block's trace: isolated modes are checked one by one, a
        # cluster by its trace (tight) and its members loosely.
        for cluster in _clusters(result.eigenvalues, rel_gap=0.03):
            if len(cluster) == 1:
                np.testing.assert_allclose(diag[cluster], fd[cluster], atol=2e-5)
            else:
                np.testing.assert_allclose(diag[cluster].sum(), fd[cluster].sum(), atol=2e-5 * len(cluster))
                np.testing.assert_allclose(diag[cluster], fd[cluster], atol=5e-3)


def _clusters(eigenvalues, rel_gap):
    """Index lists of consecutive eigenvalues closer than ``rel_gap`` (relative)."""
    groups = [[0]]
    for i in range(1, len(eigenvalues)):
        if eigenvalues[i] - eigenvalues[i - 1] < rel_gap * eigenvalues[i]:
            groups[-1].append(i)
        else:
            groups.append([i])
    return [np.asarray(g) for g in groups]


@pytest.mark.parametrize("a", [(1.1, 1.0 / 1.1, 1.0), (1.0, 1.1, 1.0 / 1.1), (1.08, 1.05, 1.0 / (1.08 * 1.05))])
def test_stretched_spectrum_matches_direct_solve(box_entry, a):
    verts, tets, result = box_entry
    a = np.asarray(a)
    got, mixing = stretched_spectrum(result.eigenvalues, result.sensitivities, a)
    ref = modal_analysis(verts * a, tets, STEEL, n_modes=16).eigenvalues
    rel = np.sqrt(got[:6] / ref[:6]) - 1.0
    # First order in log(a): the error is second order, (max |log a_i|)^2 at most.
    tol = max(STRETCH_REL_TOL, float(np.max(np.abs(np.log(a)))) ** 2)
    assert np.all(np.abs(rel) < tol), rel
    np.testing.assert_allclose(mixing.T @ mixing, np.eye(16), atol=1e-12)


def test_disconnected_mesh_rejected():
    verts, tets = _structured_beam(4, 1)
    shifted = verts + np.array([2.0, 0.0, 0.0])
    both_v = np.vstack([verts, shifted])
    both_t = np.vstack([tets, tets + len(verts)])
    with pytest.raises(ModalAnalysisError, match="rigid"):
        modal_analysis(both_v, both_t, STEEL, n_modes=4)


def test_frequencies_scale_as_inverse_length():
    verts, tets = _structured_beam(10, 2)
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
    verts, tets = _structured_beam(6, 1)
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
    verts, tets = _structured_beam(2, 1)
    with pytest.raises(ValueError, match="n_modes"):
        modal_analysis(verts, tets, STEEL, n_modes=0)
    with pytest.raises(ValueError, match="too few"):
        modal_analysis(verts, tets, STEEL, n_modes=1000)
    with pytest.raises(ValueError, match="Material"):
        modal_analysis(verts, tets, "steel")
    for order in (0, 3, True, "2"):
        with pytest.raises(ValueError, match="order"):
            modal_analysis(verts, tets, STEEL, order=order)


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
