"""Every rejection of docs/descriptors.md section 1 has a typed error and a clear message."""

import numpy as np
import pytest
import trimesh

from shapedb.errors import (
    DegenerateMeshError,
    DescriptorError,
    EmptyMeshError,
    FaceIndexError,
    MeshShapeError,
    NonFiniteError,
    NotWatertightError,
)
from shapedb.geometry import describe, prepare_solid

BOX = trimesh.creation.box((1.0, 2.0, 3.0))
V, F = np.asarray(BOX.vertices), np.asarray(BOX.faces)


def test_empty():
    with pytest.raises(EmptyMeshError, match="empty"):
        prepare_solid(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite(bad):
    v = V.copy()
    v[3, 1] = bad
    with pytest.raises(NonFiniteError, match="vertex 3"):
        prepare_solid(v, F)


@pytest.mark.parametrize("index", [-1, 8, 10**9])
def test_face_index_out_of_range(index):
    f = F.copy()
    f[5, 2] = index
    with pytest.raises(FaceIndexError, match=r"\[0, 7\]"):
        prepare_solid(V, f)


@pytest.mark.parametrize("v,f,msg", [
    (np.zeros((8, 2)), F, r"\(n, 3\)"),
    (V, F[:, :2], r"\(m, 3\)"),
    (V, F + 0.5, "integer"),
    ([["a", "b", "c"]], F, "numbers"),
])
def test_wrong_shapes(v, f, msg):
    with pytest.raises(MeshShapeError, match=msg):
        prepare_solid(v, f)


def test_open_mesh_rejected_by_policy():
    with pytest.raises(NotWatertightError, match="not closed"):
        prepare_solid(V, F[:-1], open_mesh="reject")


def test_open_mesh_hull_fallback_is_flagged():
    d = describe(V, F[:-2], kind="moment")
    assert d.flags["hull_fallback"] and not d.flags["closed"]
    assert d.volume == pytest.approx(6.0)  # the hull of a box's vertices is the box


def test_flat_mesh_is_degenerate():
    v = V.copy()
    v[:, 2] = 0.0  # squash the box: every face still closes, volume is zero
    with pytest.raises(DegenerateMeshError, match="no volume"):
        prepare_solid(v, F)


def test_too_few_faces():
    with pytest.raises(DegenerateMeshError, match="at least 4"):
        prepare_solid(V, np.array([[0, 1, 2], [0, 0, 1]]))


def test_inverted_mesh_is_reoriented():
    d = describe(V, F[:, ::-1], kind="moment")
    assert d.flags["inverted"] and d.volume == pytest.approx(6.0)


@pytest.mark.parametrize("kw,msg", [({"kind": "sphere"}, "kind"), ({"grid": 3}, "grid"), ({"grid": 33}, "grid"),
                                    ({"grid": 10.0}, "grid"), ({"occupancy": "cells"}, "occupancy")])
def test_bad_descriptor_options(kw, msg):
    with pytest.raises(DescriptorError, match=msg):
        describe(V, F, **kw)


def test_errors_are_value_errors_with_codes():
    with pytest.raises(ValueError) as info:
        prepare_solid(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    assert info.value.code == "empty_mesh"


def test_frame_distance_needs_what_its_kind_compares():
    from dataclasses import replace

    from shapedb.geometry.distance import frame_distance

    d = describe(V, F)
    f = d.frames[0]
    with pytest.raises(DescriptorError, match="moment"):
        frame_distance("moment", d.grid, f, f, d.moments, None)
    with pytest.raises(DescriptorError, match="occupancies"):
        frame_distance("voxel", d.grid, f, replace(f, bits=None))
    with pytest.raises(DescriptorError, match="centroids"):
        frame_distance("improved_voxel", d.grid, f, replace(f, centroids=None))
    assert frame_distance("improved_voxel", d.grid, f, f) == 0.0
