"""Modes of an entry stretched along its principal axes (docs/physics.md, "Stretched modes").

A database entry is stored in its normalized frame (volume 1, centre of mass
at 0, principal axes). A query between two grid points of a family is, in the
shared principal frame, close to the entry stretched by a diagonal map
``x' = A x``, ``A = diag(a)``. This module holds what the builder and the SDK
share to correct the entry's frequencies and modes for that stretch without a
new finite-element solve.

Stretch stiffness
-----------------
Under ``x' = A x`` a displacement field keeps its values, ``u'(x') = u(x)``,
and its gradient becomes ``d u_j / d x'_i = (d u_j / d x_i) / a_i``. Isotropic
linear elasticity then gives, exactly,

    K(a) = det(A) * sum_{(i, k) in PAIRS} S_ik / (a_i a_k),    M(a) = det(A) * M

with six symmetric matrices ``S_ik`` assembled once on the unstretched tets
(``sum S_ik = K``; :func:`pair_weights`).

Sensitivities
-------------
With ``Phi`` the entry's mass-normalized elastic modes and ``Lambda`` their
eigenvalues (quadratic elements), the derivative of the projected problem
with respect to ``log a_i`` at ``a = 1`` is ``G_i = Phi^T dK/dlog a_i Phi - Lambda``
(``dM / dlog a_i = M``). Its diagonal is the Hellmann-Feynman derivative
``d lambda / d log a_i``. The builder stores the dimensionless
``H_i = Lambda^-1/2 G_i Lambda^-1/2`` (:func:`sensitivities`), and the
stretched spectrum is

    log lambda(a) = eig( log Lambda + sum_i log(a_i) H_i ),

whose eigenvectors ``Q`` mix the modes (:func:`stretched_spectrum`). It is
exact to first order in ``log a``; for power laws (a slender beam's bending
``f ~ h / L^2``, a plate's) it is exact along the stretch; the off-diagonal
terms split degenerate modes (a square beam stretched across) the way
degenerate perturbation theory does. Uniform scaling gives ``sum_i H_i = -2 I``
(``lambda ~ 1 / L^2``), which the builder checks. Mode shapes ``Phi Q`` stay
mass-orthonormal for a volume-keeping stretch (``det A = 1``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
"""Derivative-direction pairs (i, k) of the six stretch stiffness matrices, in storage order."""

UNIFORM_SUM_TOL = 1e-6
"""Largest |sum_i H_i + 2 I| entry accepted for sensitivities (uniform scaling, lambda ~ 1/L^2)."""


def check_stretch(a: ArrayLike) -> np.ndarray:
    """``(3,) float64`` axis stretch factors, finite and > 0; ValueError otherwise."""
    s = np.asarray(a, dtype=np.float64)
    if s.shape != (3,) or not np.all(np.isfinite(s)) or not np.all(s > 0.0):
        raise ValueError(f"a stretch is three finite factors > 0, got {a!r}")
    return s


def pair_weights(a: ArrayLike) -> np.ndarray:
    """``(6,) float64`` weights of the ``S_ik`` in ``K(a)``: ``det(A) / (a_i a_k)``, :data:`PAIRS` order."""
    s = check_stretch(a)
    det = float(np.prod(s))
    return np.array([det / (s[i] * s[k]) for i, k in PAIRS])


def log_derivative_weights(axis: int) -> np.ndarray:
    """``(6,) float64``: ``d pair_weights / d log a_axis`` at ``a = 1`` (1 - [i = axis] - [k = axis])."""
    if axis not in (0, 1, 2):
        raise ValueError(f"axis must be 0, 1 or 2, got {axis!r}")
    return np.array([1.0 - (i == axis) - (k == axis) for i, k in PAIRS])


def sensitivities(pair_stiffness: np.ndarray, eigenvalues: np.ndarray) -> np.ndarray:
    """The dimensionless sensitivity matrices ``H_i`` of the module docstring.

    Parameters
    ----------
    pair_stiffness : (6, k, k) float64
        ``Phi^T S_ik Phi`` in :data:`PAIRS` order, ``Phi`` the mass-normalized modes.
    eigenvalues : (k,) float64
        Their eigenvalues (``omega^2``), all > 0.

    Returns
    -------
    (3, k, k) float64, symmetric per axis.

    Raises
    ------
    ValueError
        On shapes that do not fit, or non-positive eigenvalues.
    """
    s = np.asarray(pair_stiffness, dtype=np.float64)
    lam = np.asarray(eigenvalues, dtype=np.float64)
    if lam.ndim != 1 or s.shape != (len(PAIRS), lam.size, lam.size):
        raise ValueError(f"pair_stiffness must be (6, k, k) with k = {lam.size}, got shape {s.shape}")
    if not np.all(lam > 0.0):
        raise ValueError("eigenvalues must be > 0")
    root = np.sqrt(lam)
    out = np.empty((3, lam.size, lam.size))
    for axis in range(3):
        g = np.tensordot(log_derivative_weights(axis), s, axes=1) - np.diag(lam)
        g = (g + g.T) * 0.5
        out[axis] = g / root[:, None] / root[None, :]
    return out


def check_sensitivities(h: np.ndarray, k: int) -> np.ndarray:
    """``(3, k, k) float64`` sensitivities, finite; ValueError naming the shape otherwise."""
    arr = np.asarray(h, dtype=np.float64)
    if arr.shape != (3, k, k) or not np.all(np.isfinite(arr)):
        raise ValueError(f"sensitivities must be finite (3, {k}, {k}), got shape {arr.shape}")
    return arr


def stretched_spectrum(eigenvalues: np.ndarray, h: np.ndarray, a: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues and mode mixing of the entry stretched by ``diag(a)``.

    Parameters
    ----------
    eigenvalues : (k,) float64
        The entry's ``omega^2``, ascending, > 0.
    h : (3, k, k) float64
        Sensitivities (:func:`sensitivities`).
    a : (3,) float64
        Axis stretch factors; ``det = 1`` keeps the modes mass-orthonormal.

    Returns
    -------
    eigenvalues : (k,) float64
        ``omega^2`` of the stretched body, ascending.
    mixing : (k, k) float64
        Orthogonal; stretched mode ``j`` is ``sum_b mixing[b, j] phi_b``.
    """
    lam = np.asarray(eigenvalues, dtype=np.float64)
    if lam.ndim != 1 or not np.all(lam > 0.0):
        raise ValueError(f"eigenvalues must be (k,) and > 0, got shape {lam.shape}")
    hh = check_sensitivities(h, lam.size)
    s = check_stretch(a)
    log_a = np.log(s)
    mat = np.diag(np.log(lam)) + np.tensordot(log_a, hh, axes=1)
    vals, mixing = np.linalg.eigh((mat + mat.T) * 0.5)
    return np.exp(vals), mixing


