"""Free-free linear-elastic modal analysis on a linear (P1) tetrahedral mesh.

Discretization
--------------
Continuous, piecewise-linear vector field on the tets (scikit-fem
``ElementVector(ElementTetP1())``), isotropic linear elasticity with the Lamé
parameters of the :class:`~builder.materials.Material` (stiffness ``K``) and
the consistent mass matrix ``M`` of the bilinear form ``rho * dot(u, v)``.

Eigen-solve
-----------
``K phi = lambda M phi`` (``lambda = omega^2`` in rad^2/s^2) is solved with
ARPACK (``scipy.sparse.linalg.eigsh``) in shift-invert mode for the
``n_modes + 6`` eigenvalues closest to ``sigma = -SIGMA_REL * lambda_est``,
where ``lambda_est = mu / (rho * D^2)`` is the squared shear-wave frequency of
the bounding-box diagonal ``D``. The shift is negative so that ``K - sigma M``
is positive definite although ``K`` is singular (a free body), and it scales
with the problem so that the same relative settings serve any size and
material. The start vector is fixed (seeded), so the result is deterministic.

Rigid-body modes
----------------
A free body has exactly six zero-energy modes (three translations, three
infinitesimal rotations). A computed eigenpair is classified as rigid when
BOTH hold:

1. its eigenvalue is below ``RIGID_EIG_REL_TOL`` times the largest computed
   eigenvalue (a gap test: on a connected mesh the rigid eigenvalues are
   round-off, many orders of magnitude below the elastic ones), and
2. the M-norm of its projection onto the analytic 6-dimensional rigid
   subspace (spanned by translations and rotations ``e_k x (x - c)`` about the
   centroid ``c``) is at least ``1 - RIGID_PROJ_TOL`` of its M-norm.

Exactly six pairs must be classified as rigid and none of the others may fail
only one of the two tests; otherwise :class:`ModalAnalysisError` is raised
(e.g. a mesh made of two disconnected pieces has twelve zero modes). The
remaining (elastic) vectors have their residual rigid component projected out
and are then refined by a Rayleigh-Ritz step on their span, which makes them
exactly ``K``- and ``M``-orthogonal (``phi^T M phi = I`` to round-off).

Scaling
-------
For a uniform geometric scale by ``L`` at fixed material, ``K`` scales as
``L`` and ``M`` as ``L^3``, so ``lambda`` scales as ``1 / L^2`` and the
frequencies as ``1 / L`` (:func:`scale_frequencies`). Mass-normalized mode
shapes scale as ``L^(-3/2)`` in amplitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse.linalg
from shapedb.geometry import tet_volumes

from builder.arrays import check_cells
from builder.errors import ModalAnalysisError
from builder.materials import Material

N_RIGID = 6
"""Number of rigid-body modes of a free, connected 3D body."""

SIGMA_REL = 1e-3
"""Shift-invert shift, as a (negated) fraction of the eigenvalue estimate mu/(rho D^2)."""

EIGSH_TOL = 1e-10
"""Relative accuracy requested from ARPACK for the Ritz values."""

RIGID_EIG_REL_TOL = 1e-6
"""Rigid iff lambda < this times the largest computed eigenvalue (and the projection test)."""

RIGID_PROJ_TOL = 1e-3
"""Rigid iff the M-norm^2 fraction of the mode in the analytic rigid subspace >= 1 - this."""

ORTHONORMALITY_TOL = 1e-8
"""Maximum |phi^T M phi - I| entry accepted for the returned modes."""

VOLUME_REL_TOL = 1e-12
"""Tets with |volume| <= this times D^3 are rejected as degenerate."""

_RNG_SEED = 0
"""Seed of ARPACK's start vector (deterministic results)."""


@dataclass(frozen=True)
class ModalResult:
    """The lowest elastic vibration modes of a free body.

    Attributes
    ----------
    eigenvalues : (k,) float64
        ``omega^2`` in rad^2/s^2, ascending, all > 0.
    frequencies_hz : (k,) float64
        ``sqrt(eigenvalues) / (2 pi)`` in Hz.
    modes : (k, p, 3) float64
        Displacement of each of the ``p`` mesh vertices per mode,
        mass-normalized: ``phi_i^T M phi_j = delta_ij``; M-orthogonal to the
        rigid-body modes.
    n_rigid_removed : int
        Number of rigid-body modes detected and dropped (always 6).
    """

    eigenvalues: np.ndarray
    frequencies_hz: np.ndarray
    modes: np.ndarray
    n_rigid_removed: int


