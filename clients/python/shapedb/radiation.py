"""Sound radiated by each vibration mode: compact-source (monopole + dipole) far field.

Convention: phasors ``e^{i w t}``; a mode vibrating with unit modal amplitude,
``q(t) = e^{i w t}``, moves the surface by ``phi`` and its normal velocity is
``v_n = i w (phi . n)``. Per triangle ``t`` (area ``A_t``, outward unit normal
``n_t``, centroid ``y_t`` relative to the centre ``c``), ``(phi . n)_t`` is the
mean of its three corners' ``phi`` dotted with ``n_t``. Then

* monopole (volume velocity) ``Q = i w sum_t A_t (phi . n)_t`` [m^3/s],
* dipole ``D = gamma i w sum_t A_t y_t (phi . n)_t`` [m^4/s],
* far field ``p(r) = i w rho0 e^{-ikr} / (4 pi r) [Q + i k r_hat . D]``, ``k = w / c``,
* time-averaged radiated power of that field (``|p|^2 / (2 rho0 c)`` over a sphere; the
  cross term integrates to zero): ``W = rho0 c k^2 / (8 pi) (|Q|^2 + k^2 |D|^2 / 3)`` [W].

The frequency-independent parts, ``sum A (phi . n)``, ``sum A y (phi . n)`` and
``sum A (phi . n)^2`` (:class:`RadiationMoments`), are computed once per body
(:func:`radiation_moments`); :func:`radiation` turns them into the above at any
frequencies.

This is the expansion of the single-layer (volume-velocity) integral
``i w rho0 / (4 pi) int v_n e^{-ik|x-y|} / |x-y| dS`` to first order in ``k y``.
It leaves out the surface-pressure (double-layer) term, which adds to the dipole:
for a rigid sphere oscillating with velocity U the true far-field dipole is
``(1 + C_a) V U`` with the added-mass coefficient ``C_a = 1/2``, while
``sum A y (U . n) = V U``. ``gamma`` (:data:`DIPOLE_FACTOR`, default 1.5) is that
factor ``1 + C_a`` of a sphere: exact for the sphere's small-ka limit, an
approximation for other shapes (``C_a`` is 0 to about 1 for compact bodies
moving along or across their long axis).

Validity: ``ka <~ 1`` with ``a`` the radius of the sphere about the centre that
encloses the surface. A mode with ``ka > ka_max`` (:data:`KA_MAX`) is flagged
(``compact`` False) and its power is the radiation-efficiency-1 value
``W_cap = rho0 c sum_t A_t |v_n,t|^2 / 2`` (the plate and large-ka limit: a
pulsating sphere's exact power tends to it, and a plate above its coincidence
frequency radiates about that). For compact modes the power is
``min(W, W_cap)``. The listener pressure (:meth:`ModalRadiation.pressure`) is the
far field above scaled to that power; beyond ``ka_max`` it is omnidirectional.

All results are for unit modal amplitude; mode shapes are mass-normalized, so a
modal amplitude ``q`` (in m kg^1/2) scales pressures by ``q`` and powers by ``|q|^2``.
Pressures are given in retarded time (the common delay ``r / c`` is left out).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from shapedb.errors import SoundInputError
from shapedb.link import link_points

if TYPE_CHECKING:
    from shapedb.payload import Physics

RHO_AIR = 1.204
"""Density of air at 20 degC, 1 atm, in kg/m^3."""

C_AIR = 343.0
"""Speed of sound in air at 20 degC, in m/s."""

KA_MAX = 1.0
"""Modes with k a above this are outside the compact-source approximation (flagged, power capped)."""

DIPOLE_FACTOR = 1.5
"""gamma = 1 + C_a, the rigid sphere's added-mass factor multiplying the volume-velocity dipole."""


