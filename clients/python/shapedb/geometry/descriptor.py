"""The three descriptors of the paper, computed on a normalized solid."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from shapedb.errors import DescriptorError, NotWatertightError
from shapedb.geometry import native
from shapedb.geometry.frames import Normalization, invert_transform, normalize
from shapedb.geometry.grid import OCCUPANCY_RULES, check_grid, half_side, occupancy
from shapedb.geometry.mass import MassProperties
from shapedb.geometry.mesh import OPEN_MESH_POLICIES, Solid, check_arrays, prepare_solid
from shapedb.geometry.sampling import spacing, surface_samples
from shapedb.geometry.tolerances import DEFAULT_GRID, N_REF
from shapedb.geometry.topology import surface_topology

KINDS = ("moment", "voxel", "improved_voxel")


@dataclass(frozen=True)
class Frame:
    """One admissible frame of a descriptor.

    T : (4, 4) float64, query frame -> normalized frame
    bits : (ceil(n^3/8),) uint8 or None (moment kind)
    centroids : (a, 3) float64 or None (improved_voxel kind only)
    """

    T: np.ndarray
    bits: np.ndarray | None = None
    centroids: np.ndarray | None = None

    @property
    def T_inv(self) -> np.ndarray:
        """(4, 4) float64, normalized frame -> query frame."""
        return invert_transform(self.T)

    @property
    def count(self) -> int:
        """Occupied cells (int), or 0 for the moment kind."""
        return 0 if self.bits is None else int(np.unpackbits(self.bits).sum())


@dataclass(frozen=True)
class Descriptor:
    """A shape descriptor with its admissible frames (canonical first).

    kind : str, one of :data:`KINDS`
    grid : int, cells per axis
    occupancy : str, "surface" or "nodes"
    volume : float, the solid's volume in the query's frame
    center : (3,) float64, its centre of mass in the query's frame
    scale : float, its length scale L = V^(1/3)
    moments : (3,) float64, normalized principal moments, ascending
    frames : tuple of Frame, the admissible frames, canonical first
    flags : dict, {closed, hull_fallback, inverted, degenerate}
    inertia : (3, 3) float64 or None, the exact inertia tensor (unit density,
        about the centre, in the query's frame); None when the wire form had none
    genus : int or None, genus of the closed cleaned surface; None = unknown
    """

    kind: str
    grid: int
    occupancy: str
    volume: float
    center: np.ndarray
    scale: float
    moments: np.ndarray
    frames: tuple[Frame, ...]
    flags: dict[str, Any] = field(default_factory=dict)
    inertia: np.ndarray | None = None
    genus: int | None = None

    def canonical(self) -> Descriptor:
        """The same descriptor with only its canonical frame (what entries store)."""
        return Descriptor(self.kind, self.grid, self.occupancy, self.volume, self.center, self.scale,
                          self.moments, self.frames[:1], dict(self.flags), self.inertia, self.genus)


def moments_inertia(moments: ArrayLike, T: ArrayLike, scale: float) -> np.ndarray:
    """The inertia tensor (3, 3) float64 that principal moments and a frame imply.

    ``J = L^7 M^T diag(l) M`` with ``M = T[:3, :3] = R / L`` and ``L = scale``
    (``docs/descriptors.md``, section 3: ``J = s^-5 R^T diag(l) R``). Exact where
    the frame's rows are eigenvectors; for near-equal moments (a degenerate
    plane) the in-plane axes come from harmonics, and this is off by up to
    about ``DEGENERATE_GAP * l3`` relative. Fixed IEEE operations, element by
    element (no BLAS), so the service's compiled match path computes the same
    bits: ``J_ij = ((M0i l0 M0j + M1i l1 M1j) + M2i l2 M2j) * L7`` for
    ``i <= j``, mirrored, with ``L7 = ((L2 L2) L2) L`` and ``L2 = L L``.
    """
    m = [[float(x) for x in row[:3]] for row in np.asarray(T, dtype=np.float64)[:3].tolist()]
    l0, l1, l2 = (float(x) for x in np.asarray(moments, dtype=np.float64))
    sc = float(scale)
    sc2 = sc * sc
    sc7 = sc2 * sc2 * sc2 * sc
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(i, 3):
            v = (m[0][i] * l0 * m[0][j] + m[1][i] * l1 * m[1][j] + m[2][i] * l2 * m[2][j]) * sc7
            out[i, j] = out[j, i] = v
    return out


def query_mass(desc: Descriptor) -> MassProperties:
    """The query's own mass properties (unit density, its frame) from its descriptor.

    Volume and centre are the descriptor's; the inertia is the exact tensor it
    carries, or, for a descriptor without one, :func:`moments_inertia` of its
    canonical frame.
    """
    inertia = desc.inertia if desc.inertia is not None else moments_inertia(desc.moments, desc.frames[0].T,
                                                                            desc.scale)
    return MassProperties(float(desc.volume), np.asarray(desc.center, dtype=np.float64), inertia)


def check_kind(kind: str, occupancy_rule: str) -> None:
    """Raise DescriptorError unless ``kind`` and ``occupancy_rule`` are known."""
    if kind not in KINDS:
        raise DescriptorError(f"kind must be one of {KINDS}, got {kind!r}")
    if occupancy_rule not in OCCUPANCY_RULES:
        raise DescriptorError(f"occupancy must be one of {OCCUPANCY_RULES}, got {occupancy_rule!r}")


def _samples(solid: Solid, grid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = solid.mass
    s = m.volume ** (-1.0 / 3.0)
    q_vertices = s * (solid.vertices - m.center)
    q_faces = solid.faces
    r_max = float(np.max(np.linalg.norm(q_vertices, axis=1)))
    pts, w = surface_samples(q_vertices, q_faces, spacing(r_max, grid))
    return q_vertices, pts, w


def describe_solid(solid: Solid, kind: str = "improved_voxel", grid: int = DEFAULT_GRID,
                   occupancy_rule: str = "surface", norm: Normalization | None = None) -> Descriptor:
    """Descriptor of a prepared solid.

    Parameters
    ----------
    solid : Solid
    kind : {"moment", "voxel", "improved_voxel"}
    grid : int, cells per axis
    occupancy_rule : {"surface", "nodes"}
    norm : Normalization, optional, reused when given

    Returns
    -------
    Descriptor
    """
    check_kind(kind, occupancy_rule)
    grid = check_grid(grid)
    q_vertices, ref_pts, ref_w = _samples(solid, N_REF)
    if norm is None:
        norm = normalize(solid.mass, ref_pts, ref_w)
    if kind != "moment" and occupancy_rule == "surface" and grid > N_REF:
        _, pts, w = _samples(solid, grid)
    else:
        pts, w = ref_pts, ref_w
    frames = []
    for i, rot in enumerate(norm.rotations):
        T = norm.transform(i)
        if kind == "moment":
            frames.append(Frame(T))
            continue
        v_frame = q_vertices @ rot.T
        half = half_side(v_frame)
        if occupancy_rule == "surface":
            bits, cent = occupancy(pts @ rot.T, w, half, grid)
        else:
            bits, cent = occupancy(v_frame, None, half, grid)
        frames.append(Frame(T, bits, cent if kind == "improved_voxel" else None))
    flags = {
        "closed": solid.closed,
        "hull_fallback": solid.hull_fallback,
        "inverted": solid.inverted,
        "degenerate": norm.degenerate,
    }
    return Descriptor(kind, grid, occupancy_rule, solid.mass.volume, solid.mass.center.copy(),
                      float(1.0 / norm.scale), norm.moments.copy(), tuple(frames), flags,
                      solid.mass.inertia.copy(), solid_genus(solid))


def solid_genus(solid: Solid) -> int | None:
    """Genus (int) of a prepared solid's surface, or None if it is not a closed orientable one."""
    try:
        return int(surface_topology(solid.faces, len(solid.vertices))[1])
    except ValueError:  # not reached for a prepared solid (closed and oriented by construction)
        return None


