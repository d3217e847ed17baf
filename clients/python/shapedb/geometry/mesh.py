"""Mesh validation and cleaning (``docs/descriptors.md``, section 1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from shapedb.errors import (
    DegenerateMeshError,
    EmptyMeshError,
    FaceIndexError,
    MeshShapeError,
    NonFiniteError,
    NotWatertightError,
)
from shapedb.geometry.hull import convex_hull
from shapedb.geometry.mass import MassProperties, surface_mass_properties
from shapedb.geometry.tolerances import COORD_MAX, EXTENT_MIN, VOLUME_MIN_REL

OPEN_MESH_POLICIES = ("hull", "reject")


@dataclass(frozen=True)
class Solid:
    """A cleaned, closed, outward-oriented surface and its mass properties.

    vertices : (n, 3) float64
    faces : (m, 3) int64
    mass : MassProperties (unit density)
    closed : bool, whether the input itself was closed
    hull_fallback : bool, the input was open and its convex hull is used
    inverted : bool, the input was inward-oriented and was reversed
    """

    vertices: np.ndarray
    faces: np.ndarray
    mass: MassProperties
    closed: bool
    hull_fallback: bool
    inverted: bool


def check_extent(lo: np.ndarray, hi: np.ndarray) -> None:
    """DegenerateMeshError when the bounding box lo, hi ((3,) float64 corners) is smaller than EXTENT_MIN.

    Its largest side is compared (no squares, which would underflow). Zero
    passes: a mesh whose vertices coincide fails later, on its face count.
    """
    side = float(np.max(hi - lo))
    if 0.0 < side < EXTENT_MIN:
        raise DegenerateMeshError(f"the mesh is too small: its bounding box's largest side {side:.3g} is below "
                                  f"EXTENT_MIN = {EXTENT_MIN:g}; scale it up (mass integrals reach the 7th power "
                                  "of the size)")


def check_arrays(vertices: ArrayLike, faces: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Validate shapes, dtypes, finiteness, coordinate range, extent and index range.

    Parameters
    ----------
    vertices : (n, 3) float64 array_like
    faces : (m, 3) int64 array_like

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    """
    try:
        v = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MeshShapeError(f"vertices must be an (n, 3) array of numbers: {exc}") from None
    f_in = np.asarray(faces)
    if v.size == 0 or f_in.size == 0:
        raise EmptyMeshError(f"the mesh is empty: {v.shape[0] if v.ndim else 0} vertices, {f_in.size // 3} faces")
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshShapeError(f"vertices must have shape (n, 3), got {v.shape}")
    if f_in.ndim != 2 or f_in.shape[1] != 3:
        raise MeshShapeError(f"faces must have shape (m, 3), got {f_in.shape}")
    if f_in.dtype.kind == "f":
        if not np.all(np.isfinite(f_in)) or np.any(f_in != np.round(f_in)):
            raise MeshShapeError("faces must hold integer vertex indices")
    elif f_in.dtype.kind not in "iu":
        raise MeshShapeError(f"faces must be integers, got dtype {f_in.dtype}")
    if not np.all(np.isfinite(v)):
        bad = int(np.argwhere(~np.isfinite(v))[0, 0])
        raise NonFiniteError(f"vertex {bad} has a NaN or infinite coordinate")
    lo, hi = v.min(axis=0), v.max(axis=0)
    if max(-float(lo.min()), float(hi.max())) > COORD_MAX:
        bad = int(np.argmax(np.abs(v).max(axis=1)))
        raise NonFiniteError(f"vertex {bad} has a coordinate of magnitude {float(np.abs(v[bad]).max()):.3g}, beyond "
                             f"COORD_MAX = {COORD_MAX:g}; scale the mesh down (mass integrals reach the 7th power "
                             "of the size)")
    check_extent(lo, hi)
    if f_in.min() < 0 or f_in.max() >= len(v):
        raise FaceIndexError(f"face indices must lie in [0, {len(v) - 1}], got [{int(f_in.min())}, {int(f_in.max())}]")
    return v, f_in.astype(np.int64)


def clean(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge equal vertices, drop faces that repeat a vertex, drop unreferenced vertices.

    Deterministic: vertices keep their order of first appearance.

    Returns
    -------
    vertices : (n', 3) float64
    faces : (m', 3) int64
    """
    _, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    rep = first[inverse]  # each vertex -> the first vertex with equal coordinates
    f = rep[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[keep]
    used = np.zeros(len(vertices), dtype=bool)
    used[f.reshape(-1)] = True
    new_index = np.cumsum(used) - 1
    return vertices[used], new_index[f]


def is_closed(faces: np.ndarray, n_vertices: int) -> bool:
    """True when every directed edge occurs once and its reverse once.

    Parameters
    ----------
    faces : (m, 3) int64
    n_vertices : int
    """
    a = faces.reshape(-1)
    b = faces[:, [1, 2, 0]].reshape(-1)
    fwd = np.sort(a * n_vertices + b)
    if len(fwd) > 1 and np.any(fwd[1:] == fwd[:-1]):
        return False
    rev = np.sort(b * n_vertices + a)
    return bool(np.array_equal(fwd, rev))


def prepare_solid(vertices: ArrayLike, faces: ArrayLike, open_mesh: str = "hull") -> Solid:
    """Validate, clean, close (by policy), orient; compute mass properties.

    Parameters
    ----------
    vertices : (n, 3) float64 array_like
    faces : (m, 3) int64 array_like
    open_mesh : {"hull", "reject"}
        What to do with a mesh that is not closed.

    Returns
    -------
    Solid
    """
    if open_mesh not in OPEN_MESH_POLICIES:
        raise ValueError(f"open_mesh must be one of {OPEN_MESH_POLICIES}, got {open_mesh!r}")
    v, f = check_arrays(vertices, faces)
    v, f = clean(v, f)
    if len(f) < 4:
        raise DegenerateMeshError(f"only {len(f)} non-degenerate faces; a closed surface needs at least 4")
    closed = is_closed(f, len(v))
    hull_fallback = False
    if not closed:
        if open_mesh == "reject":
            raise NotWatertightError("the mesh is not closed: some edge is not shared by exactly two opposite faces")
        f = convex_hull(v)
        v, f = clean(v, f)
        hull_fallback = True
    lo, hi = v.min(axis=0), v.max(axis=0)
    check_extent(lo, hi)
    diag = float(np.linalg.norm(hi - lo))
    mass = surface_mass_properties(v, f)
    inverted = False
    if mass.volume < 0:
        f = f[:, ::-1].copy()
        inverted = True
        mass = surface_mass_properties(v, f)
    if not mass.volume > VOLUME_MIN_REL * diag**3:
        raise DegenerateMeshError(f"the mesh encloses no volume (volume {mass.volume:.3g}, extent {diag:.3g})")
    return Solid(v, f, mass, closed, hull_fallback, inverted)


def mass_properties(vertices: ArrayLike, faces: ArrayLike, open_mesh: str = "reject") -> MassProperties:
    """Mass properties (unit density) of a surface mesh, vertices (n, 3) float64 and faces (m, 3) int64.

    See :func:`prepare_solid`.
    """
    return prepare_solid(vertices, faces, open_mesh).mass
