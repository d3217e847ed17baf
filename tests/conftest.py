"""Shared test helpers: reference meshes built independently of the code under test."""

import numpy as np
import pytest
import trimesh


def rotation_from_quaternion(q):
    """Proper rotation (3, 3) from a non-zero quaternion (4,) (w, x, y, z)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def l_shape():
    """A non-convex prism: an L-shaped polygon extruded by 0.4."""
    poly = np.array([(0, 0), (2, 0), (2, 0.6), (0.6, 0.6), (0.6, 1.5), (0, 1.5)], dtype=float)
    tri = np.array([(0, 1, 2), (0, 2, 3), (0, 3, 4), (0, 4, 5)])
    k = len(poly)
    v = np.vstack([np.c_[poly, np.zeros(k)], np.c_[poly, np.full(k, 0.4)]])
    faces = [tri[:, ::-1], tri + k]
    for i in range(k):
        j = (i + 1) % k
        faces.append([[i, j, j + k], [i, j + k, i + k]])
    return v, np.vstack(faces)


def reference_shapes():
    """Named (vertices, faces) pairs covering every frame rule."""
    rng = np.random.default_rng(7)
    shapes = {
        "box": trimesh.creation.box((2.0, 1.0, 0.5)),          # signs ambiguous only
        "square_beam": trimesh.creation.box((3.0, 0.8, 0.8)),  # two equal moments
        "cube": trimesh.creation.box((1.0, 1.0, 1.0)),         # three equal moments
        "cylinder": trimesh.creation.cylinder(0.4, 2.0, sections=32),
        "disc": trimesh.creation.cylinder(1.0, 0.2, sections=48),
        "sphere": trimesh.creation.icosphere(3),
        "torus": trimesh.creation.torus(1.0, 0.3),
        "fragment": trimesh.convex.convex_hull(rng.normal(size=(40, 3)) * [1.5, 1.0, 0.6]),
    }
    out = {k: (np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)) for k, m in shapes.items()}
    out["l_shape"] = l_shape()
    return out


@pytest.fixture(scope="session")
def shapes():
    return reference_shapes()
