"""Modal sound synthesis of impacts (numpy only).

An impact ``(x, J, t0)`` (a point of the body, an impulse vector in N s, a time in s)
kicks every mass-normalized mode ``m``: its velocity jumps by
``b_m = phi_m(x) . J`` (``phi_m(x)`` through the barycentric link of
:func:`shapedb.link.link_points`), so that with Rayleigh damping
(:class:`shapedb.materials.DampedMaterial`) it rings as

    q_m(t) = b_m / w_d e^{-sigma (t - t0)} sin(w_d (t - t0)),  t >= t0,

``sigma = xi w = alpha / 2 + beta w^2 / 2``, ``w_d = w sqrt(1 - xi^2)``. The
listener hears ``p(t) = sum_m Im[h_m z_m(t)]`` with ``z_m`` the complex modal
phasor (``q_m = Im z_m``) and ``h_m`` the mode's far-field pressure per unit
modal amplitude at the listener (:meth:`shapedb.radiation.ModalRadiation.pressure`;
retarded time, the common delay ``r / c`` left out). Impacts superpose linearly.

:func:`render` evolves the phasors block by block: within a block of at most
:data:`BLOCK` samples the samples are ``Im(w @ R)`` with a table
``R[m, i] = e^{s_m i / fs}`` (``s_m = -sigma_m + i w_d,m``, exponent bounded by the
block length), and between blocks and at impacts the state ``w`` is multiplied
by ``e^{s_m L / fs}`` and kicked. :func:`render_reference` evaluates the same
sum directly (per impact and mode, ``exp`` over every later sample).

Modes that do not ring (``xi >= 1``) or whose damped frequency is at or above
the Nyquist frequency are left out. Output samples are float64, in pascals.
"""

from __future__ import annotations

import math
import wave
from dataclasses import dataclass
from os import PathLike
from typing import BinaryIO

import numpy as np
from numpy.typing import ArrayLike

from shapedb.errors import SoundInputError
from shapedb.link import link_points
from shapedb.materials import DampedMaterial, Material, material_by_name, material_of
from shapedb.payload import Physics
from shapedb.radiation import (
    C_AIR,
    DIPOLE_FACTOR,
    RHO_AIR,
    ModalRadiation,
    RadiationMoments,
    check_array,
    check_positive,
    physics_moments,
    radiation,
)

DEFAULT_SAMPLE_RATE = 44100
"""Samples per second of :func:`render` unless told otherwise."""

BLOCK = 2048
"""Samples per block of the phasor table of :func:`render` (memory k x BLOCK complex)."""

MAX_SAMPLE_RATE = 768000
"""Largest sample rate accepted."""

DEFAULT_PEAK_DBFS = -1.0
"""The peak level :func:`write_wav` normalizes to, in dB relative to full scale."""

DEFAULT_DIRECTION = np.array([0.36, 0.48, 0.8])
"""The unit direction :func:`default_impact` strikes from (a fixed, generic direction)."""

LISTENER_RADII = 5.0
""":func:`default_listener` places the listener this many bounding radii from the centre."""


@dataclass(frozen=True)
class ModalSoundModel:
    """Everything an impact needs to become sound, per mode, in the physics' frame.

    tet_vertices (p, 3) float64, tets (q, 4) int64
    mode_shapes (k, p, 3) float64, mass-normalized for ``material``
    frequencies_hz (k,) float64, undamped, for ``material``
    omega (k,) float64 rad/s; damping_ratio (k,) float64; decay (k,) float64 1/s (sigma = xi w)
    omega_d (k,) float64 rad/s, damped (0 where xi >= 1)
    rings (k,) bool, xi < 1
    transfer (k,) complex128, listener pressure per unit modal amplitude (Pa / (m kg^1/2))
    material DampedMaterial; listener (3,) float64; radiation ModalRadiation
    """

    tet_vertices: np.ndarray
    tets: np.ndarray
    mode_shapes: np.ndarray
    frequencies_hz: np.ndarray
    omega: np.ndarray
    damping_ratio: np.ndarray
    decay: np.ndarray
    omega_d: np.ndarray
    rings: np.ndarray
    transfer: np.ndarray
    material: DampedMaterial
    listener: np.ndarray
    radiation: ModalRadiation


def physics_material(physics: Physics) -> Material:
    """The material the physics' frequencies and mode shapes are for.

    The payload's material (E, nu), at its density in the normalized frame and at
    ``physics.density`` in the query frame (:meth:`Physics.in_query_frame` rescales for it).
    """
    built = material_of(physics.material)
    if physics.frame == "query":
        return Material(built.name, built.young, built.poisson, float(physics.density))
    return built


