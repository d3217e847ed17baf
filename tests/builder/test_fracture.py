"""Voronoi fracture: the pieces tile the solid, each is a closed convex surface."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from builder.fracture import FractureError, fracture_seeds, impact_point, solid_halfspaces, voronoi_fracture
from shapedb.geometry import is_closed, prepare_solid


def _box(hx, hy, hz):
    import trimesh.creation

    m = trimesh.creation.box(extents=(2 * hx, 2 * hy, 2 * hz))
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _ball():
    import trimesh.creation

    m = trimesh.creation.icosphere(subdivisions=2, radius=0.7)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


SOLIDS = {"plate": _box(1.0, 0.8, 0.08), "beam": _box(1.0, 0.12, 0.1), "ball": _ball()}
CASES = [(name, n, impact) for name in SOLIDS for n, impact in ((1, False), (7, False), (40, True))]


def _volume(v, f):
    return prepare_solid(v, f, open_mesh="reject").mass.volume


@pytest.mark.parametrize("name,n,impact", CASES)
def test_pieces_tile_the_solid(name, n, impact):
    v, f = SOLIDS[name]
    point = v[np.argmax(v[:, 0])] * 0.95 if impact else None
    pieces = voronoi_fracture(v, f, n, seed=3, impact=point)
    assert len(pieces) == n
    total = _volume(v, f)
    vols = []
    for pv, pf in pieces:
        assert pv.dtype == np.float64 and pv.shape[1] == 3
        assert pf.dtype == np.int64 and pf.shape[1] == 3
        assert is_closed(pf, len(pv))
        solid = prepare_solid(pv, pf, open_mesh="reject")
        assert not solid.inverted  # outward already
        # convex: the hull has the same volume
        assert abs(ConvexHull(pv).volume - solid.mass.volume) <= 1e-9 * solid.mass.volume
        vols.append(solid.mass.volume)
    assert abs(sum(vols) - total) <= 1e-9 * total


@pytest.mark.parametrize("name", sorted(SOLIDS))
def test_pieces_do_not_overlap(name):
    v, f = SOLIDS[name]
    pieces = voronoi_fracture(v, f, 12, seed=5)
    rng = np.random.default_rng(0)
    pts = v.min(axis=0) + rng.random((4000, 3)) * np.ptp(v, axis=0)
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    inside = np.zeros(len(pts), dtype=int)
    for pv, _ in pieces:
        eq = ConvexHull(pv).equations
        inside += np.all(pts @ eq[:, :3].T + eq[:, 3] < -1e-9 * diag, axis=1)
    assert inside.max() <= 1
    # every point strictly inside the solid (away from the cell faces) is in some piece
    eq = ConvexHull(v).equations
    deep = np.all(pts @ eq[:, :3].T + eq[:, 3] < -1e-3 * diag, axis=1)
    assert inside[deep].mean() > 0.99


def test_deterministic_per_seed():
    v, f = SOLIDS["beam"]
    a = voronoi_fracture(v, f, 10, seed=11)
    b = voronoi_fracture(v, f, 10, seed=11)
    c = voronoi_fracture(v, f, 10, seed=12)
    for (va, fa), (vb, fb) in zip(a, b):
        np.testing.assert_array_equal(va, vb)
        np.testing.assert_array_equal(fa, fb)
    assert not all(len(x[0]) == len(y[0]) and np.array_equal(x[0], y[0]) for x, y in zip(a, c))


def test_impact_clusters_small_pieces():
    v, f = SOLIDS["plate"]
    impact = np.array([0.9, 0.0, 0.0])
    seeds = fracture_seeds(v, 60, seed=0, impact=impact, spread=0.3)
    assert np.median(np.linalg.norm(seeds - impact, axis=1)) < 0.5


def test_bad_input():
    v, f = SOLIDS["plate"]
    with pytest.raises(ValueError):
        voronoi_fracture(v, f, 0)
    with pytest.raises(ValueError):
        voronoi_fracture(v[:, :2], f, 3)
    with pytest.raises(FractureError):
        voronoi_fracture(v, f, 5, impact=[50.0, 50.0, 50.0], spread=0.01)


@pytest.mark.parametrize("name", sorted(SOLIDS))
def test_impact_point_lies_under_the_surface(name):
    v, _ = SOLIDS[name]
    normals, offsets = solid_halfspaces(v)
    centre = v.mean(axis=0)
    for seed in range(20):
        p = impact_point(v, seed, depth=0.9)
        np.testing.assert_array_equal(p, impact_point(v, seed, depth=0.9))
        # 0.9 of the way out: the point at depth 1 is on the boundary (largest plane value 0)
        edge = centre + (p - centre) / 0.9
        assert abs(np.max(normals @ edge + offsets)) <= 1e-12 * np.ptp(v)
        assert np.max(normals @ p + offsets) < 0
    assert not np.array_equal(impact_point(v, 1), impact_point(v, 2))


def test_impact_point_bad_input():
    v, _ = SOLIDS["ball"]
    with pytest.raises(ValueError, match="depth"):
        impact_point(v, 0, depth=1.0)
    with pytest.raises(ValueError, match="shape"):
        impact_point(v[:, :2], 0)
