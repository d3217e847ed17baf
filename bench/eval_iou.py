"""Volumetric IoU of closed surfaces by ray parity on a regular grid.

Method
------
The grid is ``n^3`` cell centres on the axis-aligned bounding box of the
*first* solid ``A`` (the normalized query), shifted by a fixed irrational
fraction of a cell (:data:`JITTER`) so that no ray passes through a mesh
vertex or edge of the generated shapes. Membership of a centre in a solid is
the parity of the crossings of the vertical ray below it with the solid's
triangles: the crossings of every (triangle, column) pair whose 2D projection
contains the column are found with vectorized barycentric tests, and a
cumulative sum along each column turns crossings into inside flags, exactly
(no voxelization of the surface). Then

``I = V_A * |A and B| / |A|`` (the fraction of ``A``'s grid points inside
``B``, times ``A``'s exact volume) and ``IoU = I / (V_A + V_B - I)`` with the
exact volumes. ``B`` outside ``A``'s box does not touch ``A and B``, so the box
of ``A`` is enough. Its accuracy is measured against analytic boxes by
:func:`analytic_check` (reported in ``docs/evaluation/report.md``).

Many solids ``B`` at once: their triangles are concatenated with an owner
index and one pass fills an ``(N, n^3)`` membership array.
"""

from __future__ import annotations

import numpy as np

JITTER = np.array([0.1234567 * np.sqrt(2.0) % 1.0, 0.7654321 * np.sqrt(3.0) % 1.0, 0.5 * np.sqrt(5.0) % 1.0]) - 0.5
"""Offset of the cell centres, in cells, per axis (fixed, irrational-looking)."""
PAD_REL = 1e-3
"""The grid box is the bounding box of A grown by this fraction of its size per side."""


class ParityGrid:
    """Cell centres ``n^3`` on a box, and membership of closed surfaces.

    Parameters
    ----------
    lo, hi : (3,) float64, box corners
    n : int, cells per axis
    """

    def __init__(self, lo, hi, n=64):
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        pad = PAD_REL * (hi - lo)
        self.lo, self.hi, self.n = lo - pad, hi + pad, int(n)
        self.h = (self.hi - self.lo) / self.n
        self.first = self.lo + (0.5 + JITTER * 0.2) * self.h  # centre of cell 0 per axis

    @classmethod
    def around(cls, vertices, n=64):
        """Grid on the bounding box of ``vertices (p, 3)``."""
        v = np.asarray(vertices, dtype=np.float64)
        return cls(v.min(axis=0), v.max(axis=0), n)

    @property
    def cell_volume(self):
        return float(np.prod(self.h))

    def inside_many(self, vertices, faces, owner, n_owners):
        """Membership of the centres in each of several closed surfaces.

        Parameters
        ----------
        vertices : (p, 3) float64, all surfaces' vertices stacked
        faces : (m, 3) int64, indexing ``vertices``
        owner : (m,) int64, the surface (0..n_owners-1) of each face
        n_owners : int

        Returns
        -------
        (n_owners, n, n, n) bool, axes (owner, x, y, z)
        """
        n = self.n
        tri = np.asarray(vertices, dtype=np.float64)[faces]  # (m, 3, 3)
        x0, y0, z0 = self.first
        hx, hy, hz = self.h
        ix0 = np.ceil((tri[:, :, 0].min(axis=1) - x0) / hx).astype(np.int64).clip(0, n)
        ix1 = np.floor((tri[:, :, 0].max(axis=1) - x0) / hx).astype(np.int64).clip(-1, n - 1)
        iy0 = np.ceil((tri[:, :, 1].min(axis=1) - y0) / hy).astype(np.int64).clip(0, n)
        iy1 = np.floor((tri[:, :, 1].max(axis=1) - y0) / hy).astype(np.int64).clip(-1, n - 1)
        nx = np.maximum(0, ix1 - ix0 + 1)
        ny = np.maximum(0, iy1 - iy0 + 1)
        counts = nx * ny
        size = n_owners * n * n * (n + 1)
        toggles = np.zeros(size, dtype=np.int64)
        total = int(counts.sum())
        if total:
            t = np.repeat(np.arange(len(tri)), counts)
            k = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
            ix = ix0[t] + k // ny[t]
            iy = iy0[t] + k % ny[t]
            px, py = x0 + ix * hx, y0 + iy * hy
            a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
            d = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
            w1 = ((px - a[:, 0]) * (c[:, 1] - a[:, 1]) - (py - a[:, 1]) * (c[:, 0] - a[:, 0]))
            w2 = ((b[:, 0] - a[:, 0]) * (py - a[:, 1]) - (b[:, 1] - a[:, 1]) * (px - a[:, 0]))
            w0 = d - w1 - w2
            sgn = np.sign(d)
            hit = (d != 0) & (w0 * sgn >= 0) & (w1 * sgn >= 0) & (w2 * sgn >= 0)
            t, ix, iy = t[hit], ix[hit], iy[hit]
            dd = d[hit]
            z = (w0[hit] * a[hit, 2] + w1[hit] * b[hit, 2] + w2[hit] * c[hit, 2]) / dd
            kz = np.ceil((z - z0) / hz).astype(np.int64).clip(0, n)
            flat = (np.asarray(owner)[t] * (n * n) + ix * n + iy) * (n + 1) + kz
            toggles = np.bincount(flat, minlength=size)
        odd = (toggles & 1).astype(np.uint8).reshape(n_owners, n * n, n + 1)[:, :, :n]
        inside = np.bitwise_xor.accumulate(odd, axis=2).astype(bool)
        return inside.reshape(n_owners, n, n, n)

    def inside(self, vertices, faces):
        """``(n, n, n) bool``: centres inside one closed surface."""
        f = np.asarray(faces, dtype=np.int64)
        return self.inside_many(vertices, f, np.zeros(len(f), dtype=np.int64), 1)[0]