def describe(vertices: ArrayLike, faces: ArrayLike, kind: str = "improved_voxel", grid: int = DEFAULT_GRID,
             occupancy: str = "surface", open_mesh: str = "hull", backend: str | None = None) -> Descriptor:
    """Validate a surface mesh and compute its descriptor.

    Parameters
    ----------
    vertices : (n, 3) float64 array_like
    faces : (m, 3) int64 array_like
    kind, grid, occupancy : see :func:`describe_solid`
    open_mesh : {"hull", "reject"}
    backend : {"c", "numpy"} or None
        None: the active one (``shapedb.describe_backend``, see
        :mod:`shapedb.geometry.native`). The C path computes the same
        descriptor; it hands the call to numpy for an open mesh under
        ``open_mesh="hull"`` (the convex hull is computed in numpy), for
        invalid options (so the error is numpy's) and past a C context limit.

    Returns
    -------
    Descriptor
    """
    if native.active_backend(backend) == "c":
        desc = _c_describe(vertices, faces, kind, grid, occupancy, open_mesh)
        if desc is not None:
            return desc
    return describe_solid(prepare_solid(vertices, faces, open_mesh), kind, grid, occupancy)


def _c_describe(vertices: ArrayLike, faces: ArrayLike, kind: str, grid: int, occupancy_rule: str,
                open_mesh: str) -> Descriptor | None:
    """:func:`describe` on the C path, or None where it hands the call to numpy."""
    if open_mesh not in OPEN_MESH_POLICIES or kind not in KINDS or occupancy_rule not in OCCUPANCY_RULES:
        return None
    try:
        grid = check_grid(grid)
    except DescriptorError:
        return None
    v, f = check_arrays(vertices, faces)  # the numpy path's checks, messages and conversions
    try:
        raw = native.c_describe(np.ascontiguousarray(v), np.ascontiguousarray(f), kind, grid, occupancy_rule)
    except NotWatertightError:
        if open_mesh == "hull":
            return None
        raise
    if raw is None:
        return None
    volume, center, scale, moments, c_frames, inertia, genus, closed, hull_fallback, inverted, degenerate = raw
    frames = tuple(Frame(np.frombuffer(T).reshape(4, 4),
                         None if bits is None else np.frombuffer(bits, dtype=np.uint8),
                         None if cent is None else np.frombuffer(cent).reshape(-1, 3))
                   for T, bits, cent in c_frames)
    flags = {"closed": bool(closed), "hull_fallback": bool(hull_fallback), "inverted": bool(inverted),
             "degenerate": degenerate}
    return Descriptor(kind, grid, occupancy_rule, volume, np.frombuffer(center), scale, np.frombuffer(moments),
                      frames, flags, None if inertia is None else np.frombuffer(inertia).reshape(3, 3), genus)


def normalization_of(solid: Solid) -> Normalization:
    """The normalization (all admissible frames) of a prepared solid."""
    _, pts, w = _samples(solid, N_REF)
    return normalize(solid.mass, pts, w)
