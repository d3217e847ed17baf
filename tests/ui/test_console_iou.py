"""The Match page's IoU (service/ui/js/iou.js, run in the browser) against analytic overlaps:
two unit cubes shifted along each axis, two spheres (the lens of their intersection), a solid
with itself (1) and two apart (0). The grid has 48 cells a side: a face that falls inside a
cell moves the estimate by up to one cell's width over the extent (about 0.02 here)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

SCRIPT = """
const [a, b, done] = arguments;
import("/ui/js/iou.js").then((m) => done(m.voxelIoU(Float64Array.from(a), Float64Array.from(b))),
                             (err) => done(String(err)));
"""


def soup(mesh: trimesh.Trimesh) -> list[float]:
    """9 numbers per triangle."""
    return np.asarray(mesh.vertices)[np.asarray(mesh.faces)].ravel().tolist()


def iou_in_browser(browser, live, a, b) -> float:
    browser.get(f"{live.url}/ui/")
    got = browser.execute_async_script(SCRIPT, soup(a), soup(b))
    assert isinstance(got, (int, float)), got
    return got


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("shift", [0.25, 0.5])
def test_shifted_cubes(browser, live, axis, shift):
    a = trimesh.creation.box((1, 1, 1))
    b = a.copy()
    b.apply_translation(np.eye(3)[axis] * shift)
    want = (1 - shift) / (1 + shift)
    assert iou_in_browser(browser, live, a, b) == pytest.approx(want, abs=0.03)


def test_spheres(browser, live):
    r, d = 1.0, 0.8
    a = trimesh.creation.icosphere(5, radius=r)
    b = a.copy()
    b.apply_translation((d, 0.3 * d, -0.2 * d))
    dist = float(np.linalg.norm(b.centroid - a.centroid))
    lens = math.pi * (4 * r + dist) * (2 * r - dist) ** 2 / 12
    want = lens / (2 * a.volume - lens)
    assert iou_in_browser(browser, live, a, b) == pytest.approx(want, abs=0.03)


def test_itself_and_apart(browser, live):
    a = trimesh.creation.torus(1.0, 0.3)
    assert iou_in_browser(browser, live, a, a.copy()) == 1.0
    b = a.copy()
    b.apply_translation((3.0, 0.0, 0.0))
    assert iou_in_browser(browser, live, a, b) == 0.0
