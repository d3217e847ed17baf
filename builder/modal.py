"""Free-free linear-elastic modal analysis on a tetrahedral mesh.

Discretization
--------------
Continuous, piecewise-quadratic vector field on the tets (scikit-fem
``ElementVector(ElementTetP2())``, ``order=2``, the default) or piecewise-linear
(``ElementTetP1``, ``order=1``), isotropic linear elasticity with the Lamé
parameters of the :class:`~builder.materials.Material` (stiffness ``K``) and
the consistent mass matrix ``M`` of the bilinear form ``rho * dot(u, v)``.
Linear tetrahedra lock in bending (frequencies tens of percent high on the
database's coarse meshes); quadratic ones converge on the same tets
(docs/physics.md). Either way the returned mode shapes are the values at the
tet vertices (the quadratic field's vertex DOFs).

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

Stretched modes
---------------
With ``stretch=True`` the result also carries the stretch sensitivities
``H_i`` of :mod:`shapedb.stretch` (``(3, k, k)``): the six stretch stiffness
matrices ``S_ik`` projected on the full finite-element vectors of the modes
(:func:`pair_stiffness`), turned into ``d log lambda / d log a_i`` matrices,
and checked against ``sum_i H_i = -2 I``. The SDK corrects the modes of an
entry stretched along its axes with them.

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
import scipy.sparse
import scipy.sparse.linalg

from builder.arrays import check_cells
from builder.errors import ModalAnalysisError
from builder.materials import Material
from shapedb.geometry import tet_volumes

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


ELEMENT_ORDERS = (1, 2)
"""Polynomial orders of the tetrahedral elements: 1 (linear, P1) or 2 (quadratic, P2)."""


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
        mass-normalized: ``phi_i^T M phi_j = delta_ij`` (``M`` of the
        element order used); M-orthogonal to the rigid-body modes.
    n_rigid_removed : int
        Number of rigid-body modes detected and dropped (always 6).
    order : int
        Element order, 1 or 2.
    sensitivities : (3, k, k) float64 or None
        The stretch sensitivities ``H_i`` of :mod:`shapedb.stretch`, when asked for.
    """

    eigenvalues: np.ndarray
    frequencies_hz: np.ndarray
    modes: np.ndarray
    n_rigid_removed: int
    order: int = 2
    sensitivities: np.ndarray | None = None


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


def _element(order: int):
    from skfem import ElementTetP1, ElementTetP2, ElementVector

    return ElementVector(ElementTetP2() if order == 2 else ElementTetP1())


def _basis(v: np.ndarray, t: np.ndarray, order: int, intorder: int | None = None):
    """scikit-fem vector basis of the given order on the tets (p, 3) / (q, 4)."""
    from skfem import Basis, MeshTet

    return Basis(MeshTet(v.T.copy(), t.T.copy()), _element(order), intorder=intorder)


def _assemble(
    v: np.ndarray, t: np.ndarray, material: Material, order: int = 2
) -> tuple[scipy.sparse.csr_matrix, scipy.sparse.csr_matrix, object]:
    """Assemble stiffness and consistent mass.

    scikit-fem supplies the basis (DOF numbering, basis functions at the
    quadrature points); the element matrices are formed for all basis-function
    pairs at once (scikit-fem's generic ``asm`` evaluates the form once per
    pair, 900 calls for P2, which made it the slowest stage). Quadrature is
    exact: order ``2 (order - 1)`` for the gradients' products, ``2 order``
    for the values'. The result equals ``asm(linear_elasticity(...))`` and the
    mass form ``rho * dot(u, v)`` to rounding (tested).

    Returns
    -------
    K, M : (N, N) sparse float64
    basis : skfem.Basis
        ``basis.nodal_dofs[c, i]`` is the DOF of component ``c`` of vertex ``i``.
    """
    lam, mu, rho = material.lame_lambda, material.shear_modulus, material.density
    kbasis = _basis(v, t, order, intorder=max(1, 2 * (order - 1)))
    mbasis = _basis(v, t, order, intorder=2 * order)

    def per_element(fields):  # (nb, ..., nel, nq) -> (nel, nb, rest)
        arr = np.stack(fields)
        return np.moveaxis(arr, -2, 0).reshape(arr.shape[-2], arr.shape[0], -1)

    def gram(fields, basis):  # sum over quadrature points of w f_a . f_b: (nel, nb, nb)
        # (the weights go on one side only: some exact tet rules have a negative weight)
        f = per_element(fields)
        fw = per_element([x * np.asarray(basis.dx) for x in fields])
        return fw @ f.transpose(0, 2, 1)

    grad = np.stack([np.asarray(f[0].grad) for f in kbasis.basis])  # (nb, 3, 3, nel, nq)
    k_el = 2.0 * mu * gram(list(0.5 * (grad + grad.transpose(0, 2, 1, 3, 4))), kbasis)
    k_el += lam * gram(list(np.einsum("biiex->bex", grad)), kbasis)
    m_el = rho * gram([np.asarray(f[0].value) for f in mbasis.basis], mbasis)

    dofs = np.asarray(kbasis.element_dofs).T  # (nel, nb)
    rows = np.broadcast_to(dofs[:, :, None], k_el.shape).ravel()
    cols = np.broadcast_to(dofs[:, None, :], k_el.shape).ravel()
    shape = (kbasis.N, kbasis.N)
    stiffness = scipy.sparse.coo_matrix((k_el.ravel(), (rows, cols)), shape=shape).tocsr()
    mass = scipy.sparse.coo_matrix((m_el.ravel(), (rows, cols)), shape=shape).tocsr()
    return stiffness, mass, kbasis