def sound_model(physics: Physics, listener: ArrayLike, material: DampedMaterial | str = "steel",
                n_modes: int | None = None, moments: RadiationMoments | None = None, rho0: float = RHO_AIR,
                c: float = C_AIR, dipole_factor: float = DIPOLE_FACTOR) -> ModalSoundModel:
    """Per-mode damping, frequencies and listener transfer of a body made of ``material``.

    Parameters
    ----------
    physics : Physics (normalized or query frame); its frequencies and mass-normalized mode
        shapes are rescaled from :func:`physics_material` to ``material`` (exact for the same
        Poisson ratio, see :func:`shapedb.materials.rescale_frequencies`)
    listener : (3,) float64, in the physics' frame, outside the body's bounding sphere
    material : DampedMaterial or a name of :data:`shapedb.materials.MATERIALS`
    n_modes : the first ``n_modes`` modes (default all), >= 1
    moments : RadiationMoments of the physics' modes (for its material and frame, at least
        ``n_modes`` of them); default: the physics' own ``radiation_moments`` (a payload of format
        3 stores them, :meth:`Physics.in_query_frame` maps them), else computed by
        :func:`shapedb.radiation.physics_moments` (through the physics' ``surface_link`` when it has
        one, else a link of every surface vertex to the tets: the costly part of this function)
    rho0, c, dipole_factor : see :func:`shapedb.radiation.radiation`

    Returns
    -------
    ModalSoundModel

    Raises
    ------
    UnknownMaterialError for an unknown name, SoundInputError for a bad listener or n_modes.
    """
    mat = material_by_name(material) if isinstance(material, str) else material
    if not isinstance(mat, DampedMaterial):
        raise SoundInputError(f"material must be a DampedMaterial or a name, got {type(material).__name__}")
    k_all = len(physics.frequencies_hz)
    if n_modes is None:
        n_modes = k_all
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or not 1 <= n_modes <= k_all:
        raise SoundInputError(f"n_modes must be an integer in 1..{k_all}, got {n_modes!r}")
    built = physics_material(physics)
    ratio = math.sqrt(mat.specific_modulus / built.specific_modulus)
    freq = np.asarray(physics.frequencies_hz[:n_modes], dtype=np.float64) * ratio
    shapes = np.asarray(physics.mode_shapes[:n_modes], dtype=np.float64) * math.sqrt(built.density / mat.density)
    omega = 2.0 * np.pi * freq
    xi = mat.damping_ratio(omega)
    rings = xi < 1.0
    omega_d = np.where(rings, omega * np.sqrt(np.clip(1.0 - xi * xi, 0.0, None)), 0.0)
    if moments is None:
        moments = physics.radiation_moments
    if moments is None:
        moments = physics_moments(physics, n_modes)
    elif not isinstance(moments, RadiationMoments) or len(moments.flux) < n_modes:
        raise SoundInputError(f"moments must be RadiationMoments of at least {n_modes} modes")
    moments = moments.subset(n_modes).scaled(math.sqrt(built.density / mat.density))
    rad = radiation(moments, omega, rho0=rho0, c=c, dipole_factor=dipole_factor)
    return ModalSoundModel(
        tet_vertices=np.asarray(physics.tet_vertices, dtype=np.float64),
        tets=np.asarray(physics.tets, dtype=np.int64), mode_shapes=shapes, frequencies_hz=freq,
        omega=omega, damping_ratio=xi, decay=mat.decay_rate(omega), omega_d=omega_d, rings=rings,
        transfer=rad.pressure(listener), material=mat,
        listener=check_array(listener, "listener", (3,)), radiation=rad)


def modal_impulses(model: ModalSoundModel, points: ArrayLike, impulses: ArrayLike) -> np.ndarray:
    """Modal velocity jumps ``b[j, m] = phi_m(x_j) . J_j`` of s impacts.

    Parameters
    ----------
    points : (s, 3) float64, impact points in the model's frame (a point outside every tet
        takes the nearest tet, :func:`shapedb.link.link_points`)
    impulses : (s, 3) float64, impulse vectors in N s

    Returns
    -------
    (s, k) float64, in m kg^1/2 / s
    """
    x = check_array(points, "points", (None, 3))
    j = check_array(impulses, "impulses", (len(x), 3))
    if len(x) == 0:
        return np.zeros((0, len(model.omega)))
    index, weights, _ = link_points(x, model.tet_vertices, model.tets)
    at = np.einsum("ksca,sc->ksa", model.mode_shapes[:, model.tets[index]], weights)  # (k, s, 3)
    return np.einsum("ksa,sa->sk", at, j)


