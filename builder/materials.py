"""Materials of the builder: the SDK's :class:`shapedb.materials.Material`, and the default one.

The dataclass (and the damped materials and their table) live in the SDK,
:mod:`shapedb.materials`; the builder imports them from there (the builder may
import the SDK, never the reverse). Units are SI: Young's modulus and density
in Pa and kg/m^3.
"""

from __future__ import annotations

from shapedb.materials import DampedMaterial, Material

__all__ = ["DampedMaterial", "Material", "STEEL"]

STEEL = Material("steel", 200e9, 0.3, 7850.0)
"""Default material of the database (the modal analysis'): structural steel."""