def dof_layout(basis) -> tuple[np.ndarray, np.ndarray]:
    """Position and component of every DOF of a scikit-fem vector basis.

    Returns
    -------
    positions : (N, 3) float64
        Where each DOF sits (vertices, edge midpoints).
    components : (N,) int64
        The displacement component (0, 1, 2) each DOF carries.
    """
    components = np.full(basis.N, -1, dtype=np.int64)
    for name in ("nodal_dofs", "edge_dofs", "facet_dofs", "interior_dofs"):
        dofs = np.asarray(getattr(basis, name))
        if dofs.size:
            for c in range(3):
                components[dofs[c::3].ravel()] = c
    if np.any(components < 0):
        raise ModalAnalysisError("the element has DOFs of an unknown kind")
    return np.asarray(basis.doflocs, dtype=np.float64).T.copy(), components


def fields_to_dofs(fields: np.ndarray, components: np.ndarray) -> np.ndarray:
    """DOF vectors ``(N, r) float64`` of vector fields sampled at the DOF positions.

    Parameters
    ----------
    fields : (r, N, 3) float64
        Field ``f`` evaluated at the position of DOF ``d``: ``fields[f, d]``.
    components : (N,) int64
        See :func:`dof_layout`.
    """
    return fields[:, np.arange(components.size), components].T.copy()


