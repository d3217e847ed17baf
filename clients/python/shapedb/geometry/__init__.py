"""The geometry protocol of ``docs/descriptors.md`` (numpy only)."""

from shapedb.geometry.descriptor import (
    KINDS,
    Descriptor,
    Frame,
    describe,
    describe_solid,
    moments_inertia,
    normalization_of,
    query_mass,
)
from shapedb.geometry.distance import (
    distance,
    improved_voxel_bound,
    improved_voxel_distance,
    moment_distance,
    voxel_bound,
    voxel_distance,
)
from shapedb.geometry.frames import Normalization, invert_transform, make_transform
from shapedb.geometry.mass import MassProperties, surface_mass_properties, tet_mass_properties, tet_volumes
from shapedb.geometry.mesh import Solid, check_arrays, is_closed, mass_properties, prepare_solid
from shapedb.geometry.topology import surface_topology

__all__ = [
    "KINDS", "Descriptor", "Frame", "describe", "describe_solid", "normalization_of", "distance",
    "improved_voxel_bound", "improved_voxel_distance", "moment_distance", "voxel_bound", "voxel_distance",
    "Normalization", "invert_transform", "make_transform", "MassProperties", "surface_mass_properties",
    "tet_mass_properties", "tet_volumes", "Solid", "check_arrays", "is_closed", "mass_properties", "prepare_solid",
    "moments_inertia", "query_mass", "surface_topology",
]
