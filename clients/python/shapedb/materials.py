"""Isotropic linear-elastic materials, their Rayleigh damping, and a table of common ones.

Units are SI: Young's modulus in Pa, density in kg/m^3, ``alpha`` in 1/s, ``beta`` in s.

Damping convention (Rayleigh, proportional damping): the damping matrix is
``C = alpha M + beta K``. A mass-normalized mode of angular frequency ``w`` then
obeys ``q'' + (alpha + beta w^2) q' + w^2 q = f``, so its damping ratio is
``xi = alpha / (2 w) + beta w / 2`` and its envelope decays as ``exp(-xi w t)``
(decay rate ``xi w = alpha / 2 + beta w^2 / 2``, in 1/s).

The frequencies of a free body scale with the material as ``sqrt(E / rho)``
at a fixed Poisson ratio (K is linear in E at fixed nu, M linear in rho):
:func:`rescale_frequencies`. A change of nu is not a rescaling; what reusing
the build's nu costs is measured by ``bench/bench_poisson.py`` (docs/physics.md,
"Sound").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from shapedb.errors import InvalidMaterialError, UnknownMaterialError


def _real(owner: str, field: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidMaterialError(f"{owner}.{field} must be a real number, got {value!r}")
    if not math.isfinite(float(value)):
        raise InvalidMaterialError(f"{owner}.{field} must be finite, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Material:
    """An isotropic, homogeneous, linear-elastic material.

    Parameters
    ----------
    name : str
        Non-empty human-readable label.
    young : float
        Young's modulus E in Pa, finite and > 0.
    poisson : float
        Poisson's ratio nu, in the open interval (-1, 0.5) (thermodynamic
        stability; 0.5 is incompressible and makes the Lamé lambda infinite).
    density : float
        Mass density rho in kg/m^3, finite and > 0.

    Raises
    ------
    InvalidMaterialError (a ValueError)
        If any value is out of range.
    """

    name: str
    young: float
    poisson: float
    density: float

    def __post_init__(self) -> None:
        owner = type(self).__name__
        if not isinstance(self.name, str) or not self.name:
            raise InvalidMaterialError(f"{owner}.name must be a non-empty string")
        for field in ("young", "poisson", "density"):
            _real(owner, field, getattr(self, field))
        if self.young <= 0.0:
            raise InvalidMaterialError(f"{owner}.young must be > 0 Pa, got {self.young!r}")
        if self.density <= 0.0:
            raise InvalidMaterialError(f"{owner}.density must be > 0 kg/m^3, got {self.density!r}")
        if not -1.0 < self.poisson < 0.5:
            raise InvalidMaterialError(f"{owner}.poisson must be in (-1, 0.5), got {self.poisson!r}")

    @property
    def lame_lambda(self) -> float:
        """First Lamé parameter lambda = E nu / ((1 + nu)(1 - 2 nu)), in Pa."""
        return self.young * self.poisson / ((1.0 + self.poisson) * (1.0 - 2.0 * self.poisson))

    @property
    def shear_modulus(self) -> float:
        """Shear modulus (second Lamé parameter) mu = E / (2 (1 + nu)), in Pa."""
        return self.young / (2.0 * (1.0 + self.poisson))

    @property
    def shear_wave_speed(self) -> float:
        """Shear wave speed c_s = sqrt(mu / rho), in m/s."""
        return math.sqrt(self.shear_modulus / self.density)

    @property
    def specific_modulus(self) -> float:
        """E / rho in m^2/s^2: the frequencies of a body scale as its square root (fixed nu)."""
        return self.young / self.density


@dataclass(frozen=True)
class DampedMaterial(Material):
    """A :class:`Material` with Rayleigh damping ``C = alpha M + beta K``.

    Parameters
    ----------
    alpha : float
        Mass-proportional coefficient in 1/s, finite and >= 0.
    beta : float
        Stiffness-proportional coefficient in s, finite and >= 0.
    source : str
        Where the values come from (citation), "" when user-defined.
    """

    alpha: float = 0.0
    beta: float = 0.0
    source: str = ""

    def __post_init__(self) -> None:
        super().__post_init__()
        for field in ("alpha", "beta"):
            if _real("DampedMaterial", field, getattr(self, field)) < 0.0:
                raise InvalidMaterialError(f"DampedMaterial.{field} must be >= 0, got {getattr(self, field)!r}")
        if not isinstance(self.source, str):
            raise InvalidMaterialError("DampedMaterial.source must be a string")

    def elastic(self) -> Material:
        """The same elastic constants as a plain :class:`Material` (what the modal analysis takes)."""
        return Material(self.name, self.young, self.poisson, self.density)

    def damping_ratio(self, omega: ArrayLike) -> np.ndarray:
        """xi = alpha / (2 w) + beta w / 2 for angular frequencies ``omega`` (rad/s, > 0), float64."""
        w = np.asarray(omega, dtype=np.float64)
        return self.alpha / (2.0 * w) + self.beta * w / 2.0

    def decay_rate(self, omega: ArrayLike) -> np.ndarray:
        """xi w = alpha / 2 + beta w^2 / 2 in 1/s: the envelope is ``exp(-xi w t)``, float64."""
        w = np.asarray(omega, dtype=np.float64)
        return 0.5 * self.alpha + 0.5 * self.beta * w * w


_KLEINPAT = ("Wang and James 2019, KleinPAT (ACM TOG 38(4)), Table 4 (the material set also used by "
             "RealImpact, Clarke et al. 2023; values as in hellojxt/PyModalSound src/modalAnalysis/material.py)")
_ALUMINIUM = ("elastic constants: common handbook values for aluminium alloys (E 70 GPa, nu 0.33, rho 2700); "
              "no modal-sound table read here lists aluminium, so its damping is KleinPAT's steel "
              "(Wang and James 2019, Table 4): an assumption for a lightly damped metal, not a measurement")

MATERIALS: dict[str, DampedMaterial] = {m.name: m for m in (
    DampedMaterial("steel", 2.0e11, 0.29, 7850.0, alpha=5.0, beta=3e-8, source=_KLEINPAT),
    DampedMaterial("iron", 2.1e11, 0.28, 8000.0, alpha=5.0, beta=1e-7, source=_KLEINPAT),
    DampedMaterial("aluminium", 7.0e10, 0.33, 2700.0, alpha=5.0, beta=3e-8, source=_ALUMINIUM),
    DampedMaterial("glass", 6.2e10, 0.20, 2600.0, alpha=1.0, beta=1e-7, source=_KLEINPAT),
    DampedMaterial("ceramic", 7.2e10, 0.19, 2700.0, alpha=6.0, beta=1e-7, source=_KLEINPAT),
    DampedMaterial("wood", 1.1e10, 0.25, 750.0, alpha=60.0, beta=2e-6, source=_KLEINPAT),
    DampedMaterial("plastic", 1.4e9, 0.35, 1070.0, alpha=30.0, beta=1e-6, source=_KLEINPAT),
    DampedMaterial("polycarbonate", 2.4e9, 0.37, 1190.0, alpha=0.5, beta=4e-7, source=_KLEINPAT),
)}
"""The tabulated materials by name (E Pa, nu, rho kg/m^3, alpha 1/s, beta s; ``source`` of each)."""

ALIASES = {"aluminum": "aluminium"}
"""Other spellings accepted by :func:`material_by_name`."""


def material_by_name(name: str) -> DampedMaterial:
    """The tabulated material called ``name`` (case-insensitive; "aluminum" is "aluminium").

    Raises
    ------
    UnknownMaterialError (a ValueError, code ``unknown_material``) naming the known materials.
    """
    key = name.strip().lower() if isinstance(name, str) else None
    key = ALIASES.get(key, key) if key is not None else None
    if key not in MATERIALS:
        raise UnknownMaterialError(f"unknown material {name!r}; known: {', '.join(sorted(MATERIALS))}")
    return MATERIALS[key]


def rescale_frequencies(frequencies: ArrayLike, built: Material, other: Material) -> np.ndarray:
    """Frequencies of the same body made of ``other`` instead of ``built``.

    ``f' = f sqrt((E'/rho') / (E/rho))``: exact when both have the same Poisson ratio
    (``K`` is linear in E at fixed nu, ``M`` linear in rho, so every eigenvalue scales by
    ``(E'/E) / (rho'/rho)``). For another nu it is an approximation (docs/physics.md, "Sound").

    Parameters
    ----------
    frequencies : (k,) float (Hz or rad/s)
    built, other : Material

    Returns
    -------
    (k,) float64
    """
    return np.asarray(frequencies, dtype=np.float64) * math.sqrt(other.specific_modulus / built.specific_modulus)


def rescale_mode_shapes(mode_shapes: ArrayLike, built: Material, other: Material) -> np.ndarray:
    """Mass-normalized mode shapes of the same body made of ``other``: ``phi sqrt(rho / rho')``.

    ``M`` is linear in the density, so ``phi^T M phi = 1`` holds again after the scaling; the
    shapes themselves do not change at a fixed nu.

    Parameters
    ----------
    mode_shapes : (k, p, 3) float
    built, other : Material

    Returns
    -------
    (k, p, 3) float64
    """
    return np.asarray(mode_shapes, dtype=np.float64) * math.sqrt(built.density / other.density)


def material_of(spec: dict) -> Material:
    """The :class:`Material` of a payload's ``material`` dict (name, young, poisson, density).

    Raises
    ------
    InvalidMaterialError if a key is missing or a value is out of range.
    """
    try:
        values = (str(spec["name"]), float(spec["young"]), float(spec["poisson"]), float(spec["density"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidMaterialError(f"a material needs name, young, poisson and density: {exc!r}") from None
    return Material(*values)
