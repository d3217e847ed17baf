"""Independent references for the modal tests: closed forms and converged 1D models.

Nothing here uses the builder's code: the 3D finite-element results are judged
against these.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

SPHERE_TORSIONAL_L2_ETA = 2.5011
"""Free elastic sphere, lowest torsional mode (l = 2, n = 0): omega R / c_s (5-fold degenerate)."""

LEISSA_FREE_SQUARE = (13.468, 19.596, 24.270, 34.801, 34.801)
"""Free square Kirchhoff plate, nu = 0.3: omega a^2 sqrt(rho h / D) of the five lowest modes
(Leissa, Vibration of Plates, NASA SP-160, 1969, table 4.66)."""


def cowper_square_kappa(nu: float) -> float:
    """Cowper's shear coefficient of a rectangular section, 10 (1 + nu) / (12 + 11 nu)."""
    return 10.0 * (1.0 + nu) / (12.0 + 11.0 * nu)


def timoshenko_free_free(length: float, side: float, young: float, nu: float, density: float,
                         n_modes: int = 3, n_elements: int = 2000) -> np.ndarray:
    """Bending frequencies (Hz) of a free-free Timoshenko beam of square section.

    A 1D finite-element model with linear elements for the deflection ``w``
    and the section rotation ``theta``, the shear term integrated at one point
    (which removes shear locking; the error is O(h^2)), and consistent
    translational and rotary inertia. With the default 2000 elements the
    frequencies are converged to about 1e-6 relative (halving the elements
    changes the third one by less than 1e-5).

    Parameters
    ----------
    length, side : float
        Beam length and the side of its square section (m).
    young, nu, density : float
        Material.
    n_modes : int
        Elastic bending modes returned (the two rigid modes are dropped).

    Returns
    -------
    (n_modes,) float64, ascending.
    """
    area, inertia = side * side, side**4 / 12.0
    shear = young / (2.0 * (1.0 + nu))
    kga, ei = cowper_square_kappa(nu) * shear * area, young * inertia
    h = length / n_elements
    # DOFs per node: (w, theta). Element matrices for nodes (a, b).
    kb = ei / h * np.array([[0, 0, 0, 0], [0, 1, 0, -1], [0, 0, 0, 0], [0, -1, 0, 1]], dtype=float)
    # Shear strain (w' - theta) at the midpoint: B = [-1/h, -1/2, 1/h, -1/2].
    bs = np.array([-1.0 / h, -0.5, 1.0 / h, -0.5])
    ke = kb + kga * h * np.outer(bs, bs)
    lin = h / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])
    me = np.zeros((4, 4))
    me[np.ix_([0, 2], [0, 2])] = density * area * lin
    me[np.ix_([1, 3], [1, 3])] = density * inertia * lin
    dofs = 2 * np.arange(n_elements)[:, None] + np.arange(4)[None, :]
    rows = np.repeat(dofs, 4, axis=1).ravel()
    cols = np.tile(dofs, (1, 4)).ravel()
    n = 2 * (n_elements + 1)
    k = scipy.sparse.csc_matrix((np.tile(ke.ravel(), n_elements), (rows, cols)), shape=(n, n))
    m = scipy.sparse.csc_matrix((np.tile(me.ravel(), n_elements), (rows, cols)), shape=(n, n))
    sigma = -1e-3 * ei / (density * area * length**4)
    vals = scipy.sparse.linalg.eigsh(k, k=n_modes + 2, M=m, sigma=sigma, which="LM",
                                     v0=np.ones(n), tol=1e-12)[0]
    vals = np.sort(vals)[2:]
    return np.sqrt(vals) / (2.0 * math.pi)