def vertex_normals(vertices: ArrayLike, faces: ArrayLike) -> np.ndarray:
    """Outward unit normals (n, 3) float64 at the vertices of a closed triangle mesh.

    Each is the area-weighted sum of its faces' normals, turned outward when the enclosed signed
    volume is negative; a vertex of no face (or whose faces cancel) gets a zero vector.
    """
    v = check_array(vertices, "vertices", (None, 3))
    f = check_array(faces, "faces", (None, 3), np.int64)
    if len(f) == 0 or f.min() < 0 or f.max() >= len(v):
        raise SoundInputError(f"faces must index the {len(v)} vertices (and be non-empty)")
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(b - a, c - a)  # twice the area times the normal
    if np.einsum("ij,ij->", a, cross) < 0.0:
        cross = -cross
    acc = np.zeros_like(v)
    for k in range(3):
        np.add.at(acc, f[:, k], cross)
    norm = np.linalg.norm(acc, axis=1)
    return np.divide(acc, norm[:, None], out=np.zeros_like(acc), where=norm[:, None] > 0)


def default_impact(vertices: ArrayLike, faces: ArrayLike, center: ArrayLike,
                   direction: ArrayLike = DEFAULT_DIRECTION) -> tuple[np.ndarray, np.ndarray]:
    """A reproducible hit: the surface vertex farthest from ``center`` along ``direction``, struck
    along its inward normal.

    Parameters
    ----------
    vertices : (n, 3) float64, faces : (m, 3) int, a closed surface (the query's mesh)
    center : (3,) float64, the body's centre
    direction : (3,) float64, non-zero (default :data:`DEFAULT_DIRECTION`)

    Returns
    -------
    point (3,) float64, inward unit normal (3,) float64 (``-direction`` normalized where the
    vertex normal is zero)
    """
    v = check_array(vertices, "vertices", (None, 3))
    d = check_array(direction, "direction", (3,))
    if not np.linalg.norm(d) > 0:
        raise SoundInputError("direction must be non-zero")
    d = d / np.linalg.norm(d)
    i = int(np.argmax((v - check_array(center, "center", (3,))) @ d))
    n = vertex_normals(v, faces)[i]
    return v[i].copy(), (-n if np.any(n) else -d)


def default_listener(moments: RadiationMoments, direction: ArrayLike = DEFAULT_DIRECTION) -> np.ndarray:
    """A listener (3,) float64 :data:`LISTENER_RADII` bounding radii from the centre along ``direction``."""
    d = check_array(direction, "direction", (3,))
    if not np.linalg.norm(d) > 0:
        raise SoundInputError("direction must be non-zero")
    return moments.center + LISTENER_RADII * moments.radius * d / np.linalg.norm(d)


#: Default impulse of :func:`one_hit`, in N s (a light tap).
DEFAULT_IMPULSE = 0.01


@dataclass(frozen=True)
class Hit:
    """One synthesized hit (:func:`one_hit`): the pressure at the listener and what made it.

    samples (n,) float64 Pa; model the :class:`ModalSoundModel`; point (3,), impulse (3,) N s and
    listener (3,) float64, in the physics' frame; sample_rate int.
    """

    samples: np.ndarray
    model: ModalSoundModel
    point: np.ndarray
    impulse: np.ndarray
    listener: np.ndarray
    sample_rate: int

    @property
    def ringing_hz(self) -> np.ndarray:
        """Frequencies (k,) float64 of the modes heard: ringing and below the Nyquist frequency."""
        m = self.model
        return m.frequencies_hz[m.rings & (m.omega_d < np.pi * self.sample_rate)]