def volume_kept_stretch(entry_second_moments: ArrayLike, query_second_moments: ArrayLike) -> np.ndarray:
    """The axis stretch that maps the entry's second moments onto the query's, up to scale.

    Both solids are normalized (volume 1, principal axes), so the residual map
    is diagonal. Stretching by ``A`` with ``det A = 1`` turns the second
    moments ``c_i`` into ``a_i^2 c_i``; the ``a`` returned makes them
    proportional to the query's, ``a_i = sqrt(r_i) / (r_0 r_1 r_2)^(1/6)`` with
    ``r_i = q_i / c_i``. (Matching them exactly would change the volume; the
    query's own mass properties are carried separately.)

    Parameters
    ----------
    entry_second_moments, query_second_moments : (3,) float64
        Diagonal second moments ``int x_i^2 dV`` in the shared principal frame, > 0.

    Returns
    -------
    (3,) float64, product 1.
    """
    c = np.asarray(entry_second_moments, dtype=np.float64)
    q = np.asarray(query_second_moments, dtype=np.float64)
    if c.shape != (3,) or q.shape != (3,) or not (np.all(c > 0) and np.all(q > 0)):
        raise ValueError(f"second moments must be (3,) and > 0, got {c!r} and {q!r}")
    r = q / c
    return np.sqrt(r) / math.pow(float(np.prod(r)), 1.0 / 6.0)


def second_moment_tensor(inertia: np.ndarray) -> np.ndarray:
    """``(3, 3) float64`` second moments ``int x x^T dV`` about the centre, from an inertia tensor.

    ``J = tr(C) I - C`` gives ``C = tr(J) / 2 I - J``.
    """
    j = np.asarray(inertia, dtype=np.float64)
    if j.shape != (3, 3):
        raise ValueError(f"inertia must be (3, 3), got shape {j.shape}")
    return 0.5 * float(np.trace(j)) * np.eye(3) - j


def inertia_tensor(second: np.ndarray) -> np.ndarray:
    """``(3, 3) float64`` inertia tensor ``tr(C) I - C`` of second moments ``C``."""
    c = np.asarray(second, dtype=np.float64)
    return float(np.trace(c)) * np.eye(3) - c


def stretch_inertia(inertia: np.ndarray, a: ArrayLike) -> np.ndarray:
    """The inertia tensor of a body stretched by ``diag(a)`` with ``det = 1`` (second moments ``A C A``)."""
    s = check_stretch(a)
    return inertia_tensor(second_moment_tensor(inertia) * s[:, None] * s[None, :])


def stretch_magnitude(a: ArrayLike) -> float:
    """``max_i |log a_i|``: 0 for no stretch; log(1.2) = 0.18 for a 20 % stretch."""
    return float(np.max(np.abs(np.log(check_stretch(a)))))
