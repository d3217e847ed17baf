"""Mass properties by exact integrals (unit density).

Surface integrals over a closed triangle mesh, and sums over a tetrahedral
mesh; both are exact for the same polyhedral solid (``docs/descriptors.md``,
section 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class MassProperties:
    """Mass properties at unit density.

    volume : float
    center : (3,) float64, centre of mass
    inertia : (3, 3) float64, inertia tensor about the centre of mass
    """

    volume: float
    center: np.ndarray
    inertia: np.ndarray

    def scaled(self, density: float) -> tuple[float, np.ndarray]:
        """Mass (float) and inertia (3, 3) float64 for a given density."""
        return density * self.volume, density * self.inertia


def _finish(volume, first, second, origin):
    m = first / volume
    second_c = second - volume * np.outer(m, m)
    inertia = np.trace(second_c) * np.eye(3) - second_c
    return MassProperties(float(volume), origin + m, 0.5 * (inertia + inertia.T))


def _second_moment(v, pts_sum, outer_sum):
    """sum_k v_k / 20 (outer_sum_k + s_k s_k^T) for (k,) v, (k,3) s, (k,3,3) outer."""
    return (v[:, None, None] * (outer_sum + pts_sum[:, :, None] * pts_sum[:, None, :])).sum(axis=0) / 20.0


def surface_mass_properties(vertices: np.ndarray, faces: np.ndarray) -> MassProperties:
    """Mass properties of the solid bounded by a closed, outward triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64

    Returns
    -------
    MassProperties
        Volume is signed: negative for an inward-oriented surface.
    """
    origin = vertices[0]
    a = vertices[faces[:, 0]] - origin
    b = vertices[faces[:, 1]] - origin
    c = vertices[faces[:, 2]] - origin
    v = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    volume = v.sum()
    s = a + b + c
    first = (v[:, None] * s).sum(axis=0) / 4.0
    outer = np.einsum("ki,kj->kij", a, a) + np.einsum("ki,kj->kij", b, b) + np.einsum("ki,kj->kij", c, c)
    second = _second_moment(v, s, outer)
    if volume == 0.0:
        return MassProperties(0.0, origin.copy(), np.zeros((3, 3)))
    return _finish(volume, first, second, origin)


def tet_volumes(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volumes (k,) float64 of tetrahedra (k, 4) int64 over vertices (n, 3) float64."""
    p0 = vertices[tets[:, 0]]
    return np.einsum(
        "ij,ij->i", vertices[tets[:, 1]] - p0, np.cross(vertices[tets[:, 2]] - p0, vertices[tets[:, 3]] - p0)
    ) / 6.0


def tet_mass_properties(vertices: ArrayLike, tets: ArrayLike) -> MassProperties:
    """Mass properties of a tetrahedral mesh.

    Parameters
    ----------
    vertices : (n, 3) float64
    tets : (k, 4) int64, positively oriented

    Returns
    -------
    MassProperties
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or tets.ndim != 2 or tets.shape[1] != 4 or len(tets) == 0:
        raise ValueError(f"need (n, 3) vertices and (k>0, 4) tets, got {vertices.shape} and {tets.shape}")
    origin = vertices[tets[0, 0]]
    p = vertices[tets] - origin  # (k, 4, 3)
    v = tet_volumes(vertices, tets)
    s = p.sum(axis=1)
    first = (v[:, None] * s).sum(axis=0) / 4.0
    outer = np.einsum("kpi,kpj->kij", p, p)
    second = _second_moment(v, s, outer)
    return _finish(v.sum(), first, second, origin)