def one_hit(physics: Physics, material: DampedMaterial | str = "steel", duration: float = 2.0,
            sample_rate: int = DEFAULT_SAMPLE_RATE, surface: tuple[ArrayLike, ArrayLike] | None = None,
            point: ArrayLike | None = None, impulse: ArrayLike | None = None, listener: ArrayLike | None = None,
            n_modes: int | None = None) -> Hit:
    """The sound of one hit at time 0 on ``physics`` (its frame; the query frame for real sizes).

    Defaults: the point of :func:`default_impact` on ``surface`` ((vertices (n, 3), faces (m, 3)),
    the query's mesh; the entry's surface when None), struck with :data:`DEFAULT_IMPULSE` along its
    inward normal (toward the centre when ``point`` is given without ``impulse``); the listener
    of :func:`default_listener`. ``physics`` must carry its radiation moments or its surface link
    to compute them with (payload format 3; :meth:`shapedb.payload.Physics.with_radiation_moments`).
    """
    physics = physics.with_radiation_moments()
    moments = physics.radiation_moments
    if moments is None:
        raise SoundInputError("the physics carries no radiation moments nor a surface link (payload format 3)")
    verts, faces = surface if surface is not None else (physics.surface_vertices, physics.surface_faces)
    inward = None
    if point is None:
        p, inward = default_impact(verts, faces, physics.center)
    else:
        p = check_array(point, "point", (3,))
    if impulse is not None:
        j = check_array(impulse, "impulse", (3,))
    else:
        if inward is None:
            toward = np.asarray(physics.center, dtype=np.float64) - p
            norm = float(np.linalg.norm(toward))
            if not norm > 0:
                raise SoundInputError("the point is the centre: give an impulse")
            inward = toward / norm
        j = DEFAULT_IMPULSE * inward
    lis = default_listener(moments) if listener is None else check_array(listener, "listener", (3,))
    sample_rate = _check_rate(sample_rate)
    model = sound_model(physics, lis, material, n_modes=n_modes)
    samples = synthesize(model, p[None], j[None], [0.0], duration, sample_rate)
    return Hit(samples, model, p, j, lis, sample_rate)


def _check_rate(sample_rate: object) -> int:
    if (isinstance(sample_rate, bool) or not isinstance(sample_rate, (int, np.integer))
            or not 1 <= sample_rate <= MAX_SAMPLE_RATE):
        raise SoundInputError(f"sample_rate must be an integer in 1..{MAX_SAMPLE_RATE}, got {sample_rate!r}")
    return int(sample_rate)


def _check_render(model: ModalSoundModel, times: ArrayLike, kicks: ArrayLike, duration: float,
                  sample_rate: int) -> tuple[np.ndarray, np.ndarray, int, int]:
    t = check_array(times, "times", (None,))
    b = check_array(kicks, "modal impulses", (len(t), len(model.omega)))
    if np.any(t < 0):
        raise SoundInputError("impact times must be >= 0")
    duration = check_positive(duration, "duration")
    sample_rate = _check_rate(sample_rate)
    n = int(round(duration * sample_rate))
    if n < 1:
        raise SoundInputError(f"duration {duration:g} s is shorter than one sample at {sample_rate} Hz")
    return t, b, n, int(sample_rate)


def _first_sample(t: np.ndarray, fs: int) -> np.ndarray:
    """Index of the first sample at or after each time (a rounding's 1e-9 of a sample early counts), int64."""
    return np.maximum(np.ceil(t * fs - 1e-9 * np.maximum(1.0, t * fs)), 0).astype(np.int64)


