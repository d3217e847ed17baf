"""Isotropic linear-elastic materials.

Units are SI: Young's modulus and density in Pa and kg/m^3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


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
    ValueError
        If any value is out of range.
    """

    name: str
    young: float
    poisson: float
    density: float

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError("Material.name must be a non-empty string")
        for field in ("young", "poisson", "density"):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"Material.{field} must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"Material.{field} must be finite, got {value!r}")
        if self.young <= 0.0:
            raise ValueError(f"Material.young must be > 0 Pa, got {self.young!r}")
        if self.density <= 0.0:
            raise ValueError(f"Material.density must be > 0 kg/m^3, got {self.density!r}")
        if not -1.0 < self.poisson < 0.5:
            raise ValueError(f"Material.poisson must be in (-1, 0.5), got {self.poisson!r}")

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


STEEL = Material("steel", 200e9, 0.3, 7850.0)
"""Default material of the database: structural steel."""