def rigid_basis(positions: np.ndarray, components: np.ndarray) -> np.ndarray:
    """Analytic rigid-body displacement fields (not orthonormalized).

    Parameters
    ----------
    positions : (N, 3) float64
        DOF positions (:func:`dof_layout`).
    components : (N,) int64
        DOF components.

    Returns
    -------
    (N, 6) float64
        Columns 0-2: unit translations along x, y, z; columns 3-5:
        infinitesimal rotations ``e_k x (x - c)`` about the DOF centroid.
    """
    x = positions - positions.mean(axis=0)
    fields = np.zeros((6, positions.shape[0], 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        fields[k, :, k] = 1.0
        fields[3 + k] = np.cross(e, x)
    return fields_to_dofs(fields, components)


def _m_orthonormalize(vectors: np.ndarray, mass: scipy.sparse.spmatrix) -> np.ndarray:
    """M-orthonormal basis of the span of the columns of ``vectors`` ((n, r) float64)."""
    gram = vectors.T @ (mass @ vectors)
    evals, evecs = np.linalg.eigh(gram)
    return vectors @ (evecs / np.sqrt(evals))


def pair_stiffness(basis, material: Material, vectors: np.ndarray) -> np.ndarray:
    """The six stretch stiffness matrices of :mod:`shapedb.stretch`, projected on ``vectors``.

    Parameters
    ----------
    basis : skfem.Basis
        The stiffness basis of :func:`_assemble` (its quadrature is exact for
        products of gradients).
    material : Material
    vectors : (N, m) float64
        Full DOF vectors (e.g. the elastic modes).

    Returns
    -------
    (6, m, m) float64
        ``vectors^T S_ik vectors`` in ``shapedb.stretch.PAIRS`` order, where
        ``S_ik(u, w) = lambda (di u_i)(dk w_k) + mu [i = k] sum_j (di u_j)(di w_j)
        + mu (di u_k)(dk w_i)``, symmetrized over ``(i, k)``; they sum to the
        projected stiffness.
    """
    from shapedb.stretch import PAIRS

    lam, mu = material.lame_lambda, material.shear_modulus
    local = np.stack([np.asarray(f[0].grad) for f in basis.basis])  # (nb, 3, 3, nel, nq)
    coef = vectors[np.asarray(basis.element_dofs)]  # (nb, nel, m)
    # grad[b, j, i, x] = d u_j / d x_i of field b at quadrature point x.
    grad = np.einsum("lem,ljiex->mjiex", coef, local, optimize=True)
    grad = grad.reshape(grad.shape[0], 3, 3, -1)
    weighted = grad * np.asarray(basis.dx).ravel()  # the weights on one side (some rules have negative ones)

    def inner(x, y):  # sum over quadrature points of w x_a y_b: (m, m)
        return weighted[:, x[0], x[1]] @ grad[:, y[0], y[1]].T

    out = []
    for i, k in PAIRS:
        if i == k:
            s_ik = (lam + mu) * inner((i, i), (i, i)) + mu * sum(inner((j, i), (j, i)) for j in range(3))
        else:
            cross = lam * inner((i, i), (k, k)) + mu * inner((k, i), (i, k))
            s_ik = cross + cross.T
        out.append((s_ik + s_ik.T) * 0.5)
    return np.stack(out)


def _shifted_inverse(stiffness, mass, sigma) -> scipy.sparse.linalg.LinearOperator:
    """``(K - sigma M)^-1`` as an operator, factorized once.

    ``K - sigma M`` is symmetric positive definite (``sigma < 0``), so SuperLU
    runs in its symmetric mode with a minimum-degree ordering of ``A + A^T``:
    half the fill-in of scipy's default (COLAMD) on quadratic tetrahedra, and
    about a third of the factorization time.
    """
    try:
        lu = scipy.sparse.linalg.splu((stiffness - sigma * mass).tocsc(), permc_spec="MMD_AT_PLUS_A",
                                      options={"SymmetricMode": True})
    except RuntimeError as exc:
        raise ModalAnalysisError(f"the shifted stiffness matrix is singular: {exc}") from exc
    n = stiffness.shape[0]
    return scipy.sparse.linalg.LinearOperator((n, n), matvec=lu.solve, dtype=np.float64)


def _check_order(order) -> int:
    if isinstance(order, bool) or order not in ELEMENT_ORDERS:
        raise ValueError(f"order must be one of {ELEMENT_ORDERS}, got {order!r}")
    return int(order)


def modal_analysis(
    tet_vertices: np.ndarray,
    tets: np.ndarray,
    material: Material,
    n_modes: int = 16,
    order: int = 2,
    stretch: bool = False,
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
    order : int, default 2
        Element order: 2 (quadratic tetrahedra) or 1 (linear).
    stretch : bool, default False
        Also compute the stretch sensitivities (:mod:`shapedb.stretch`).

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
    order = _check_order(order)
    v, t = _validate_mesh(tet_vertices, tets)
    n_modes = int(n_modes)
    stiffness, mass, basis = _assemble(v, t, material, order)
    n_dofs = basis.N
    if n_modes + N_RIGID >= n_dofs - 1:
        raise ValueError(f"mesh has {n_dofs} DOFs, too few for {n_modes} elastic modes")

    evals, evecs = _lowest_eigenpairs(stiffness, mass, n_modes + N_RIGID, _shift(v, material))
    rigid, is_rigid = _rigid_modes(basis, mass, evals, evecs)
    ritz_vals, phi = _elastic_modes(stiffness, mass, evecs[:, ~is_rigid], rigid, n_modes)
    sens = _sensitivities(basis, material, phi, ritz_vals) if stretch else None
    return ModalResult(
        eigenvalues=ritz_vals.astype(np.float64),
        frequencies_hz=np.sqrt(ritz_vals) / (2.0 * math.pi),
        modes=_vertex_modes(basis, phi),
        n_rigid_removed=N_RIGID,
        order=order,
        sensitivities=sens,
    )


def _shift(vertices: np.ndarray, material: Material) -> float:
    """The shift of the solve: ``-SIGMA_REL * mu / (rho * D^2)``, ``D`` the bounding-box diagonal (module docstring)."""
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    return -SIGMA_REL * material.shear_modulus / (material.density * diag**2)


def _lowest_eigenpairs(stiffness, mass, n_wanted: int, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """The ``n_wanted`` eigenpairs of ``K x = lambda M x`` nearest ``sigma``: (k,) ascending, (N, k) M-normalized."""
    v0 = np.random.default_rng(_RNG_SEED).standard_normal(stiffness.shape[0])
    try:
        evals, evecs = scipy.sparse.linalg.eigsh(
            stiffness, k=n_wanted, M=mass, sigma=sigma, which="LM", v0=v0, tol=EIGSH_TOL,
            OPinv=_shifted_inverse(stiffness, mass, sigma),
        )
    except (scipy.sparse.linalg.ArpackError, RuntimeError) as exc:
        raise ModalAnalysisError(f"eigsh failed: {exc}") from exc
    order_idx = np.argsort(evals)
    evals, evecs = evals[order_idx], evecs[:, order_idx]
    return evals, evecs / np.sqrt(np.einsum("ij,ij->j", evecs, mass @ evecs))


def _rigid_modes(basis, mass, evals: np.ndarray, evecs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The M-orthonormal rigid basis (N, 6) and which computed pairs are rigid ((k,) bool).

    A pair is rigid when its eigenvalue is small AND its vector lies in the
    rigid subspace; both tests must agree on exactly ``N_RIGID`` pairs.
    """
    positions, components = dof_layout(basis)
    rigid = _m_orthonormalize(rigid_basis(positions, components), mass)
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
    return rigid, small


def _elastic_modes(stiffness, mass, elastic: np.ndarray, rigid: np.ndarray,
                   n_modes: int) -> tuple[np.ndarray, np.ndarray]:
    """Rayleigh-Ritz on the elastic vectors made M-orthogonal to ``rigid``: eigenvalues (k,), modes (N, k).

    Raises ModalAnalysisError for a non-positive eigenvalue or modes that are
    not mass-orthonormal within ``ORTHONORMALITY_TOL``.
    """
    elastic = elastic - rigid @ (rigid.T @ (mass @ elastic))
    m_basis = _m_orthonormalize(elastic, mass)
    k_red = m_basis.T @ (stiffness @ m_basis)
    ritz_vals, ritz_vecs = scipy.linalg.eigh((k_red + k_red.T) / 2.0)
    phi = m_basis @ ritz_vecs
    if ritz_vals[0] <= 0.0:
        raise ModalAnalysisError(f"non-positive elastic eigenvalue {ritz_vals[0]:g}")

    gram = phi.T @ (mass @ phi)
    error = float(np.max(np.abs(gram - np.eye(n_modes))))
    if error > ORTHONORMALITY_TOL:
        raise ModalAnalysisError(f"modes are not mass-orthonormal (max error {error:g})")
    return ritz_vals, phi


def _vertex_modes(basis, phi: np.ndarray) -> np.ndarray:
    """Displacements (k, p, 3) float64 of the ``p`` mesh vertices per mode, from DOF vectors (N, k)."""
    nodal = np.asarray(basis.nodal_dofs)
    modes = np.stack([phi[nodal[c]] for c in range(3)], axis=-1)  # (p, k, 3)
    return np.ascontiguousarray(modes.transpose(1, 0, 2))


def _sensitivities(basis, material, phi, eigenvalues) -> np.ndarray:
    """``H_i`` of :mod:`shapedb.stretch` for the modes ``phi`` (N, k), checked against uniform scaling."""
    from shapedb.stretch import UNIFORM_SUM_TOL, sensitivities

    h = sensitivities(pair_stiffness(basis, material, phi), eigenvalues)
    error = float(np.max(np.abs(h.sum(axis=0) + 2.0 * np.eye(eigenvalues.size))))
    if error > UNIFORM_SUM_TOL:
        raise ModalAnalysisError(f"stretch sensitivities fail the uniform-scaling check (error {error:g})")
    return h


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
