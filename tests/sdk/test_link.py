"""shapedb.link.link_points against the exhaustive search (every point against every tet)."""

import numpy as np
import pytest

import shapedb.link
from shapedb.link import BLOCK, link_points, link_points_exhaustive
from shapedb.payload import decode_physics
from store.reader import DatabaseReader
from tests.tinydb import tiny_db_path

KUHN = np.array([[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7], [0, 4, 6, 7]])


@pytest.fixture(autouse=True, params=["grid", "all boxes", "grid refused"])
def search(request, monkeypatch):
    """Every test runs with the cell grid of the tets' boxes, with every box tested, and with a grid
    that refuses its registrations (the fallback to every box)."""
    monkeypatch.setattr(shapedb.link, "GRID_MIN_PAIRS", 10**18 if request.param == "all boxes" else 0)
    if request.param == "grid refused":
        monkeypatch.setattr(shapedb.link, "GRID_MAX_REGISTRATIONS", 0)
    return request.param


def kuhn_grid(n: int, jitter: float = 0.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Unit cube split into n^3 cells of six Kuhn tets: (p, 3) float64 vertices, (6 n^3, 4) int64 tets.

    Neighbouring tets share faces, edges and vertices exactly (ties); ``jitter`` moves the inner
    vertices by up to that fraction of a cell, so that the tets are not all alike.
    """
    g = np.arange(n + 1)
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    v = np.c_[x.ravel(), y.ravel(), z.ravel()].astype(np.float64) / n

    def vid(i, j, k):
        return (i * (n + 1) + j) * (n + 1) + k

    tets = []
    for i in range(n):
        for j in range(n):
            for k in range(n):
                corner = [vid(i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1)) for c in range(8)]
                tets.extend([[corner[a] for a in t] for t in KUHN])
    if jitter:
        inner = np.all((v > 0) & (v < 1), axis=1)
        v[inner] += np.random.default_rng(seed).uniform(-jitter, jitter, (int(inner.sum()), 3)) / n
    return v, np.asarray(tets, dtype=np.int64)


def assert_same(points, tv, tt):
    fast = link_points(points, tv, tt)
    ref = link_points_exhaustive(points, tv, tt)
    np.testing.assert_array_equal(fast[0], ref[0])
    np.testing.assert_array_equal(fast[2], ref[2])
    np.testing.assert_array_equal(fast[1], ref[1])


@pytest.mark.parametrize("jitter", [0.0, 0.3])
def test_random_points_inside_and_outside(jitter):
    tv, tt = kuhn_grid(5, jitter)
    rng = np.random.default_rng(1)
    points = rng.uniform(-0.4, 1.4, size=(2 * BLOCK + 37, 3))  # more than one block, about 2/3 outside
    fast = link_points(points, tv, tt)
    assert 0.1 < fast[2].mean() < 0.9
    assert_same(points, tv, tt)


def test_ties_on_shared_vertices_edges_and_faces():
    tv, tt = kuhn_grid(4)
    corners = tv[tt]
    faces = (corners[:, [0, 1, 2]].mean(axis=1), corners[:, [1, 2, 3]].mean(axis=1))
    edges = corners[:, [0, 3]].mean(axis=1)
    points = np.vstack([tv, *faces, edges])  # every one lies on several tets
    idx, _, inside = link_points(points, tv, tt)
    assert inside.all()
    assert_same(points, tv, tt)


def test_points_just_outside_the_surface_and_far_away():
    tv, tt = kuhn_grid(4, 0.2)
    rng = np.random.default_rng(2)
    on_face = rng.uniform(0, 1, size=(200, 3))
    on_face[np.arange(200), rng.integers(3, size=200)] = rng.choice([-1e-7, 1 + 1e-7, -0.05, 1.05], 200)
    far = rng.normal(size=(30, 3)) * 50.0
    assert_same(np.vstack([on_face, far]), tv, tt)


def test_tiny_entry_surface_vertices():
    """The builder's use: every surface vertex of real fTetWild tets (many lie just outside them)."""
    reader = DatabaseReader(tiny_db_path())
    try:
        ids = [i for i, _ in reader.iter_descriptors()][::12]
        for entry_id in ids:
            ph = decode_physics(reader.payload_bytes(entry_id))
            rng = np.random.default_rng(entry_id)
            lo, hi = ph.tet_vertices.min(axis=0), ph.tet_vertices.max(axis=0)
            points = np.vstack([ph.surface_vertices, rng.uniform(lo, hi, size=(100, 3))])
            assert_same(points, ph.tet_vertices, ph.tets)
            np.testing.assert_array_equal(link_points(ph.surface_vertices, ph.tet_vertices, ph.tets)[0],
                                          ph.surface_link.tets)
    finally:
        reader.close()


def test_bad_points_are_refused():
    tv, tt = kuhn_grid(1)
    with pytest.raises(ValueError, match="points must be"):
        link_points(np.zeros((3, 2)), tv, tt)
