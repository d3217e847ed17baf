"""Modal superposition of small deformations (paper, sections 5 and 6, figure 10).

The elastic modes phi_i (mass-normalized, phi^T M phi = I) decouple the
linear dynamics into one damped oscillator per mode:

    q_i'' + 2 zeta_i w_i q_i' + w_i^2 q_i = g_i(t),   g_i = sum_c phi_i(x_c) . f_c(t)

where f_c is a force applied at the point x_c and phi_i(x_c) is interpolated
from the tetrahedral mesh's nodes through the barycentric link (eq. 7). The
displacement of a linked point is u(x) = sum_k w_k sum_i q_i phi_i(node_k).

:class:`ModalOscillators` integrates the oscillators *exactly* for a force
held constant over each step (zero-order hold): the state transition of the
damped oscillator is applied in closed form, so the scheme is unconditionally
stable and has no numerical damping whatever the step (a 5 kHz mode and a
1/240 s rigid step are fine). An instantaneous impulse J changes the modal
velocities by phi(x_c) . J (unit modal masses).
"""

from __future__ import annotations

import numpy as np

from shapedb.link import link_points


class ModalOscillators:
    """Independent underdamped oscillators, one per mode, integrated exactly.

    Parameters
    ----------
    omega : (k,) float, angular frequencies w_i > 0 [rad/s]
    zeta : float or (k,) float, damping ratios, 0 <= zeta < 1

    Attributes
    ----------
    q, v : (k,) float64, modal coordinates and their rates
    t : float, time integrated so far [s]
    """

    def __init__(self, omega, zeta):
        self.omega = np.asarray(omega, dtype=np.float64).reshape(-1)
        self.zeta = np.broadcast_to(np.asarray(zeta, dtype=np.float64), self.omega.shape).copy()
        if not np.all(np.isfinite(self.omega)) or np.any(self.omega <= 0):
            raise ValueError("every angular frequency must be finite and > 0")
        if np.any(self.zeta < 0) or np.any(self.zeta >= 1):
            raise ValueError("damping ratios must lie in [0, 1) (underdamped)")
        self.q = np.zeros_like(self.omega)
        self.v = np.zeros_like(self.omega)
        self.t = 0.0
        self._cache = {}

    def _transition(self, dt):
        """(a, b, c, d) with q' = a q + b v, v' = c q + d v: the free motion over dt."""
        hit = self._cache.get(dt)
        if hit is not None:
            return hit
        w, z = self.omega, self.zeta
        wd = w * np.sqrt(1.0 - z * z)
        e = np.exp(-z * w * dt)
        cs, sn = np.cos(wd * dt), np.sin(wd * dt)
        a = e * (cs + z * w / wd * sn)
        b = e * sn / wd
        c = -e * w * w / wd * sn
        d = e * (cs - z * w / wd * sn)
        out = (a, b, c, d)
        if len(self._cache) < 64:
            self._cache[dt] = out
        return out

    def step(self, dt, force=None):
        """Advance by dt [s] under the generalized force ``force`` (k,) held constant (or none)."""
        dt = float(dt)
        if not dt >= 0:
            raise ValueError(f"dt must be >= 0, got {dt}")
        a, b, c, d = self._transition(dt)
        # Constant force: the motion about the static equilibrium q* = g / w^2 is free.
        qs = 0.0 if force is None else np.asarray(force, dtype=np.float64) / self.omega**2
        x = self.q - qs
        self.q, self.v = a * x + b * self.v + qs, c * x + d * self.v
        self.t += dt

    def impulse(self, generalized_impulse):
        """Apply an instantaneous generalized impulse (k,): v += J (unit modal masses)."""
        self.v = self.v + np.asarray(generalized_impulse, dtype=np.float64)

    def energy(self):
        """Mechanical energy of every mode (k,) [J]: (v^2 + w^2 q^2) / 2."""
        return 0.5 * (self.v**2 + (self.omega * self.q) ** 2)


def elastic_omega(frequencies_hz):
    """Angular frequencies (k,) [rad/s] of frequencies in Hz."""
    return 2.0 * np.pi * np.asarray(frequencies_hz, dtype=np.float64)


class LinkedModes:
    """Mode shapes interpolated at fixed points through the barycentric link (eq. 7).

    Parameters
    ----------
    points : (s, 3) float, in the frame of the tet mesh (e.g. the query frame)
    tet_vertices : (p, 3), tets : (q, 4), mode_shapes : (k, p, 3), same frame

    Attributes
    ----------
    shapes : (k, s, 3) float64, phi_i at each point
    inside : (s,) bool, whether each point lies in a tetrahedron (else: nearest tet, clamped)
    """

    def __init__(self, points, tet_vertices, tets, mode_shapes):
        self.shapes, self.inside = modes_at(points, tet_vertices, tets, mode_shapes)

    def displacement(self, q):
        """Displacements (s, 3) of the points for modal coordinates q (k,)."""
        return np.einsum("k,ksd->sd", np.asarray(q, dtype=np.float64), self.shapes)


def modes_at(points, tet_vertices, tets, mode_shapes):
    """phi_i at arbitrary points (k, s, 3) and whether each is inside the tet mesh (s,).

    Each point's mode values are the barycentric blend of its tetrahedron's four
    nodes (:func:`shapedb.link.link_points`).
    """
    pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
    tt = np.asarray(tets, dtype=np.int64)
    idx, w, inside = link_points(pts, tet_vertices, tt)
    phi = np.asarray(mode_shapes, dtype=np.float64)
    nodes = tt[idx]  # (s, 4)
    return np.einsum("sj,ksjd->ksd", w, phi[:, nodes, :]), inside


def generalized_force(phi_at_points, forces):
    """Generalized force (k,) of point forces: sum_c phi_i(x_c) . f_c.

    phi_at_points : (k, c, 3); forces : (c, 3) in the same frame.
    """
    return np.einsum("kcd,cd->k", np.asarray(phi_at_points), np.asarray(forces, dtype=np.float64))
