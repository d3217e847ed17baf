"""Convex pieces of a ring-like shape by angular sectors (torus, tube).

CoACD takes 4-7 s per non-convex shape, which alone would exceed the build
budget of the ``paper`` preset (``docs/shapes.md``). The generated torus and
tube families are rotationally structured about their z axis (in the frame
they are generated in), and their surfaces are meshed with ``SECTIONS``
equal angular sections, so the exact decomposition into ``n`` angular
sectors is known: each sector's piece is the convex hull of the surface
vertices whose (unscaled) angle lies in the closed sector. The hull of a
sector over-covers the inner arc by its sagitta, ``r_in (1 - cos(pi / n))``
(under 2 % of the inner radius at n = 16). Pieces and primitives are then
exactly what :func:`builder.collision.collision_shape` returns for CoACD
parts (``convex_hull`` and ``fit_primitive``), with ``method="sectors"``.
"""

from __future__ import annotations

import math

import numpy as np

from builder.collision import CollisionShape, convex_hull, fit_primitive
from builder.errors import CollisionError

ANGLE_TOL = 1e-9
"""Vertices within this angle (rad) of a sector boundary belong to both sectors."""


def sector_pieces(vertices, y_scale, n_sectors):
    """Vertex index sets of the angular sectors about z.

    Parameters
    ----------
    vertices : (n, 3) float64, in the generating frame (axis z)
    y_scale : float, the family's scale along y (angles are taken after undoing it)
    n_sectors : int >= 3

    Returns
    -------
    list of (k_i,) int64 index arrays, one per sector
    """
    if isinstance(n_sectors, bool) or not isinstance(n_sectors, int) or n_sectors < 3:
        raise ValueError(f"n_sectors must be an int >= 3, got {n_sectors!r}")
    angle = np.mod(np.arctan2(vertices[:, 1] / y_scale, vertices[:, 0]), 2.0 * math.pi)
    width = 2.0 * math.pi / n_sectors
    out = []
    for i in range(n_sectors):
        lo = i * width
        d_lo = np.mod(angle - lo + ANGLE_TOL, 2.0 * math.pi) - ANGLE_TOL   # angle past lo
        inside = (d_lo >= -ANGLE_TOL) & (d_lo <= width + ANGLE_TOL)
        out.append(np.flatnonzero(inside))
    return out


def sector_collision_shape(vertices, T, y_scale, n_sectors):
    """Collision shape of a ring-like surface, in the frame given by T.

    Parameters
    ----------
    vertices : (n, 3) float64, the surface in its generating frame (axis z)
    T : (4, 4) float64, similarity mapping the generating frame to the output frame
    y_scale : float, the family's y scale
    n_sectors : int >= 3

    Returns
    -------
    CollisionShape with ``method="sectors"``, pieces and primitives in T's frame.

    Raises
    ------
    CollisionError if a sector holds a degenerate point set.
    """
    mapped = vertices @ T[:3, :3].T + T[:3, 3]
    pieces = []
    for idx in sector_pieces(vertices, y_scale, n_sectors):
        if len(idx) < 4:
            raise CollisionError(f"a sector holds only {len(idx)} vertices; use fewer sectors")
        pv, pf, _ = convex_hull(mapped[idx])
        pieces.append((pv, pf))
    primitives = [fit_primitive(pv, pf) for pv, pf in pieces]
    return CollisionShape(pieces=pieces, primitives=primitives, method="sectors")
