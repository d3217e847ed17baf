"""Normalization: scale, centre, principal axes and admissible frames.

Implements ``docs/descriptors.md``, section 3, including the two rules the
paper leaves open: axis signs (3a) and equal principal moments (3b).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from shapedb.geometry import tolerances as tol

if TYPE_CHECKING:
    from shapedb.geometry.mass import MassProperties

FLIPS = np.array([(1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)], dtype=np.float64)


@dataclass(frozen=True)
class Normalization:
    """Where the normalized frame is.

    scale : float, s = V^(-1/3)
    center : (3,) float64
    moments : (3,) float64, principal moments of the unit-volume solid, ascending
    rotations : (f, 3, 3) float64, admissible frames (rows = axes), canonical first
    degenerate : str, "none", "xy", "yz" or "xyz"
    """

    scale: float
    center: np.ndarray
    moments: np.ndarray
    rotations: np.ndarray
    degenerate: str

    def transform(self, i: int = 0) -> np.ndarray:
        """T (4, 4) float64 of frame i: query frame -> normalized frame."""
        return make_transform(self.rotations[i], self.scale, self.center)


def make_transform(rotation: np.ndarray, scale: float, center: np.ndarray) -> np.ndarray:
    """T = [[s R, -s R c], [0, 1]] as (4, 4) float64, from R (3, 3) float64, s and c (3,) float64."""
    t = np.eye(4)
    t[:3, :3] = scale * rotation
    t[:3, 3] = -scale * (rotation @ center)
    return t


def invert_transform(t: np.ndarray) -> np.ndarray:
    """Inverse of a similarity T = [[s R, b], [0, 1]] ((4, 4) float64), as (4, 4) float64.

    The arithmetic is fixed, element by element and left to right (no BLAS
    product, whose order and fused multiply-adds vary): with ``sr = T[:3, :3]``
    and ``b = T[:3, 3]``, ``s2 = (a*a + b*b) + c*c`` over row 0 of ``sr``,
    ``inv[:3, :3] = sr.T / s2`` and
    ``inv[:3, 3] = -((sr[0] b0 + sr[1] b1) + sr[2] b2) / s2``. The C client
    (``shapedb_invert_transform``) and the service's compiled match path
    compute the same operations, so all three agree bit for bit.
    """
    sr = t[:3, :3]
    a, b, c = sr[0].tolist()
    s2 = a * a + b * b + c * c
    v = t[:3, 3]
    inv = np.zeros((4, 4))
    inv[3, 3] = 1.0
    np.divide(sr.T, s2, out=inv[:3, :3])
    inv[:3, 3] = -(sr[0] * v[0] + sr[1] * v[1] + sr[2] * v[2]) / s2
    return inv


def similarity_mask(ts: ArrayLike) -> np.ndarray:
    """Which of the transforms ``ts`` ((n, 4, 4) float64, finite) are similarities, as (n,) bool.

    ``T = [[M, b], [0, 0, 0, 1]]`` is one when its last row is exactly
    ``0 0 0 1`` and the rows of ``M`` are orthogonal and of equal squared
    norm: with ``s2 = (M00*M00 + M01*M01) + M02*M02`` (as in
    :func:`invert_transform`) and ``g_ij = (Mi0*Mj0 + Mi1*Mj1) + Mi2*Mj2``,
    ``0 < s2 < inf`` and ``|g_ij - s2 [i == j]| <= SIMILARITY_TOL * s2`` for
    ``i <= j``. Element-wise IEEE operations in this order: the C client and
    the service's compiled match path decide the same.
    """
    ts = np.asarray(ts, dtype=np.float64)
    if ts.ndim != 3 or ts.shape[1:] != (4, 4):
        raise ValueError(f"transforms must be (n, 4, 4) float64, got shape {ts.shape}")
    # Python floats: the same IEEE operations as numpy's, at a tenth of the cost
    # for a few 4x4 matrices (every descriptor query decodes up to 16).
    out = np.zeros(len(ts), dtype=bool)
    for k, ((a0, a1, a2, _), (b0, b1, b2, _), (c0, c1, c2, _), last) in enumerate(ts.tolist()):
        s2 = a0 * a0 + a1 * a1 + a2 * a2
        limit = tol.SIMILARITY_TOL * s2
        out[k] = (0.0 < s2 < math.inf and last == [0.0, 0.0, 0.0, 1.0]
                  and abs(a0 * b0 + a1 * b1 + a2 * b2) <= limit and abs(a0 * c0 + a1 * c1 + a2 * c2) <= limit
                  and abs(b0 * b0 + b1 * b1 + b2 * b2 - s2) <= limit and abs(b0 * c0 + b1 * c1 + b2 * c2) <= limit
                  and abs(c0 * c0 + c1 * c1 + c2 * c2 - s2) <= limit)
    return out


def _skew(x, w):
    """Skewness per column of x (s, d) with weights w (s,)."""
    m2 = (w[:, None] * x * x).sum(axis=0)
    m3 = (w[:, None] * x * x * x).sum(axis=0)
    return m3 / np.maximum(m2, 1e-300) ** 1.5


def _signed_to(v, g):
    return -v if float(v @ g) < 0 else v


def _flip_frames(axes, q, w):
    """Admissible sign flips of non-degenerate axes (rows e1, e2, e3)."""
    k = _skew(q @ axes.T, w)
    kt = np.where(np.abs(k) >= tol.SKEW_TIE, k, 0.0)
    score = FLIPS @ kt
    best = float(score.max())
    canonical = int(np.argmax(score))
    others = [i for i in np.argsort(-score, kind="stable") if i != canonical]
    chosen = [canonical] + [i for i in others if score[i] >= best - 2.0 * tol.SKEW_AMBIGUOUS]
    return np.array([FLIPS[i][:, None] * axes for i in chosen])


def _plane_basis(u):
    g = np.array(tol.G1)
    if abs(float(g @ u)) > tol.G_PARALLEL:
        g = np.array(tol.G2)
    a0 = g - float(g @ u) * u
    a0 = a0 / np.linalg.norm(a0)
    return a0, np.cross(u, a0)


def _plane_rotations(u, a, b, q, w):
    """In-plane bases (a_j, b_j) fixed by the lowest strong harmonic."""
    z = (q @ a) + 1j * (q @ b)
    r = np.abs(z)
    order, theta0 = 1, 0.0
    zh = z ** tol.HARMONIC_ORDERS[0]
    rh = r ** tol.HARMONIC_ORDERS[0]
    for h in tol.HARMONIC_ORDERS:
        if h > tol.HARMONIC_ORDERS[0]:
            zh = zh * z
            rh = rh * r
        m = complex((w * zh).sum())
        strength = abs(m) / max(float((w * rh).sum()), 1e-300)
        if strength >= tol.HARMONIC_MIN:
            order, theta0 = h, float(np.angle(m)) / h
            break
    out = []
    for j in range(order):
        th = theta0 + 2.0 * np.pi * j / order
        c, s = np.cos(th), np.sin(th)
        out.append((c * a + s * b, -s * a + c * b))
    return out


def _degenerate_frames(u, plane, q, w, both_signs):
    """Frames for a degenerate plane with unique axis u (rows ordered by plane)."""
    a0, b0 = _plane_basis(u)
    k_u = float(_skew((q @ u)[:, None], w)[0])
    canonical = 1.0 if (k_u >= 0 or abs(k_u) < tol.SKEW_TIE) else -1.0
    sigmas = [canonical]
    if both_signs and abs(k_u) < tol.SKEW_AMBIGUOUS:
        sigmas.append(-canonical)
    frames = []
    for sigma in sigmas:
        us, bs = sigma * u, sigma * b0
        for a, b in _plane_rotations(us, a0, bs, q, w):
            frames.append(np.array([us, a, b]) if plane == "yz" else np.array([a, b, us]))
    return np.array(frames[: tol.MAX_FRAMES])


def normalize(mass: MassProperties, samples: np.ndarray, sample_weights: np.ndarray) -> Normalization:
    """Normalization of a solid, from its mass properties and its samples.

    Parameters
    ----------
    mass : MassProperties
    samples : (s, 3) float64
        Surface samples of grid N_REF, already mapped to q = s (p - c).
    sample_weights : (s,) float64

    Returns
    -------
    Normalization
    """
    scale = mass.volume ** (-1.0 / 3.0)
    jn = mass.inertia * scale**5
    moments, vecs = np.linalg.eigh(jn)
    g1 = np.array(tol.G1)
    e1 = _signed_to(vecs[:, 0], g1)
    e2 = _signed_to(vecs[:, 1], g1)
    e3 = np.cross(e1, e2)
    g12 = (moments[1] - moments[0]) / moments[2]
    g23 = (moments[2] - moments[1]) / moments[2]
    q, w = samples, sample_weights
    if g12 < tol.DEGENERATE_GAP and g23 < tol.DEGENERATE_GAP:
        radius = np.linalg.norm(q, axis=1)
        far = int(np.flatnonzero(radius >= radius.max() * (1.0 - tol.RADIUS_TIE))[0])
        u = q[far] / radius[far]
        rotations, degenerate = _degenerate_frames(u, "yz", q, w, both_signs=False), "xyz"
    elif g23 < tol.DEGENERATE_GAP:
        rotations, degenerate = _degenerate_frames(e1, "yz", q, w, both_signs=True), "yz"
    elif g12 < tol.DEGENERATE_GAP:
        rotations, degenerate = _degenerate_frames(_signed_to(vecs[:, 2], g1), "xy", q, w, both_signs=True), "xy"
    else:
        rotations, degenerate = _flip_frames(np.array([e1, e2, e3]), q, w), "none"
    return Normalization(float(scale), mass.center.copy(), moments.copy(), rotations, degenerate)