def check_array(value: ArrayLike, name: str, shape: tuple, dtype: type = np.float64) -> np.ndarray:
    """``value`` as a C-contiguous array of ``dtype`` and ``shape`` (None: any size), all finite.

    Raises
    ------
    SoundInputError naming ``name`` on a wrong dtype kind, shape or a non-finite value.
    """
    arr = np.asarray(value)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise SoundInputError(f"{name} must be numeric, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.complexfloating) and not np.issubdtype(dtype, np.complexfloating):
        raise SoundInputError(f"{name} must be real, got dtype {arr.dtype}")
    if arr.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, arr.shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise SoundInputError(f"{name} must have shape {want}, got {arr.shape}")
    if np.issubdtype(dtype, np.integer):
        if not np.issubdtype(arr.dtype, np.integer):
            raise SoundInputError(f"{name} must be integer, got dtype {arr.dtype}")
        return np.ascontiguousarray(arr, dtype=dtype)
    arr = np.ascontiguousarray(arr, dtype=dtype)
    if not np.all(np.isfinite(arr)):
        raise SoundInputError(f"{name} must be finite")
    return arr


def check_positive(value: object, name: str, allow_zero: bool = False) -> float:
    """``value`` as a finite float > 0 (>= 0 with ``allow_zero``), else :class:`SoundInputError`."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise SoundInputError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not np.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        raise SoundInputError(f"{name} must be finite and {'>=' if allow_zero else '>'} 0, got {value!r}")
    return v


def triangle_geometry(vertices: ArrayLike, faces: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Areas, outward unit normals and centroids of a closed triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int, consistently oriented; if the enclosed signed volume is negative
        (inward winding) every normal is flipped so that they point out.

    Returns
    -------
    areas (m,) float64, normals (m, 3) float64, centroids (m, 3) float64
    """
    v = check_array(vertices, "vertices", (None, 3))
    f = check_array(faces, "faces", (None, 3), np.int64)
    if len(f) == 0 or f.min() < 0 or f.max() >= len(v):
        raise SoundInputError(f"faces must index the {len(v)} vertices (and be non-empty)")
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(b - a, c - a)
    twice = np.linalg.norm(cross, axis=1)
    if np.any(twice <= 0.0):
        raise SoundInputError("faces contain zero-area triangles")
    normals = cross / twice[:, None]
    if np.einsum("ij,ij->", a, cross) < 0.0:  # 6 x the signed volume
        normals = -normals
    return 0.5 * twice, normals, (a + b + c) / 3.0


def surface_mode_shapes(surface_vertices: ArrayLike, tet_vertices: ArrayLike, tets: ArrayLike,
                        mode_shapes: ArrayLike, link: tuple[ArrayLike, ArrayLike] | None = None) -> np.ndarray:
    """Mode shapes at the surface vertices through the barycentric link (:func:`shapedb.link.link_points`).

    Parameters
    ----------
    surface_vertices : (n, 3) float64, in the tet mesh's frame
    tet_vertices : (p, 3) float64; tets : (q, 4) int
    mode_shapes : (k, p, 3) float, at the tet vertices
    link : optional precomputed link of the surface vertices, (tet index (n,) int, weights (n, 4)
        float), as :func:`shapedb.link.link_points` returns it; barycentric weights do not change
        under affine maps, so a link computed once in any frame holds in every other

    Returns
    -------
    (k, n, 3) float64, each mode's field linear on its tet, evaluated at the surface vertices
    """
    shapes = check_array(mode_shapes, "mode_shapes", (None, None, 3))
    tv = check_array(tet_vertices, "tet_vertices", (shapes.shape[1], 3))
    tt = check_array(tets, "tets", (None, 4), np.int64)
    sv = check_array(surface_vertices, "surface_vertices", (None, 3))
    if len(tt) == 0 or tt.min() < 0 or tt.max() >= len(tv):
        raise SoundInputError(f"tets must index the {len(tv)} tet vertices (and be non-empty)")
    if link is None:
        index, weights, _ = link_points(sv, tv, tt)
    else:
        index = check_array(link[0], "link index", (len(sv),), np.int64)
        weights = check_array(link[1], "link weights", (len(sv), 4))
        if len(index) and (index.min() < 0 or index.max() >= len(tt)):
            raise SoundInputError(f"link index must index the {len(tt)} tets")
    corners = tt[index]  # (n, 4)
    return np.einsum("knca,nc->kna", shapes[:, corners], weights)


@dataclass(frozen=True)
class RadiationMoments:
    """The frequency-independent surface integrals of k modes (unit modal amplitude).

    flux (k,) float64, ``sum_t A_t (phi . n)_t`` in m^3 (the volume change: Q = i w flux)
    first (k, 3) float64, ``sum_t A_t (y_t - c) (phi . n)_t`` in m^4 (D = gamma i w first)
    square (k,) float64, ``sum_t A_t (phi . n)_t^2`` in m^4 (W_cap = rho0 c w^2 square / 2)
    center (3,) float64, c; radius float, a = max |vertex - c| in m

    Mass-normalized shapes scale as ``rho^-1/2`` with the density, so a change of material scales
    ``flux`` and ``first`` by ``sqrt(rho / rho')`` and ``square`` by ``rho / rho'`` (:meth:`scaled`).
    """

    flux: np.ndarray
    first: np.ndarray
    square: np.ndarray
    center: np.ndarray
    radius: float

    def scaled(self, amplitude: float) -> RadiationMoments:
        """The moments of the modes multiplied by ``amplitude`` (float)."""
        a = float(amplitude)
        return RadiationMoments(self.flux * a, self.first * a, self.square * a * a, self.center, self.radius)

    def subset(self, n_modes: int) -> RadiationMoments:
        """The moments of the first ``n_modes`` modes."""
        return RadiationMoments(self.flux[:n_modes], self.first[:n_modes], self.square[:n_modes],
                                self.center, self.radius)

    def similarity(self, rotation: ArrayLike, length: float, density_ratio: float,
                   center: ArrayLike) -> RadiationMoments:
        """The moments of the same modes after the map ``x' = L x R + t`` (row vectors) of
        :meth:`shapedb.payload.Physics.in_query_frame`, at ``density_ratio`` = rho' / rho.

        Areas scale as ``L^2``, normals and offsets turn with ``R`` (offsets also scale by ``L``),
        and the mass-normalized shapes become ``(phi R) / sqrt(ratio L^3)``, so
        ``(phi . n)' = (phi . n) / sqrt(ratio L^3)`` and

        * ``flux' = flux sqrt(L / ratio)``,
        * ``first' = (first R) L^(3/2) / sqrt(ratio)``,
        * ``square' = square / (ratio L)``,
        * ``radius' = radius L``, ``center'`` = the mapped centre.

        Parameters
        ----------
        rotation : (3, 3) float64, R (proper rotation; rows map as ``x @ R``)
        length : float > 0, L; density_ratio : float > 0
        center : (3,) float64, the mapped centre
        """
        R = np.asarray(rotation, dtype=np.float64)
        L, ratio = float(length), float(density_ratio)
        return RadiationMoments(flux=self.flux * np.sqrt(L / ratio), first=(self.first @ R) * L**1.5 / np.sqrt(ratio),
                                square=self.square / (ratio * L), center=np.asarray(center, dtype=np.float64),
                                radius=self.radius * L)


def radiation_moments(vertices: ArrayLike, faces: ArrayLike, displacement: ArrayLike,
                      center: ArrayLike) -> RadiationMoments:
    """The surface integrals of every mode (vectorized over modes).

    Parameters
    ----------
    vertices : (n, 3) float64, faces : (m, 3) int; a closed, consistently oriented surface
    displacement : (k, n, 3) float64, each mode's shape at the vertices (unit modal amplitude)
    center : (3,) float64, the origin of the dipole moments (the body's centre of mass)

    Returns
    -------
    RadiationMoments
    """
    areas, normals, centroids = triangle_geometry(vertices, faces)
    f = np.asarray(faces, dtype=np.int64)
    v = np.asarray(vertices, dtype=np.float64)
    disp = check_array(displacement, "displacement", (None, len(v), 3))
    ctr = check_array(center, "center", (3,))
    phin = np.einsum("kma,ma->km", disp[:, f].mean(axis=2), normals)  # (k, m): (phi . n)_t
    flux = phin * areas
    return RadiationMoments(flux=flux.sum(axis=1), first=flux @ (centroids - ctr), square=phin**2 @ areas,
                            center=ctr, radius=float(np.max(np.linalg.norm(v - ctr, axis=1))))


def physics_moments(physics: Physics, n_modes: int | None = None,
                    link: tuple[ArrayLike, ArrayLike] | None = None) -> RadiationMoments:
    """:func:`radiation_moments` of a Physics' modes (the first ``n_modes``, default all) on its surface,
    about its centre: the mode shapes are carried to the surface vertices by :func:`surface_mode_shapes`
    through ``link``, by default the physics' stored ``surface_link`` (payload format 3), else a link
    computed here (surface vertices against the tets: the costly part)."""
    if link is None:
        link = physics.surface_link
    shapes = np.asarray(physics.mode_shapes[:n_modes], dtype=np.float64)
    surface = surface_mode_shapes(physics.surface_vertices, physics.tet_vertices, physics.tets, shapes, link)
    return radiation_moments(physics.surface_vertices, physics.surface_faces, surface, physics.center)


@dataclass(frozen=True)
class ModalRadiation:
    """The radiation of k modes, for unit modal amplitude.

    omega (k,) float64 rad/s; wavenumber (k,) float64 1/m; ka (k,) float64
    monopole (k,) complex128, Q in m^3/s; dipole (k, 3) complex128, D = gamma i w sum A y (phi.n), m^4/s
    power (k,) float64 W, the power used (see the module docstring)
    power_multipole (k,) float64 W, rho0 c k^2/(8 pi) (|Q|^2 + k^2 |D|^2 / 3)
    power_cap (k,) float64 W, rho0 c sum A |v_n|^2 / 2
    compact (k,) bool, ka <= ka_max
    center (3,) float64; radius float, a; rho0, c floats
    """

    omega: np.ndarray
    wavenumber: np.ndarray
    ka: np.ndarray
    monopole: np.ndarray
    dipole: np.ndarray
    power: np.ndarray
    power_multipole: np.ndarray
    power_cap: np.ndarray
    compact: np.ndarray
    center: np.ndarray
    radius: float
    rho0: float
    c: float

    def pressure(self, listener: ArrayLike) -> np.ndarray:
        """Far-field pressure phasor (Pa, retarded time) at ``listener`` for unit modal amplitude.

        Parameters
        ----------
        listener : (3,) float64, a point farther from :attr:`center` than :attr:`radius`

        Returns
        -------
        (k,) complex128: ``i w rho0 / (4 pi r) [Q + i k r_hat . D]`` scaled by
        ``sqrt(power / power_multipole)``; for non-compact modes an omnidirectional field of
        amplitude ``sqrt(rho0 c power / (2 pi)) / r`` with the multipole's phase there.
        """
        x = check_array(listener, "listener", (3,)) - self.center
        r = float(np.linalg.norm(x))
        if not r > self.radius:
            raise SoundInputError(f"the listener must lie outside the body's bounding sphere (radius "
                                  f"{self.radius:g} about the centre), got distance {r:g}")
        rhat = x / r
        moment = self.monopole + 1j * self.wavenumber * (self.dipole @ rhat)
        p = 1j * self.omega * self.rho0 / (4 * np.pi * r) * moment
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(self.power_multipole > 0, np.sqrt(self.power / self.power_multipole), 0.0)
            mag = np.abs(p)
            phase = np.where(mag > 0, p / np.where(mag > 0, mag, 1.0), 1j)
        omni = np.sqrt(self.rho0 * self.c * self.power / (2 * np.pi)) / r * phase
        return np.where(self.compact, p * scale, omni)


def radiation(moments: RadiationMoments, omega: ArrayLike, rho0: float = RHO_AIR, c: float = C_AIR,
              dipole_factor: float = DIPOLE_FACTOR, ka_max: float = KA_MAX) -> ModalRadiation:
    """Monopole, dipole and radiated power of every mode at its angular frequency (vectorized).

    Parameters
    ----------
    moments : RadiationMoments of k modes (:func:`radiation_moments`)
    omega : (k,) float64, angular frequencies in rad/s, > 0
    rho0, c : air density (kg/m^3) and speed of sound (m/s)
    dipole_factor : gamma >= 0 (:data:`DIPOLE_FACTOR`)
    ka_max : the compactness limit (:data:`KA_MAX`)

    Returns
    -------
    ModalRadiation
    """
    w = check_array(omega, "omega", (len(moments.flux),))
    if np.any(w <= 0):
        raise SoundInputError("omega must be > 0")
    rho0, c = check_positive(rho0, "rho0"), check_positive(c, "c")
    gamma = check_positive(dipole_factor, "dipole_factor", allow_zero=True)
    ka_max = check_positive(ka_max, "ka_max")
    q = 1j * w * moments.flux
    d = gamma * 1j * w[:, None] * moments.first
    k = w / c
    ka = k * moments.radius
    p_mp = rho0 * c * k**2 / (8 * np.pi) * (np.abs(q) ** 2 + k**2 * np.sum(np.abs(d) ** 2, axis=1) / 3.0)
    p_cap = 0.5 * rho0 * c * w**2 * moments.square
    compact = ka <= ka_max
    power = np.where(compact, np.minimum(p_mp, p_cap), p_cap)
    return ModalRadiation(omega=w, wavenumber=k, ka=ka, monopole=q, dipole=d, power=power,
                          power_multipole=p_mp, power_cap=p_cap, compact=compact, center=moments.center,
                          radius=moments.radius, rho0=rho0, c=c)
