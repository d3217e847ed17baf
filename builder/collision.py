"""Collision shapes for a rigid-body engine, in the frame of the input surface.

Rules
-----
1. Convex pieces. If the volume of the convex hull of the surface is within
   ``CONVEX_REL_TOL`` (1 %) of the volume enclosed by the surface, the shape
   is treated as convex and its hull is the single piece (``method="hull"``).
   Otherwise the surface is split by CoACD (approximate convex decomposition,
   fixed seed, at most ``max_pieces`` parts, concavity threshold
   ``COACD_THRESHOLD``) and each part is replaced by its convex hull
   (``method="coacd"``). Pieces are ``(vertices (v, 3) float64, faces (f, 3)
   int64)`` with outward-oriented triangles and only hull vertices.
2. Compound of primitives (the paper's "compound shape built with spheres,
   cubes and cylinders"). Each convex piece is fitted with three *bounding*
   primitives -- a sphere, an oriented box and a capsule -- and the one with
   the smallest volume mismatch is kept. Since each candidate contains the
   piece, the mismatch (volume of the symmetric difference) is simply
   ``V_primitive - V_piece``. A more complex primitive (order sphere < box <
   capsule) replaces a simpler one only if it reduces the mismatch by more
   than ``PREFERENCE_MARGIN`` times the piece volume, so that e.g. a sphere is
   not reported as a zero-length capsule.

Primitive dictionaries (all arrays float64)::

    {"type": "sphere",  "center": (3,), "radius": float}
    {"type": "box",     "center": (3,), "rotation": (3, 3), "half_extents": (3,)}
    {"type": "capsule", "center": (3,), "rotation": (3, 3), "radius": float,
     "half_height": float}

Axis convention: ``rotation`` is a proper rotation (det = +1) whose *columns*
are the primitive's local x, y, z axes expressed in the shape frame; a local
point ``p`` is at ``center + rotation @ p``. A box spans ``|p_i| <=
half_extents[i]``. A capsule's axis is its local **z** axis
(``rotation[:, 2]``): it is the set of points within ``radius`` of the
segment from ``center - half_height * z`` to ``center + half_height * z``
(total length ``2 * (half_height + radius)``). Box and capsule frames come
from the PCA (volume second moments) of the piece, or the shape's own axes
when those give a smaller box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from builder.errors import CollisionError
from shapedb.geometry import surface_mass_properties

CONVEX_REL_TOL = 0.01
"""The shape is convex iff (V_hull - V_mesh) <= this * V_mesh."""

COACD_THRESHOLD = 0.05
"""CoACD concavity threshold (smaller -> more, tighter pieces)."""

PREFERENCE_MARGIN = 0.02
"""A more complex primitive must beat a simpler one by this fraction of the piece volume."""

_PRIMITIVE_ORDER = ("sphere", "box", "capsule")


@dataclass(frozen=True)
class CollisionShape:
    """Collision data of one shape.

    Attributes
    ----------
    pieces : list of (vertices (v, 3) float64, faces (f, 3) int64)
        Convex pieces, each the convex hull of a part, outward-oriented.
    primitives : list of dict
        One bounding primitive per piece, same order (see module docstring).
    method : str
        ``"hull"`` (the shape is convex) or ``"coacd"`` (decomposed).
    """

    pieces: list
    primitives: list
    method: str


def mesh_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume (float) enclosed by a closed triangle mesh: the SDK's surface integral."""
    return float(surface_mass_properties(np.asarray(vertices, dtype=np.float64),
                                         np.asarray(faces, dtype=np.int64)).volume)


def convex_hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Convex hull of a point set as an outward-oriented triangle mesh.

    Parameters
    ----------
    points : (n, 3) float64

    Returns
    -------
    vertices : (v, 3) float64
        Hull vertices only.
    faces : (f, 3) int64
        Triangles indexing ``vertices``, counter-clockwise seen from outside.
    volume : float
        Hull volume.

    Raises
    ------
    CollisionError
        If the points are degenerate (coplanar, too few).
    """
    try:
        hull = ConvexHull(points)
    except QhullError as exc:
        raise CollisionError(f"degenerate point set for a convex hull: {exc}") from exc
    simplices = hull.simplices.copy()
    a, b, c = (points[simplices[:, i]] for i in range(3))
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) < 0.0
    simplices[flip, 1], simplices[flip, 2] = simplices[flip, 2].copy(), simplices[flip, 1].copy()
    used, inverse = np.unique(simplices, return_inverse=True)
    verts = np.ascontiguousarray(points[used], dtype=np.float64)
    return verts, inverse.reshape(-1, 3).astype(np.int64), float(hull.volume)


def _volume_moments(vertices: np.ndarray, faces: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume, centroid (3,) and central second moment (3, 3) of a closed convex mesh."""
    origin = vertices.mean(axis=0)
    v = vertices - origin
    a, b, c = (v[faces[:, i]] for i in range(3))
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0  # tets (origin, a, b, c)
    total = float(vol.sum())
    centroid = (vol[:, None] * (a + b + c)).sum(axis=0) / 4.0 / total
    s = a + b + c
    second = (
        np.einsum("t,ti,tj->ij", vol, a, a)
        + np.einsum("t,ti,tj->ij", vol, b, b)
        + np.einsum("t,ti,tj->ij", vol, c, c)
        + np.einsum("t,ti,tj->ij", vol, s, s)
    ) / 20.0
    central = second - total * np.outer(centroid, centroid)
    return total, centroid + origin, central


