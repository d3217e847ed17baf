"""The surface occupancy rule is tessellation-invariant; the paper's nodes rule is not."""

import numpy as np
import pytest
import trimesh

from shapedb.geometry import describe, distance


def _pair(kind, occ, coarse, fine):
    a = describe(coarse.vertices, coarse.faces, kind=kind, occupancy=occ)
    b = describe(fine.vertices, fine.faces, kind=kind, occupancy=occ)
    return distance(a, b.canonical())[0]


CASES = {
    "box_subdivided": (trimesh.creation.box((2.0, 1.0, 0.5)),
                       trimesh.creation.box((2.0, 1.0, 0.5)).subdivide().subdivide()),
    "cylinder_subdivided": (trimesh.creation.cylinder(0.4, 2.0, sections=24),
                            trimesh.creation.cylinder(0.4, 2.0, sections=24).subdivide().subdivide()),
    "plate_subdivided": (trimesh.creation.box((3.0, 2.0, 0.2)), trimesh.creation.box((3.0, 2.0, 0.2)).subdivide()),
}


@pytest.mark.parametrize("kind", ["voxel", "improved_voxel"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_surface_rule_is_tessellation_invariant(case, kind):
    coarse, fine = CASES[case]
    surface = _pair(kind, "surface", coarse, fine)
    nodes = _pair(kind, "nodes", coarse, fine)
    assert surface < 0.05
    assert nodes > 0.2
    assert surface < nodes / 5


def test_same_mesh_gives_identical_bits():
    m = trimesh.creation.torus(1.0, 0.3)
    a = describe(m.vertices, m.faces)
    b = describe(m.vertices.copy(), m.faces.copy())
    assert all(np.array_equal(x.bits, y.bits) and np.array_equal(x.centroids, y.centroids)
               for x, y in zip(a.frames, b.frames))


@pytest.mark.parametrize("kind", ["voxel", "improved_voxel"])
def test_section_count_barely_matters(kind):
    coarse = trimesh.creation.cylinder(0.4, 2.0, sections=16)
    fine = trimesh.creation.cylinder(0.4, 2.0, sections=64)
    assert _pair(kind, "surface", coarse, fine) < 0.05
