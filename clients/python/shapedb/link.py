"""Barycentric link of surface points to a tetrahedral mesh (paper, equation 7).

Each point is expressed as a weighted sum of the four vertices of the
tetrahedron that contains it, or, when no tetrahedron contains it, of the
nearest one (weights clamped to the tetrahedron and renormalized, so they
are non-negative and sum to 1).

The search (:func:`link_points`) answers what testing every point against every
tet answers (:func:`link_points_exhaustive`), from fewer pairs:

* inside: a point is tested against the tets whose bounding box, widened by
  :data:`BOX_MARGIN` of its extent, holds it. A tet whose weights are all >=
  ``-INSIDE_TOL`` lies in that box: with weights ``l_i >= -tol`` summing to 1,
  ``p_x - max_i x_i = sum_i l_i (x_i - max x) <= 3 tol (max x - min x)`` (at most
  three weights are negative), and likewise below. So the tet of largest smallest
  weight among them is the exhaustive search's, the lowest index on a tie in both.
* outside every tet: the exhaustive search takes the tet whose clamped,
  renormalized weights give the point nearest to the query. That point lies in
  the tet, so its distance is at least the distance ``b_t`` to the tet's widened
  box. The tets of the smallest ``b_t`` give an upper bound ``d`` of the answer's
  distance; only the tets with ``b_t <= d`` (relative slack 1e-9) are evaluated:
  every other one is strictly farther, so it can neither win nor tie.

Each (point, tet) pair is evaluated with the exhaustive search's arithmetic, so the
answers are the same, indices included.

Which boxes are looked at: with many (point, tet) pairs (:data:`GRID_MIN_PAIRS`), a
uniform grid of cells about the size of a tet's box lists the tets whose widened box
overlaps each cell (:class:`_Grid`); a point looks at the tets of its cell (inside), or
of the cells of the cube ``p +- d`` (outside, ``d`` the bound from its cell's tets).
Otherwise, or when the cell is empty or the cube spans more than three cells per axis,
every box is tested.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

#: Barycentric weights down to this are "inside" (absorbs rounding on faces).
INSIDE_TOL = 1e-9
#: Points processed per block (bounds memory to block x tets).
BLOCK = 256


class SurfaceLink(NamedTuple):
    """The barycentric link of n points (a surface's vertices) to a tet mesh.

    tets : (n,) int64, the tetrahedron of each point
    weights : (n, 4) float64, its barycentric weights (non-negative, rows sum to 1)

    Barycentric weights do not change under affine maps, so a link computed in one frame holds in
    every frame the tet mesh and the points are mapped to together (similarity, axis stretch).
    It unpacks as the pair ``(tets, weights)``.
    """

    tets: np.ndarray
    weights: np.ndarray


#: Widening of each tet's bounding box, relative to its extent per axis: above the 3 INSIDE_TOL a
#: containing tet can lie outside its box by (module docstring), with room for the rounding of the
#: barycentric weights of slivers (a tet farther out than this has a weight below about -BOX_MARGIN / 3).
BOX_MARGIN = 1e-4


def _points_and_corners(points: ArrayLike, tet_vertices: ArrayLike,
                        tets: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(points (s, 3) float64, corners (q, 4, 3) float64); ValueError for points of another shape."""
    pts = np.asarray(points, dtype=np.float64)
    tv = np.asarray(tet_vertices, dtype=np.float64)
    tt = np.asarray(tets, dtype=np.int64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be (s, 3), got {pts.shape}")
    return pts, tv[tt]


def _prepare(points: ArrayLike, tet_vertices: ArrayLike,
             tets: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(points (s, 3) float64, corners (q, 4, 3) float64, p0 (q, 3) float64, inverse edge matrices (q, 3, 3))."""
    pts, corners = _points_and_corners(points, tet_vertices, tets)
    p0 = corners[:, 0]
    m = np.stack([corners[:, 1] - p0, corners[:, 2] - p0, corners[:, 3] - p0], axis=2)
    return pts, corners, p0, np.linalg.inv(m)


def _exhaustive(pts: np.ndarray, corners: np.ndarray, p0: np.ndarray,
                minv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every point against every tet, :data:`BLOCK` points at a time (see :func:`link_points`)."""
    index = np.empty(len(pts), dtype=np.int64)
    weights = np.empty((len(pts), 4))
    inside = np.empty(len(pts), dtype=bool)
    for start in range(0, len(pts), BLOCK):
        p = pts[start:start + BLOCK]
        lam = np.einsum("qij,sqj->sqi", minv, p[:, None, :] - p0[None, :, :])  # (s, q, 3)
        bary = np.concatenate([1.0 - lam.sum(axis=2, keepdims=True), lam], axis=2)
        worst = bary.min(axis=2)  # > -tol means inside
        best = np.argmax(worst, axis=1)
        ok = worst[np.arange(len(p)), best] >= -INSIDE_TOL
        # Outside every tet: the tet whose clamped-barycentric point is nearest.
        far = np.flatnonzero(~ok)
        if len(far):
            wc = np.clip(bary[far], 0.0, None)
            wc /= wc.sum(axis=2, keepdims=True)
            proj = np.einsum("sqk,qkd->sqd", wc, corners)
            best[far] = np.argmin(np.linalg.norm(proj - p[far][:, None, :], axis=2), axis=1)
        w = bary[np.arange(len(p)), best]
        w = np.clip(w, 0.0, None)
        w /= w.sum(axis=1, keepdims=True)
        index[start:start + BLOCK] = best
        weights[start:start + BLOCK] = w
        inside[start:start + BLOCK] = ok
    return index, weights, inside


def link_points_exhaustive(points: ArrayLike, tet_vertices: ArrayLike,
                           tets: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`link_points` by testing every point against every tet (memory BLOCK x q x 4 floats).

    The reference of the tests and the baseline of ``bench/bench_link.py``; :func:`link_points`
    answers the same. Same parameters and results.
    """
    return _exhaustive(*_prepare(points, tet_vertices, tets))


def _boxes(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each tet's bounding box widened by :data:`BOX_MARGIN` of its extent: (lo (q, 3), hi (q, 3)) float64."""
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    pad = BOX_MARGIN * (hi - lo)
    return lo - pad, hi + pad


#: Cells per median tet box edge of the tet grid, and the most cells along an axis.
GRID_FILL = 1.0
GRID_MAX = 96
#: A grid whose tets register in more than this many cells each on average is not used.
GRID_MAX_REGISTRATIONS = 40
#: Below this many (point, tet) pairs every tet's box is tested (cheaper than building the grid).
GRID_MIN_PAIRS = 100_000


class _Grid:
    """A uniform grid of cells, each listing the tets whose widened box overlaps it (ascending).

    A box holding a point overlaps the point's cell, and a box within distance d of a point
    overlaps a cell of the cube [p - d, p + d]: cell indices are ``floor((x - origin) / h)``,
    monotone in x, so the rounding of either side cannot separate them.
    """

    def __init__(self, lo: np.ndarray, hi: np.ndarray, build: bool = True) -> None:
        self.usable = False
        if not build or len(lo) == 0:
            return
        self.origin = lo.min(axis=0)
        extent = np.maximum(hi.max(axis=0) - self.origin, 1e-300)
        # cells about the size of a tet's box: each tet overlaps a few of them
        h = max(float(np.median(np.max(hi - lo, axis=1))) / GRID_FILL, float(extent.max()) / GRID_MAX, 1e-300)
        self.h = h
        self.n = np.clip(np.ceil(extent / h).astype(np.int64), 1, GRID_MAX)
        i0, i1 = self.cell_index(lo), self.cell_index(hi)
        dims = i1 - i0 + 1
        count = np.prod(dims, axis=1)
        total = int(count.sum())
        self.usable = total <= GRID_MAX_REGISTRATIONS * max(len(lo), 1)
        if not self.usable:
            return
        tet = np.repeat(np.arange(len(lo)), count)
        local = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
        dy, dz = dims[tet, 1], dims[tet, 2]
        ix = i0[tet, 0] + local // (dy * dz)
        iy = i0[tet, 1] + (local // dz) % dy
        iz = i0[tet, 2] + local % dz
        cell = self.flat(np.stack([ix, iy, iz], axis=1))
        order = np.argsort(cell, kind="stable")  # tets stay ascending within a cell
        self.tets = tet[order]
        self.start = np.searchsorted(cell[order], np.arange(int(np.prod(self.n)) + 1))

    def cell_index(self, x: np.ndarray) -> np.ndarray:
        """(s, 3) int64 cell indices of points (s, 3), clipped to the grid."""
        return np.clip(np.floor((x - self.origin) / self.h).astype(np.int64), 0, self.n - 1)

    def flat(self, ijk: np.ndarray) -> np.ndarray:
        return (ijk[:, 0] * self.n[1] + ijk[:, 1]) * self.n[2] + ijk[:, 2]

    def pairs(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, tet) pairs of the tets listed in ``cells`` (r,) int64 (row r for cells[r]), by row then tet."""
        first, count = self.start[cells], self.start[cells + 1] - self.start[cells]
        row = np.repeat(np.arange(len(cells)), count)
        local = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        return row, self.tets[first[row] + local]


class _Tets:
    """A tet mesh's corners, edge matrices and, computed only for the tets asked about, their inverses."""

    def __init__(self, corners: np.ndarray, grid: bool = True) -> None:
        self.corners = corners  # (q, 4, 3)
        self.p0 = corners[:, 0]
        self.edges = np.stack([corners[:, 1] - self.p0, corners[:, 2] - self.p0, corners[:, 3] - self.p0], axis=2)
        self.minv = np.empty_like(self.edges)
        self.known = np.zeros(len(corners), dtype=bool)
        self.lo, self.hi = _boxes(corners)
        self.grid = _Grid(self.lo, self.hi, build=grid)

    def bary(self, p: np.ndarray, si: np.ndarray, qi: np.ndarray) -> np.ndarray:
        """Barycentric weights (e, 4) float64 of the pairs (point si, tet qi), as :func:`_exhaustive`
        computes them (the inverse of one matrix does not depend on the others in its batch)."""
        new = np.unique(qi[~self.known[qi]])
        if len(new):
            self.minv[new] = np.linalg.inv(self.edges[new])
            self.known[new] = True
        lam = np.einsum("nij,nj->ni", self.minv[qi], p[si] - self.p0[qi])
        return np.concatenate([1.0 - lam.sum(axis=1, keepdims=True), lam], axis=1)

    def clamped_distance(self, p: np.ndarray, si: np.ndarray, qi: np.ndarray) -> np.ndarray:
        """(e,) float64: distance from point si to the clamped, renormalized barycentric point of tet qi."""
        wc = np.clip(self.bary(p, si, qi), 0.0, None)
        wc /= wc.sum(axis=1, keepdims=True)
        proj = np.einsum("nk,nkd->nd", wc, self.corners[qi])
        return np.linalg.norm(proj - p[si], axis=1)

    def box_distance2(self, p: np.ndarray) -> np.ndarray:
        """(s, q) float64: squared distance of each point to each widened box (0 inside)."""
        acc = np.zeros((len(p), len(self.lo)))
        for axis in range(3):
            x = p[:, axis:axis + 1]
            gap = np.maximum(self.lo[None, :, axis] - x, x - self.hi[None, :, axis])
            np.maximum(gap, 0.0, out=gap)
            acc += gap * gap
        return acc

    def holding(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(point, tet) pairs whose widened box holds the point, by point then tet: two (e,) int64."""
        if not self.grid.usable:
            held = np.ones((len(p), len(self.lo)), dtype=bool)
            for axis in range(3):
                x = p[:, axis:axis + 1]
                held &= (x >= self.lo[None, :, axis]) & (x <= self.hi[None, :, axis])
            return np.nonzero(held)
        si, qi = self.grid.pairs(self.grid.flat(self.grid.cell_index(p)))
        x = p[si]
        keep = np.all((x >= self.lo[qi]) & (x <= self.hi[qi]), axis=1)
        return si[keep], qi[keep]

    def pair_box_distance2(self, p: np.ndarray, si: np.ndarray, qi: np.ndarray) -> np.ndarray:
        """(e,) float64: squared distance of point si to the widened box of tet qi, as :meth:`box_distance2`."""
        acc = np.zeros(len(si))
        for axis in range(3):
            x = p[si, axis]
            gap = np.maximum(self.lo[qi, axis] - x, x - self.hi[qi, axis])
            np.maximum(gap, 0.0, out=gap)
            acc += gap * gap
        return acc


def _first_best(si: np.ndarray, score: np.ndarray, n: int,
                keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per point of ``si`` (sorted by point, then tet), the first pair of the largest ``score``.

    Returns (points (h,) int64, pair index (h,) int64); a point whose best pair fails ``keep`` is left out.
    """
    best = np.full(n, -np.inf)
    np.maximum.at(best, si, score)
    top = score == best[si]
    if keep is not None:
        top &= keep
    top = np.flatnonzero(top)
    points, first = np.unique(si[top], return_index=True)
    return points, top[first]


def _weights(bary: np.ndarray) -> np.ndarray:
    w = np.clip(bary, 0.0, None)
    return w / w.sum(axis=1, keepdims=True)


def _nearest(p: np.ndarray, mesh: _Tets) -> tuple[np.ndarray, np.ndarray]:
    """Tet index (s,) int64 and weights (s, 4) of points outside every tet (module docstring, "outside").

    With the grid: the tets of the point's cell bound the answer's distance by d; the tets listed in the
    cells of the cube [p - d', p + d'] (d' a little above d) hold every tet whose box is within d of the
    point. Points whose cell is empty or whose cube spans more than three cells per axis are searched
    over every tet (:func:`_nearest_all`). Both give the nearest tet of the exhaustive search: each
    evaluates every tet whose box distance is at most its upper bound, and the bound is an attained
    distance, so the nearest tets (ties included) are among them.
    """
    index = np.empty(len(p), dtype=np.int64)
    weights = np.empty((len(p), 4))
    rest = np.ones(len(p), dtype=bool)
    g = mesh.grid
    if g.usable:
        si, qi = g.pairs(g.flat(g.cell_index(p)))
        seeded = np.zeros(len(p), dtype=bool)
        seeded[si] = True
        upper = np.full(len(p), np.inf)
        np.minimum.at(upper, si, mesh.clamped_distance(p, si, qi))
        reach = np.where(seeded, upper * (1.0 + 1e-6) + 1e-12 * g.h, 0.0)  # unseeded points: searched below
        lo_c, hi_c = g.cell_index(p - reach[:, None]), g.cell_index(p + reach[:, None])
        small = seeded & np.all(hi_c - lo_c <= 2, axis=1)
        rows = np.flatnonzero(small)
        if len(rows):
            offsets = np.array([[a, b, c] for a in range(3) for b in range(3) for c in range(3)])
            cells = lo_c[rows][:, None, :] + offsets[None]  # (r, 27, 3), clipped to each cube below
            inside = np.all(cells <= hi_c[rows][:, None, :], axis=2)
            owner = np.repeat(np.arange(len(rows)), 27)[inside.ravel()]
            crow, tet = g.pairs(g.flat(cells.reshape(-1, 3)[inside.ravel()]))
            pair = np.unique(rows[owner[crow]] * len(mesh.lo) + tet)  # sorted by point, then tet
            psi, pqi = pair // len(mesh.lo), pair % len(mesh.lo)
            near = mesh.pair_box_distance2(p, psi, pqi) <= ((upper[psi] * (1.0 + 1e-9)) ** 2)
            psi, pqi = psi[near], pqi[near]
            points, pick = _first_best(psi, -mesh.clamped_distance(p, psi, pqi), len(p))
            index[points] = pqi[pick]
            weights[points] = _weights(mesh.bary(p, points, index[points]))
            rest[points] = False
    out = np.flatnonzero(rest)
    if len(out):
        index[out], weights[out] = _nearest_all(p[out], mesh)
    return index, weights


def _nearest_all(p: np.ndarray, mesh: _Tets, seeds: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_nearest` against the boxes of every tet (memory s x q floats)."""
    bound2 = mesh.box_distance2(p)  # (s, q)
    k = min(seeds, bound2.shape[1])
    near = np.argpartition(bound2, k - 1, axis=1)[:, :k]
    upper = mesh.clamped_distance(p, np.repeat(np.arange(len(p)), k), near.ravel()).reshape(len(p), k).min(axis=1)
    mask = bound2 <= ((upper * (1.0 + 1e-9)) ** 2)[:, None]
    mask[np.arange(len(p))[:, None], near] = True
    si, qi = np.nonzero(mask)
    points, pick = _first_best(si, -mesh.clamped_distance(p, si, qi), len(p))
    index = np.empty(len(p), dtype=np.int64)
    index[points] = qi[pick]
    return index, _weights(mesh.bary(p, points, index[points]))


def link_points(points: ArrayLike, tet_vertices: ArrayLike,
                tets: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tetrahedron index and barycentric weights of every point.

    Among the tets that contain a point (smallest weight >= -INSIDE_TOL) the one with the
    largest smallest weight, the lowest index on a tie; for a point no tet contains, the tet
    whose clamped, renormalized weights give the nearest point (the lowest index on a tie).
    Equal to :func:`link_points_exhaustive`, from the pairs of the module docstring (memory
    BLOCK x q floats per block).

    Parameters
    ----------
    points : (s, 3) float64, in the tet mesh's frame
    tet_vertices : (p, 3) float64
    tets : (q, 4) int

    Returns
    -------
    tet_index : (s,) int64
    weights : (s, 4) float64, non-negative, rows sum to 1
    inside : (s,) bool, whether the point lies in its tetrahedron
    """
    pts, corners = _points_and_corners(points, tet_vertices, tets)
    mesh = _Tets(corners, grid=len(pts) * len(corners) >= GRID_MIN_PAIRS)
    index = np.empty(len(pts), dtype=np.int64)
    weights = np.empty((len(pts), 4))
    inside = np.zeros(len(pts), dtype=bool)
    for start in range(0, len(pts), BLOCK):
        p = pts[start:start + BLOCK]
        si, qi = mesh.holding(p)
        bary = mesh.bary(p, si, qi)
        worst = bary.min(axis=1)
        hit, pick = _first_best(si, worst, len(p), keep=worst >= -INSIDE_TOL)
        index[start + hit] = qi[pick]
        weights[start + hit] = _weights(bary[pick])
        inside[start + hit] = True
        out = np.flatnonzero(~inside[start:start + len(p)])
        if len(out):
            index[start + out], weights[start + out] = _nearest(p[out], mesh)
    return index, weights, inside