def _proper(rotation: np.ndarray) -> np.ndarray:
    """Flip the last column if needed so that det = +1."""
    rotation = np.array(rotation, dtype=np.float64)
    if np.linalg.det(rotation) < 0.0:
        rotation[:, 2] = -rotation[:, 2]
    return rotation


def _candidate_frames(central_moment: np.ndarray) -> list[np.ndarray]:
    """PCA frame (columns by decreasing extent) and the identity frame."""
    _, evecs = np.linalg.eigh(central_moment)
    return [_proper(evecs[:, ::-1]), np.eye(3)]


def fit_sphere(vertices: np.ndarray, centroid: np.ndarray) -> dict:
    """Bounding sphere centred at the piece centroid.

    Parameters
    ----------
    vertices : (v, 3) float64
        Hull vertices of the piece.
    centroid : (3,) float64

    Returns
    -------
    dict
        ``{"type": "sphere", "center": (3,), "radius": float}``.
    """
    radius = float(np.max(np.linalg.norm(vertices - centroid, axis=1)))
    return {"type": "sphere", "center": np.array(centroid, dtype=np.float64), "radius": radius}


def fit_box(vertices: np.ndarray, frames: list[np.ndarray]) -> dict:
    """Smallest bounding box over the candidate frames.

    Parameters
    ----------
    vertices : (v, 3) float64
    frames : list of (3, 3) float64 rotations (columns = box axes)

    Returns
    -------
    dict
        ``{"type": "box", "center": (3,), "rotation": (3, 3), "half_extents": (3,)}``.
    """
    best = None
    for rotation in frames:
        local = vertices @ rotation
        lo, hi = local.min(axis=0), local.max(axis=0)
        volume = float(np.prod(hi - lo))
        if best is None or volume < best[0]:
            best = (volume, rotation, (lo + hi) / 2.0, (hi - lo) / 2.0)
    _, rotation, mid, half = best
    return {
        "type": "box",
        "center": rotation @ mid,
        "rotation": np.array(rotation),
        "half_extents": half,
    }


def fit_capsule(vertices: np.ndarray, centroid: np.ndarray, rotation: np.ndarray) -> dict:
    """Bounding capsule along the main PCA axis through the centroid.

    Parameters
    ----------
    vertices : (v, 3) float64
    centroid : (3,) float64
    rotation : (3, 3) float64
        PCA frame whose first column is the direction of largest extent;
        it is re-ordered so that this direction becomes the capsule's local z.

    Returns
    -------
    dict
        ``{"type": "capsule", "center", "rotation", "radius", "half_height"}``.
    """
    frame = _proper(np.column_stack([rotation[:, 1], rotation[:, 2], rotation[:, 0]]))
    local = (vertices - centroid) @ frame
    radial = np.linalg.norm(local[:, :2], axis=1)
    radius = float(radial.max())
    cap = np.sqrt(np.maximum(radius**2 - radial**2, 0.0))
    # The segment [z_lo, z_hi] must satisfy z_lo - cap <= z <= z_hi + cap for every vertex.
    z_hi = float(np.max(local[:, 2] - cap))
    z_lo = float(np.min(local[:, 2] + cap))
    if z_hi < z_lo:
        z_hi = z_lo = (z_hi + z_lo) / 2.0
    mid = (z_lo + z_hi) / 2.0
    return {
        "type": "capsule",
        "center": centroid + frame[:, 2] * mid,
        "rotation": frame,
        "radius": radius,
        "half_height": (z_hi - z_lo) / 2.0,
    }