def iou_from_counts(n_a, n_ab, vol_a, vol_b):
    """IoU from grid counts (``|A|``, ``|A and B|``) on A's box and exact volumes (floats or arrays)."""
    inter = vol_a * np.asarray(n_ab, dtype=np.float64) / max(int(n_a), 1)
    return inter / (vol_a + np.asarray(vol_b, dtype=np.float64) - inter)


class StackedSurfaces:
    """Several closed surfaces stacked for :meth:`ParityGrid.inside_many`.

    Parameters
    ----------
    meshes : list of (vertices (p_i, 3) float64, faces (m_i, 3) int)
    volumes : (N,) float64, their exact volumes
    """

    def __init__(self, meshes, volumes):
        offs = np.cumsum([0] + [len(v) for v, _ in meshes])
        self.vertices = np.vstack([v for v, _ in meshes]).astype(np.float64)
        self.faces = np.vstack([np.asarray(f, dtype=np.int64) + o for (_, f), o in zip(meshes, offs[:-1])])
        self.owner = np.repeat(np.arange(len(meshes)), [len(f) for _, f in meshes])
        self.face_start = np.cumsum([0] + [len(f) for _, f in meshes])
        self.volumes = np.asarray(volumes, dtype=np.float64)

    def __len__(self):
        return len(self.volumes)

    def subset(self, ids):
        """(vertices, faces, owner, n) of the surfaces ``ids`` (owner renumbered 0..len(ids)-1)."""
        ids = np.asarray(ids, dtype=np.int64)
        rows = np.concatenate([np.arange(self.face_start[i], self.face_start[i + 1]) for i in ids])
        owner = np.repeat(np.arange(len(ids)), self.face_start[ids + 1] - self.face_start[ids])
        return self.vertices, self.faces[rows], owner, len(ids)


def iou_against(a_vertices, a_faces, a_volume, stacked, ids=None, n=64, block=64):
    """IoU of solid A against the stacked solids ``ids`` (all when None) on A's grid.

    Parameters
    ----------
    a_vertices : (p, 3) float64, a_faces : (m, 3) int, a_volume : float
    stacked : StackedSurfaces
    ids : (k,) int or None
    n : int, grid cells per axis
    block : int, surfaces per vectorized pass (bounds memory)

    Returns
    -------
    (k,) float64
    """
    grid = ParityGrid.around(a_vertices, n)
    in_a = grid.inside(a_vertices, a_faces)
    n_a = int(in_a.sum())
    ids = np.arange(len(stacked)) if ids is None else np.asarray(ids, dtype=np.int64)
    out = np.empty(len(ids), dtype=np.float64)
    flat_a = in_a.reshape(-1)
    for s in range(0, len(ids), block):
        part = ids[s:s + block]
        inside = grid.inside_many(*stacked.subset(part)).reshape(len(part), -1)
        n_ab = (inside & flat_a).sum(axis=1)
        out[s:s + block] = iou_from_counts(n_a, n_ab, a_volume, stacked.volumes[part])
    return out


def _box_mesh(lo, hi):
    import trimesh.creation

    m = trimesh.creation.box(extents=np.asarray(hi) - np.asarray(lo))
    return np.asarray(m.vertices) + (np.asarray(hi) + np.asarray(lo)) / 2, np.asarray(m.faces, dtype=np.int64)


def analytic_check(n=64, seed=0, cases=20):
    """Error of the method on pairs of boxes with analytic IoU, under a common random rotation.

    Returns
    -------
    dict: ``max_abs`` and ``mean_abs`` error, ``cases``, and the rows
    ``(analytic, measured)`` as lists.
    """
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(cases):
        ha = rng.uniform(0.1, 1.0, 3)
        hb = ha * rng.uniform(0.6, 1.4, 3)
        off = rng.uniform(-0.5, 0.5, 3) * ha
        lo_i, hi_i = np.maximum(-ha, off - hb), np.minimum(ha, off + hb)
        inter = float(np.prod(np.clip(hi_i - lo_i, 0, None)))
        va, vb = float(np.prod(2 * ha)), float(np.prod(2 * hb))
        exact = inter / (va + vb - inter)
        R = Rotation.random(random_state=rng).as_matrix()
        av, af = _box_mesh(-ha, ha)
        bv, bf = _box_mesh(off - hb, off + hb)
        st = StackedSurfaces([(bv @ R.T, bf)], [vb])
        got = float(iou_against(av @ R.T, af, va, st, n=n)[0])
        rows.append((exact, got))
    err = np.abs(np.diff(np.asarray(rows), axis=1))
    return {"cases": cases, "n": n, "max_abs": float(err.max()), "mean_abs": float(err.mean()),
            "rows": [list(r) for r in rows]}