def _validate_mesh(tet_vertices: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Check a tet mesh; return ((p, 3) float64, (q, 4) int64) copies.

    Raises
    ------
    ValueError
        On wrong shapes/dtypes, non-finite coordinates, bad indices,
        unreferenced vertices (they would make K and M singular) or
        degenerate tets.
    """
    v, t = check_cells(tet_vertices, tets, 4, "tet_vertices", "tets")
    if np.unique(t).size != v.shape[0]:
        raise ValueError("tet_vertices contains vertices referenced by no tet")
    vol = tet_volumes(v, t)
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    if np.any(np.abs(vol) <= VOLUME_REL_TOL * diag**3):
        raise ValueError("tets contain degenerate (zero-volume) tetrahedra")
    return v, t


def _assemble(
    v: np.ndarray, t: np.ndarray, material: Material
) -> tuple[scipy.sparse.csr_matrix, scipy.sparse.csr_matrix, np.ndarray]:
    """Assemble stiffness and consistent mass with scikit-fem.

    Returns
    -------
    K, M : (3p, 3p) sparse float64
    nodal_dofs : (3, p) int64
        ``nodal_dofs[c, i]`` is the DOF of component ``c`` of vertex ``i``.
    """
    from skfem import Basis, BilinearForm, ElementTetP1, ElementVector, MeshTet, asm
    from skfem.helpers import dot
    from skfem.models.elasticity import linear_elasticity

    rho = material.density

    @BilinearForm
    def mass(u, w, _):
        return rho * dot(u, w)

    mesh = MeshTet(v.T.copy(), t.T.copy())
    basis = Basis(mesh, ElementVector(ElementTetP1()))
    stiffness = asm(linear_elasticity(material.lame_lambda, material.shear_modulus), basis)
    return stiffness.tocsr(), asm(mass, basis).tocsr(), np.asarray(basis.nodal_dofs)


def rigid_basis(v: np.ndarray, nodal_dofs: np.ndarray) -> np.ndarray:
    """Analytic rigid-body displacement fields (not orthonormalized).

    Parameters
    ----------
    v : (p, 3) float64
        Vertex positions.
    nodal_dofs : (3, p) int
        DOF numbering, see :func:`_assemble`.

    Returns
    -------
    (3p, 6) float64
        Columns 0-2: unit translations along x, y, z; columns 3-5:
        infinitesimal rotations ``e_k x (x - c)`` about the vertex centroid.
    """
    x = v - v.mean(axis=0)
    fields = np.zeros((6, v.shape[0], 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        fields[k, :, k] = 1.0
        fields[3 + k] = np.cross(e, x)
    basis = np.zeros((3 * v.shape[0], 6))
    for c in range(3):
        basis[nodal_dofs[c]] = fields[:, :, c].T
    return basis


def _m_orthonormalize(vectors: np.ndarray, mass: scipy.sparse.spmatrix) -> np.ndarray:
    """M-orthonormal basis of the span of the columns of ``vectors`` ((n, r) float64)."""
    gram = vectors.T @ (mass @ vectors)
    evals, evecs = np.linalg.eigh(gram)
    return vectors @ (evecs / np.sqrt(evals))


def modal_analysis(
    tet_vertices: np.ndarray,
    tets: np.ndarray,
    material: Material,
    n_modes: int = 16,
) -> ModalResult:
    """Lowest ``n_modes`` elastic vibration modes of a free (unconstrained) body.

    Parameters
    ----------
    tet_vertices : (p, 3) float64
        Vertex positions in metres.
    tets : (q, 4) int
        Tetrahedra (any orientation), every vertex referenced.
    material : Material
        Homogeneous isotropic material.
    n_modes : int, default 16
        Number of elastic modes to return, >= 1.

    Returns
    -------
    ModalResult

    Raises
    ------
    ValueError
        On malformed input, or if the mesh has too few DOFs for ``n_modes``.
    ModalAnalysisError
        If ARPACK fails, or the rigid-mode check does not find exactly six.
    """
    if not isinstance(material, Material):
        raise ValueError(f"material must be a Material, got {type(material).__name__}")
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or n_modes < 1:
        raise ValueError(f"n_modes must be an int >= 1, got {n_modes!r}")
    v, t = _validate_mesh(tet_vertices, tets)
    n_modes = int(n_modes)
    n_dofs = 3 * v.shape[0]
    n_wanted = n_modes + N_RIGID
    if n_wanted >= n_dofs - 1:
        raise ValueError(f"mesh has {n_dofs} DOFs, too few for {n_modes} elastic modes")

    stiffness, mass, nodal_dofs = _assemble(v, t, material)
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    sigma = -SIGMA_REL * material.shear_modulus / (material.density * diag**2)
    v0 = np.random.default_rng(_RNG_SEED).standard_normal(n_dofs)
    try:
        evals, evecs = scipy.sparse.linalg.eigsh(
            stiffness, k=n_wanted, M=mass, sigma=sigma, which="LM", v0=v0, tol=EIGSH_TOL
        )
    except (scipy.sparse.linalg.ArpackError, RuntimeError) as exc:
        raise ModalAnalysisError(f"eigsh failed: {exc}") from exc
    order = np.argsort(evals)
    evals, evecs = evals[order], evecs[:, order]

    rigid = _m_orthonormalize(rigid_basis(v, nodal_dofs), mass)
    evecs = evecs / np.sqrt(np.einsum("ij,ij->j", evecs, mass @ evecs))
    rigid_fraction = np.sum((rigid.T @ (mass @ evecs)) ** 2, axis=0)
    small = evals < RIGID_EIG_REL_TOL * evals[-1]
    in_rigid_space = rigid_fraction >= 1.0 - RIGID_PROJ_TOL
    if np.any(small != in_rigid_space) or int(small.sum()) != N_RIGID:
        raise ModalAnalysisError(
            f"expected exactly {N_RIGID} rigid-body modes; {int(small.sum())} eigenvalues are "
            f"below {RIGID_EIG_REL_TOL:g} x max and {int(in_rigid_space.sum())} vectors lie in "
            "the rigid subspace (disconnected mesh or inaccurate solve?) "
            f"lowest eigenvalues: {evals[: N_RIGID + 2]}"
        )

    elastic = evecs[:, ~small]
    elastic = elastic - rigid @ (rigid.T @ (mass @ elastic))
    basis = _m_orthonormalize(elastic, mass)
    k_red = basis.T @ (stiffness @ basis)
    ritz_vals, ritz_vecs = scipy.linalg.eigh((k_red + k_red.T) / 2.0)
    phi = basis @ ritz_vecs
    if ritz_vals[0] <= 0.0:
        raise ModalAnalysisError(f"non-positive elastic eigenvalue {ritz_vals[0]:g}")

    gram = phi.T @ (mass @ phi)
    error = float(np.max(np.abs(gram - np.eye(n_modes))))
    if error > ORTHONORMALITY_TOL:
        raise ModalAnalysisError(f"modes are not mass-orthonormal (max error {error:g})")

    modes = np.stack([phi[nodal_dofs[c]] for c in range(3)], axis=-1)  # (p, k, 3)
    return ModalResult(
        eigenvalues=ritz_vals.astype(np.float64),
        frequencies_hz=np.sqrt(ritz_vals) / (2.0 * math.pi),
        modes=np.ascontiguousarray(modes.transpose(1, 0, 2)),
        n_rigid_removed=N_RIGID,
    )


def scale_frequencies(freqs: np.ndarray, length_scale: float) -> np.ndarray:
    """Frequencies of the same shape uniformly scaled by ``length_scale``.

    At fixed material, every natural frequency of a body scaled uniformly by
    ``L`` is divided by ``L`` (see the module docstring).

    Parameters
    ----------
    freqs : (k,) float64
        Frequencies (Hz or rad/s) of the unscaled body.
    length_scale : float
        Uniform scale factor ``L``, finite and > 0.

    Returns
    -------
    (k,) float64
        ``freqs / L``.
    """
    if (
        isinstance(length_scale, bool)
        or not isinstance(length_scale, (int, float, np.floating, np.integer))
        or not math.isfinite(length_scale)
        or length_scale <= 0.0
    ):
        raise ValueError(f"length_scale must be a finite number > 0, got {length_scale!r}")
    return np.asarray(freqs, dtype=np.float64) / float(length_scale)
