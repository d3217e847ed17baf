"""Tests of builder.tetra (fTetWild through pytetwild's extension, no pyvista)."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from builder.errors import TetrahedralizationError
from builder.tetra import signed_volumes, tetrahedralize

EPSILON = 1e-3
"""Envelope size passed to fTetWild, relative to the bounding-box diagonal D."""


def _volume_tolerance(mesh: trimesh.Trimesh) -> float:
    """Bound on |V_tets - V_surface|.

    fTetWild keeps the output boundary within epsilon * D of the input
    surface, so the enclosed volume can change by at most about
    epsilon * D * area. (Measured: ~5e-4 relative for the spheres below,
    against a bound of ~1 %.)
    """
    diag = float(np.linalg.norm(mesh.extents))
    return EPSILON * diag * mesh.area


@pytest.mark.parametrize(
    "mesh",
    [
        trimesh.creation.icosphere(subdivisions=2, radius=1.0),
        trimesh.creation.box(extents=[2.0, 1.0, 0.5]),
        trimesh.creation.torus(major_radius=1.0, minor_radius=0.35),
    ],
    ids=["sphere", "box", "torus"],
)
def test_volume_and_orientation(mesh):
    verts, tets = tetrahedralize(mesh.vertices, mesh.faces, epsilon=EPSILON)
    assert verts.dtype == np.float64 and verts.shape[1] == 3
    assert tets.dtype == np.int64 and tets.shape[1] == 4
    vol = signed_volumes(verts, tets)
    assert np.all(vol > 0.0)
    assert abs(vol.sum() - mesh.volume) <= _volume_tolerance(mesh)
    # every vertex is referenced
    assert np.array_equal(np.unique(tets), np.arange(len(verts)))


def test_finer_edge_length_gives_more_tets():
    mesh = trimesh.creation.icosphere(subdivisions=2)
    _, coarse = tetrahedralize(mesh.vertices, mesh.faces, edge_length_fac=0.2)
    _, fine = tetrahedralize(mesh.vertices, mesh.faces, edge_length_fac=0.05)
    assert len(fine) > 2 * len(coarse)


def test_pyvista_never_imported():
    code = (
        "import sys, trimesh\n"
        "from builder.tetra import tetrahedralize\n"
        "m = trimesh.creation.icosphere(subdivisions=1)\n"
        "tetrahedralize(m.vertices, m.faces, edge_length_fac=0.2)\n"
        "bad = [n for n in ('pyvista', 'vtk', 'pytetwild') if n in sys.modules]\n"
        "print(bad)\n"
        "sys.exit(1 if bad else 0)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_pyvista_not_loaded_in_process():
    mesh = trimesh.creation.icosphere(subdivisions=1)
    tetrahedralize(mesh.vertices, mesh.faces, edge_length_fac=0.2)
    assert "pyvista" not in sys.modules


@pytest.mark.parametrize(
    ("vertices", "faces", "message"),
    [
        (np.zeros((4, 2)), np.array([[0, 1, 2]] * 4), "vertices must have shape"),
        (np.zeros((4, 3)), np.zeros((4, 2), dtype=int), "faces must have shape"),
        (np.eye(4, 3), np.array([[0, 1, 7]] * 4), "out of range"),
        (np.eye(4, 3), np.array([[0, 1, 1]] * 4), "degenerate"),
        (np.full((4, 3), np.nan), np.array([[0, 1, 2]] * 4), "NaN"),
        (np.eye(4, 3), np.full((4, 3), 0.5), "integer"),
    ],
)
def test_bad_input_raises_value_error(vertices, faces, message):
    with pytest.raises(ValueError, match=message):
        tetrahedralize(vertices, faces)


def test_bad_parameters_raise_value_error():
    mesh = trimesh.creation.icosphere(subdivisions=1)
    with pytest.raises(ValueError, match="edge_length_fac"):
        tetrahedralize(mesh.vertices, mesh.faces, edge_length_fac=0.0)
    with pytest.raises(ValueError, match="epsilon"):
        tetrahedralize(mesh.vertices, mesh.faces, epsilon=2.0)
    with pytest.raises(ValueError, match="num_threads"):
        tetrahedralize(mesh.vertices, mesh.faces, num_threads=-1)


def test_flat_input_raises_tetrahedralization_error():
    # A closed but flat (zero-volume) surface: two coincident triangles fans.
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float)
    faces = np.array([[0, 1, 2], [1, 3, 2], [0, 2, 1], [1, 2, 3]])
    with pytest.raises(TetrahedralizationError):
        tetrahedralize(verts, faces)


def test_missing_pytetwild_message(monkeypatch):
    import importlib.util

    from builder import tetra

    tetra._load_extension.cache_clear()
    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "pytetwild" else real_find_spec(name, *a),
    )
    try:
        mesh = trimesh.creation.icosphere(subdivisions=1)
        with pytest.raises(TetrahedralizationError, match=r"builder.*extra"):
            tetrahedralize(mesh.vertices, mesh.faces)
    finally:
        tetra._load_extension.cache_clear()


def test_leaves_working_directory_clean(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    mesh = trimesh.creation.icosphere(subdivisions=1)
    tetrahedralize(mesh.vertices, mesh.faces, edge_length_fac=0.2)
    assert pathlib.Path.cwd() == tmp_path
    assert list(tmp_path.iterdir()) == []


def test_tets_joined_by_an_edge_only_are_dropped():
    """A tet that touches the body along an edge would add a hinge mode: only face-connected tets stay."""
    from builder.tetra import main_face_component

    body = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])  # two tets sharing the face (1, 2, 3)
    hinge = np.array([[2, 3, 5, 6]])  # shares only the edge (2, 3)
    tets = np.vstack([body, hinge])
    keep = main_face_component(tets, np.array([1.0, 1.0, 0.5]))
    assert keep.tolist() == [True, True, False]
    # The component of largest volume wins, not the one with the most tets.
    keep = main_face_component(tets, np.array([0.1, 0.1, 5.0]))
    assert keep.tolist() == [False, False, True]
    assert main_face_component(body, np.ones(2)).all()


def test_slender_solids_get_a_finer_target_edge():
    from builder.tetra import thin_edge_length_fac

    beam = np.array([[0, 0, 0], [1.0, 0.05, 0.05]])
    plate = np.array([[0, 0, 0], [1.0, 1.0, 0.05]])
    chunk = np.array([[0, 0, 0], [1.0, 0.8, 0.6]])
    assert thin_edge_length_fac(beam, 0.1, 1.5) == pytest.approx(1.5 * 0.05 / np.linalg.norm([1, 0.05, 0.05]))
    assert thin_edge_length_fac(plate, 0.1, 1.5) == 0.1
    assert thin_edge_length_fac(chunk, 0.1, 1.5) == 0.1
    with pytest.raises(ValueError):
        thin_edge_length_fac(np.zeros((2, 3)), 0.1, 1.5)