def primitive_volume(primitive: dict) -> float:
    """Volume of a primitive dictionary (see module docstring)."""
    kind = primitive["type"]
    if kind == "sphere":
        return 4.0 / 3.0 * math.pi * primitive["radius"] ** 3
    if kind == "box":
        return float(8.0 * np.prod(primitive["half_extents"]))
    if kind == "capsule":
        r, h = primitive["radius"], primitive["half_height"]
        return math.pi * r**2 * 2.0 * h + 4.0 / 3.0 * math.pi * r**3
    raise ValueError(f"unknown primitive type {kind!r}")


def fit_primitive(vertices: np.ndarray, faces: np.ndarray) -> dict:
    """Best bounding primitive of one convex piece by volume mismatch.

    Parameters
    ----------
    vertices : (v, 3) float64
        Hull vertices of the piece.
    faces : (f, 3) int64
        Outward-oriented hull triangles.

    Returns
    -------
    dict
        A sphere, box or capsule dictionary (see module docstring).
    """
    volume, centroid, central = _volume_moments(vertices, faces)
    frames = _candidate_frames(central)
    candidates = {
        "sphere": fit_sphere(vertices, centroid),
        "box": fit_box(vertices, frames),
        "capsule": fit_capsule(vertices, centroid, frames[0]),
    }
    best = candidates[_PRIMITIVE_ORDER[0]]
    best_mismatch = primitive_volume(best) - volume
    for kind in _PRIMITIVE_ORDER[1:]:
        mismatch = primitive_volume(candidates[kind]) - volume
        if mismatch < best_mismatch - PREFERENCE_MARGIN * volume:
            best, best_mismatch = candidates[kind], mismatch
    return best


def _validate(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ((n, 3) float64, (m, 3) int64) copies or raise ValueError."""
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 4:
        raise ValueError(f"vertices must have shape (n>=4, 3), got {v.shape}")
    v = np.array(v, dtype=np.float64)
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices contain NaN or infinite coordinates")
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 4 or not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"faces must be an integer array of shape (m>=4, 3), got {f.shape} {f.dtype}")
    f = np.array(f, dtype=np.int64)
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise ValueError(f"faces index vertices out of range [0, {v.shape[0]})")
    return v, f


def _coacd_parts(
    vertices: np.ndarray, faces: np.ndarray, max_pieces: int, seed: int
) -> list[np.ndarray]:
    """Vertex arrays ((v_i, 3) float64) of the CoACD parts of a surface mesh."""
    try:
        import coacd
    except ImportError as exc:
        raise CollisionError(
            "coacd is not installed; install the builder extra: pip install -e '.[builder]'"
        ) from exc
    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(vertices, faces.astype(np.int32)),
        threshold=COACD_THRESHOLD,
        max_convex_hull=max_pieces,
        seed=seed,
    )
    if not parts:
        raise CollisionError("CoACD returned no convex parts")
    return [np.asarray(part_vertices, dtype=np.float64) for part_vertices, _ in parts]


def collision_shape(
    vertices: np.ndarray, faces: np.ndarray, *, max_pieces: int = 16, seed: int = 0
) -> CollisionShape:
    """Convex pieces and a primitive compound of a closed, outward surface mesh.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int
        Closed, outward-oriented triangle surface.
    max_pieces : int, default 16
        Maximum number of convex pieces (CoACD ``max_convex_hull``), >= 1.
    seed : int, default 0
        CoACD random seed (fixed: the decomposition is deterministic).

    Returns
    -------
    CollisionShape

    Raises
    ------
    ValueError
        On malformed input or a non-positive enclosed volume (open or
        inward-oriented surface).
    CollisionError
        If CoACD is missing or fails, or a piece is degenerate.
    """
    if isinstance(max_pieces, bool) or not isinstance(max_pieces, int) or max_pieces < 1:
        raise ValueError(f"max_pieces must be an int >= 1, got {max_pieces!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    v, f = _validate(vertices, faces)
    volume = mesh_volume(v, f)
    if not volume > 0.0:
        raise ValueError(
            f"enclosed volume is {volume:g} <= 0: the surface must be closed and outward-oriented"
        )
    hull_v, hull_f, hull_volume = convex_hull(v)
    if hull_volume - volume <= CONVEX_REL_TOL * volume:
        pieces, method = [(hull_v, hull_f)], "hull"
    else:
        parts = _coacd_parts(v, f, max_pieces, seed)
        if len(parts) > max_pieces:
            raise CollisionError(f"CoACD returned {len(parts)} > max_pieces={max_pieces} parts")
        pieces = [convex_hull(part)[:2] for part in parts]
        method = "coacd"
    primitives = [fit_primitive(pv, pf) for pv, pf in pieces]
    return CollisionShape(pieces=pieces, primitives=primitives, method=method)
