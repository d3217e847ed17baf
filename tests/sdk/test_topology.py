"""Genus and components of the closed cleaned surface, against known topology.

References: the genus and the number of pieces of each constructed solid
(sphere, box and convex fragment 0; torus and tube 1; a slab with two holes
2; two disjoint spheres: 2 components of genus 0; two boxes touching at one
vertex: 2 components, the shared vertex split into its two fans), and
invariance to pose and re-tessellation.
"""

import numpy as np
import pytest
import trimesh

from shapedb.geometry import describe, prepare_solid, surface_topology
from shapedb.wire import descriptor_from_wire, descriptor_to_wire
from tests.sdk.test_query_mass import voronoi_fragment
from tests.vectors.generate import voxel_surface


def _topology(mesh, open_mesh="reject"):
    s = prepare_solid(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), open_mesh)
    return surface_topology(s.faces, len(s.vertices))


def _concat(*meshes):
    v, f, o = [], [], 0
    for m in meshes:
        v.append(m.vertices)
        f.append(np.asarray(m.faces) + o)
        o += len(m.vertices)
    return trimesh.Trimesh(np.vstack(v), np.vstack(f), process=False)


def _slab_with_holes(holes):
    cells = np.ones((2 * holes + 1, 3, 1), dtype=bool)
    cells[1::2, 1, 0] = False
    return trimesh.Trimesh(*voxel_surface(cells), process=False)


def _moved(mesh, shift):
    return trimesh.Trimesh(mesh.vertices + np.asarray(shift, dtype=np.float64), mesh.faces, process=False)


CASES = {
    "sphere": (trimesh.creation.icosphere(3), (1, 0)),
    "box": (trimesh.creation.box((2.0, 1.0, 0.5)), (1, 0)),
    "fragment": (voronoi_fragment(), (1, 0)),
    "torus": (trimesh.creation.torus(1.0, 0.3), (1, 1)),
    "tube": (trimesh.creation.annulus(0.5, 1.0, 2.0), (1, 1)),
    "double_torus": (_slab_with_holes(2), (1, 2)),
    "triple_torus": (_slab_with_holes(3), (1, 3)),
    "two_spheres": (_concat(trimesh.creation.icosphere(2), _moved(trimesh.creation.icosphere(1), (3, 0, 0))), (2, 0)),
    "sphere_and_torus": (_concat(trimesh.creation.icosphere(2), _moved(trimesh.creation.torus(1.0, 0.3), (4, 0, 0))),
                         (2, 1)),
    "boxes_at_a_vertex": (_concat(trimesh.creation.box((1, 1, 1)), _moved(trimesh.creation.box((1, 1, 1)), (1, 1, 1))),
                          (2, 0)),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_known_topology(name):
    mesh, expected = CASES[name]
    assert _topology(mesh) == expected


@pytest.mark.parametrize("name", ["torus", "fragment", "double_torus"])
def test_descriptor_genus_survives_pose_and_wire(name):
    mesh, (_, genus) = CASES[name]
    rng = np.random.default_rng(5)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    v = mesh.vertices @ q.T * 3.7 + [1.0, -2.0, 5.0]
    d = describe(v, mesh.faces)
    assert d.genus == genus
    for binary in (True, False):
        assert descriptor_from_wire(descriptor_to_wire(d, binary)).genus == genus


def test_retessellation_keeps_genus():
    torus = trimesh.creation.torus(1.0, 0.3, major_sections=16, minor_sections=8)
    assert _topology(torus.subdivide()) == _topology(torus) == (1, 1)


def test_open_mesh_hull_fallback_has_genus_zero():
    torus = trimesh.creation.torus(1.0, 0.3)
    keep = np.ones(len(torus.faces), dtype=bool)
    keep[:10] = False  # an open torus: replaced by its convex hull, which is genus 0
    d = describe(torus.vertices, torus.faces[keep])
    assert d.flags["hull_fallback"] and d.genus == 0


def test_not_a_closed_surface_is_refused():
    box = trimesh.creation.box()
    with pytest.raises(ValueError, match="not closed"):
        surface_topology(np.asarray(box.faces[:-1]), len(box.vertices))
    with pytest.raises(ValueError, match="shape"):
        surface_topology(np.zeros((0, 3), dtype=np.int64), 0)
