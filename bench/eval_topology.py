"""Topology terms of closed surfaces for the evaluation: genus and convexity.

Genus
    From the Euler characteristic of the closed, cleaned surface (equal
    vertices merged by :func:`shapedb.geometry.mesh.clean`): per connected
    component ``chi = V - E + F = 2 - 2 g``, so ``g = (2 c - chi) / 2`` over
    ``c`` components. A surface that is not closed has no genus (ValueError).
Convexity
    ``V / V_hull``, the solid's volume over its convex hull's (1 for a convex
    solid); a solid is convex when it is at least ``1 - CONVEX_TOL``.

A *topology mismatch* is a query whose genus differs from the genus of the
entry that answers it; a *holed answer to a convex query* is a convex query
(convexity >= 1 - CONVEX_TOL, hence genus 0) answered by an entry of genus > 0.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from shapedb.geometry.mesh import check_arrays, clean, is_closed

CONVEX_TOL = 1e-3
"""Relative volume deficit to the convex hull under which a solid counts as convex."""


def genus(vertices, faces):
    """Total genus (int) of a closed triangle surface ``(n, 3) float64`` / ``(m, 3) int64``.

    Raises
    ------
    ValueError
        If the surface is not closed (every edge in two faces of opposite direction), or its
        Euler characteristic gives no integer genus.
    """
    v, f = check_arrays(vertices, faces)
    v, f = clean(v, f)
    if not is_closed(f, len(v)):
        raise ValueError("genus needs a closed surface: some edge is not shared by exactly two opposite faces")
    n_v, n_f = len(v), len(f)
    n_e = 3 * n_f // 2
    chi = n_v - n_e + n_f
    edges = np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    adj = scipy.sparse.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_v, n_v))
    n_comp = int(scipy.sparse.csgraph.connected_components(adj, directed=False)[0])
    twice = 2 * n_comp - chi
    if twice < 0 or twice % 2:
        raise ValueError(f"Euler characteristic {chi} over {n_comp} components gives no integer genus")
    return twice // 2


def convexity(vertices, faces):
    """``V / V_hull`` (float in (0, 1]) of a closed surface ``(n, 3) float64`` / ``(m, 3) int64``."""
    import trimesh

    m = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64), process=False)
    hull = m.convex_hull.volume
    return float(abs(m.volume) / hull) if hull > 0 else float("nan")


def topology(vertices, faces):
    """``{"genus": int, "convexity": float, "convex": bool}`` of a closed surface."""
    c = convexity(vertices, faces)
    return {"genus": genus(vertices, faces), "convexity": c, "convex": bool(c >= 1.0 - CONVEX_TOL)}


def mismatch(query, entry):
    """Flags comparing a query's and an entry's :func:`topology` dicts.

    Returns
    -------
    dict: ``genus_mismatch`` (bool), ``holed_for_convex`` (bool: convex query, entry of genus > 0)
    """
    return {"genus_mismatch": bool(query["genus"] != entry["genus"]),
            "holed_for_convex": bool(query["convex"] and entry["genus"] > 0)}
