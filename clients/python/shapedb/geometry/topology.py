"""Topology of a closed surface: components and genus (``docs/descriptors.md``, section 4).

For a closed, consistently oriented, edge-manifold triangle surface (what
:func:`shapedb.geometry.prepare_solid` returns), with ``F`` faces,
``E = 3F / 2`` edges, ``C`` edge-connected components and ``V*`` vertex fans
(a vertex shared by two surfaces that touch only there counts once per fan,
which makes the surface a 2-manifold): ``chi = V* - E + F`` and the genus
(summed over components) is ``g = C - chi / 2``, an integer >= 0. Integers
only: the C client computes the same numbers.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def _twins(faces, n_vertices):
    """Half-edge h = 3 f + c (from corner c to c + 1 of face f) -> its opposite half-edge, (3m,) int64."""
    a = faces.reshape(-1)
    b = faces[:, [1, 2, 0]].reshape(-1)
    key = a * n_vertices + b
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    pos = np.searchsorted(sorted_key, b * n_vertices + a)
    pos = np.minimum(pos, len(key) - 1)
    if not np.array_equal(sorted_key[pos], b * n_vertices + a):
        raise ValueError("the surface is not closed: a half-edge has no opposite")
    return order[pos]


def _count_cycles(perm):
    """Number of cycles of a permutation (n,) int64, by pointer doubling."""
    n = len(perm)
    lab = np.arange(n, dtype=np.int64)
    p = perm.copy()
    steps = 1
    while steps < n:
        lab = np.minimum(lab, lab[p])
        p = p[p]
        steps *= 2
    lab = np.minimum(lab, lab[p])
    return int(np.count_nonzero(lab == np.arange(n)))


def _count_components(u, v, n):
    """Connected components of n nodes under the edges (u_i, v_i), (k,) int64 each."""
    lab = np.arange(n, dtype=np.int64)
    while True:
        lu, lv = lab[u], lab[v]
        differ = lu != lv
        if not differ.any():
            break
        lo = np.minimum(lu[differ], lv[differ])
        np.minimum.at(lab, lu[differ], lo)
        np.minimum.at(lab, lv[differ], lo)
        while True:
            nxt = lab[lab]
            if np.array_equal(nxt, lab):
                break
            lab = nxt
    return int(np.count_nonzero(lab == np.arange(n)))


def surface_topology(faces: ArrayLike, n_vertices: int) -> tuple[int, int]:
    """Components and genus of a closed, consistently oriented, edge-manifold surface.

    Parameters
    ----------
    faces : (m, 3) int64, every directed edge once and its reverse once
    n_vertices : int

    Returns
    -------
    components : int, edge-connected components C
    genus : int, C - chi / 2 with chi = V* - E + F (V* the vertex fans)
    """
    faces = np.asarray(faces, dtype=np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ValueError(f"faces must be (m > 0, 3) int64, got shape {faces.shape}")
    m = len(faces)
    twin = _twins(faces, int(n_vertices))
    h = np.arange(3 * m, dtype=np.int64)
    # Around the start vertex a of h = (a -> b): its twin (b -> a), then the next half-edge of
    # the twin's face starts at a again. The cycles of this permutation are the fans.
    fans = _count_cycles(3 * (twin // 3) + (twin % 3 + 1) % 3)
    components = _count_components(h // 3, twin // 3, m)
    chi2 = 2 * fans - m  # 2 chi = 2 (V* - 3m/2 + m); every closed orientable component has an even chi
    if chi2 % 4:
        raise ValueError(f"Euler characteristic {chi2 / 2} is odd: not a closed orientable surface")
    return components, components - chi2 // 4