def _kicks(model: ModalSoundModel, t: np.ndarray, b: np.ndarray, n: int, fs: int, s: np.ndarray,
           keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Impacts as (first sample index (e,) int64, complex state increment (e, k') of h z) per sample."""
    start = _first_sample(t, fs)
    inside = start < n
    start, t, b = start[inside], t[inside], b[inside]
    delta = start / fs - t  # in [0, 1/fs)
    inc = (b[:, keep] / model.omega_d[keep]) * model.transfer[keep] * np.exp(np.outer(np.maximum(delta, 0.0), s))
    order = np.argsort(start, kind="stable")
    start, inc = start[order], inc[order]
    uniq, first = np.unique(start, return_index=True)
    return uniq, np.add.reduceat(inc, first, axis=0) if len(inc) else inc


def _ringing(model: ModalSoundModel, fs: int) -> np.ndarray:
    """Modes that ring below the Nyquist frequency, (k,) bool."""
    return model.rings & (model.omega_d < np.pi * fs) & (model.omega_d > 0)


def render(model: ModalSoundModel, times: ArrayLike, kicks: ArrayLike, duration: float,
           sample_rate: int = DEFAULT_SAMPLE_RATE) -> np.ndarray:
    """Pressure at the listener of impacts given as modal impulses (the phasor method).

    Parameters
    ----------
    times : (s,) float64 >= 0, impact times in s (any order; at or after ``duration``: silent)
    kicks : (s, k) float64, :func:`modal_impulses`
    duration : float > 0, seconds of output
    sample_rate : int, samples per second (default 44100)

    Returns
    -------
    (round(duration * sample_rate),) float64, pascals; sample ``i`` is at time ``i / sample_rate``
    """
    t, b, n, fs = _check_render(model, times, kicks, duration, sample_rate)
    out = np.zeros(n)
    keep = _ringing(model, fs)
    if not keep.any() or len(t) == 0:
        return out
    s = -model.decay[keep] + 1j * model.omega_d[keep]
    starts, incs = _kicks(model, t, b, n, fs, s, keep)
    table = np.exp(np.outer(s, np.arange(BLOCK + 1) / fs))  # (k', BLOCK + 1), exponent bounded
    tr, ti = np.ascontiguousarray(table.real), np.ascontiguousarray(table.imag)
    w = np.zeros(len(s), dtype=np.complex128)
    bounds = list(starts) + [n]
    for e in range(len(starts)):
        w += incs[e]
        pos, end = int(bounds[e]), int(bounds[e + 1])
        while pos < end:
            length = min(BLOCK, end - pos)
            out[pos:pos + length] = w.real @ ti[:, :length] + w.imag @ tr[:, :length]
            w *= table[:, length]
            pos += length
    return out


def render_reference(model: ModalSoundModel, times: ArrayLike, kicks: ArrayLike, duration: float,
                     sample_rate: int = DEFAULT_SAMPLE_RATE) -> np.ndarray:
    """:func:`render` evaluated directly: per impact and mode, ``Im(c e^{s (t - t0)})`` over every later
    sample (the reference of the tests and the baseline of ``bench/bench_sound.py``). Same
    parameters and result."""
    t, b, n, fs = _check_render(model, times, kicks, duration, sample_rate)
    out = np.zeros(n)
    keep = np.flatnonzero(_ringing(model, fs))
    clock = np.arange(n) / fs
    for j, first in enumerate(_first_sample(t, fs)):
        tau = clock[first:] - t[j]
        for m in keep:
            s = -model.decay[m] + 1j * model.omega_d[m]
            c = b[j, m] / model.omega_d[m] * model.transfer[m]
            out[first:] += (c * np.exp(s * np.maximum(tau, 0.0))).imag
    return out


def synthesize(model: ModalSoundModel, points: ArrayLike, impulses: ArrayLike, times: ArrayLike,
               duration: float, sample_rate: int = DEFAULT_SAMPLE_RATE) -> np.ndarray:
    """Pressure at the listener (float64 Pa, ``round(duration * sample_rate)`` samples) of s impacts.

    points (s, 3), impulses (s, 3) N s, times (s,) s >= 0: see :func:`modal_impulses` and :func:`render`.
    """
    t = check_array(times, "times", (None,))
    return render(model, t, modal_impulses(model, points, impulses), duration, sample_rate)


def write_wav(path: str | PathLike | BinaryIO, samples: ArrayLike, sample_rate: int = DEFAULT_SAMPLE_RATE,
              peak_dbfs: float = DEFAULT_PEAK_DBFS) -> float:
    """Write mono 16-bit PCM, normalized so that the largest ``|sample|`` is at ``peak_dbfs``.

    Parameters
    ----------
    path : file to write, or a binary file object open for writing (e.g. ``io.BytesIO``)
    samples : (n,) float, any unit (n >= 1)
    sample_rate : int, 1..MAX_SAMPLE_RATE
    peak_dbfs : float <= 0; the peak maps to ``32767 * 10^(peak_dbfs / 20)`` (default -1 dBFS);
        an all-zero signal is written as silence

    Returns
    -------
    float, the factor applied (PCM counts per unit of ``samples``; 0 for silence)
    """
    x = check_array(samples, "samples", (None,))
    if len(x) == 0:
        raise SoundInputError("samples must not be empty")
    sample_rate = _check_rate(sample_rate)
    if isinstance(peak_dbfs, bool) or not isinstance(peak_dbfs, (int, float)) or not -200 <= peak_dbfs <= 0:
        raise SoundInputError(f"peak_dbfs must be in [-200, 0], got {peak_dbfs!r}")
    peak = float(np.max(np.abs(x)))
    scale = 32767.0 * 10.0 ** (peak_dbfs / 20.0) / peak if peak > 0 else 0.0
    pcm = np.clip(np.rint(x * scale), -32768, 32767).astype("<i2")
    with wave.open(path if hasattr(path, "write") else str(path), "wb") as wav:
        wav.setnchannels(1)
        wav.setsampwidth(2)
        wav.setframerate(int(sample_rate))
        wav.writeframes(pcm.tobytes())
    return scale
