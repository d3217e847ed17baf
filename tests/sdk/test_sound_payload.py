"""The payload's radiation data (modes.sound): stored link and moments against fresh computations,
their query-frame scaling against a recomputation in the query frame, and after a stretch."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from shapedb.link import link_points
from shapedb.payload import decode_physics
from shapedb.radiation import physics_moments, triangle_geometry
from shapedb.sound import sound_model
from shapedb.stretch import stretch_inertia
from store.reader import DatabaseReader
from tests.conftest import rotation_from_quaternion
from tests.tinydb import tiny_db_path

FLOAT32_WEIGHT = 2.0**-24
"""Largest rounding of a barycentric weight in [0, 1] stored as float32 (half an ulp of 1)."""


@pytest.fixture(scope="module")
def entries():
    reader = DatabaseReader(tiny_db_path())
    try:
        ids = [i for i, _ in reader.iter_descriptors()]
        return [decode_physics(reader.payload_bytes(i)) for i in ids[::6]]
    finally:
        reader.close()


def close(a, b, rel):
    """|a - b| <= rel * max |b| elementwise (moments of weak modes are near 0)."""
    a, b = np.asarray(a), np.asarray(b)
    np.testing.assert_allclose(a, b, rtol=0, atol=rel * np.abs(b).max())


def close_moments(got, want, ph, rel):
    """Moments equal to ``rel`` of their per-mode bounds: |flux| <= sqrt(area square) (Cauchy-Schwarz),
    |first| <= radius sqrt(area square); a mode's flux may cancel far below its bound."""
    area = triangle_geometry(ph.surface_vertices, ph.surface_faces)[0].sum()
    bound = np.sqrt(area * want.square)
    assert np.all(np.abs(got.flux - want.flux) <= rel * bound)
    assert np.all(np.abs(got.first - want.first) <= rel * want.radius * bound[:, None])
    assert np.all(np.abs(got.square - want.square) <= rel * want.square)


def test_stored_link_is_the_link_of_the_surface_vertices(entries):
    for ph in entries:
        index, weights, _ = link_points(ph.surface_vertices, ph.tet_vertices, ph.tets)
        np.testing.assert_array_equal(ph.surface_link.tets, index)
        assert np.abs(ph.surface_link.weights - weights).max() <= FLOAT32_WEIGHT


def test_stored_moments_are_the_moments_of_the_stored_modes(entries):
    for ph in entries:
        again = physics_moments(ph, link=ph.surface_link)
        stored = ph.radiation_moments
        for field in ("flux", "first", "square"):
            close(getattr(stored, field), getattr(again, field), 1e-12)
        np.testing.assert_array_equal(stored.center, ph.center)
        assert stored.radius == pytest.approx(np.linalg.norm(ph.surface_vertices - ph.center, axis=1).max(),
                                              rel=1e-12)
        fresh = physics_moments(ph, link=link_points(ph.surface_vertices, ph.tet_vertices, ph.tets)[:2])
        close_moments(stored, fresh, ph, 1e-6)  # float32 weights


def _similarity(scale, quaternion, shift):
    T = np.eye(4)
    R = rotation_from_quaternion(quaternion)
    T[:3, :3] = R / scale  # query -> normalized: s R with s = 1 / L
    T[:3, 3] = -(R @ np.asarray(shift)) / scale
    return T


@pytest.mark.parametrize("scale,density", [(0.013, 2500.0), (1.0, 7850.0), (37.0, 900.0)])
def test_query_frame_moments_equal_a_recomputation_there(entries, scale, density):
    T = _similarity(scale, [0.3, -0.5, 0.2, 0.8], [0.4, -1.0, 2.5])
    for ph in entries:
        q = ph.in_query_frame(T, density=density, adapt="similarity")
        direct = physics_moments(q, link=q.surface_link)
        for field in ("flux", "first", "square"):
            close(getattr(q.radiation_moments, field), getattr(direct, field), 1e-9)
        np.testing.assert_allclose(q.radiation_moments.center, q.center, rtol=0, atol=1e-12 * scale)
        assert q.radiation_moments.radius == pytest.approx(ph.radiation_moments.radius * scale, rel=1e-12)


def test_moments_after_a_stretch_are_recomputed(entries):
    a = np.array([1.12, 1.0 / (1.12 * 0.93), 0.93])
    T = _similarity(0.5, [0.1, 0.2, -0.3, 0.9], [1.0, 2.0, 3.0])
    checked = 0
    for ph in entries:
        target = np.sort(np.linalg.eigvalsh(stretch_inertia(ph.surface_inertia, a)))
        q = ph.in_query_frame(T, density=2500.0, moments=target)
        if not q.adaptation.applied:
            continue
        checked += 1
        # The stored link is the normalized frame's: the stretched surface vertex is the image of the
        # original one, its displacement the image point's (for a vertex just outside the tets, a link
        # computed after the stretch may clamp it to another tet: close, not equal).
        fresh = physics_moments(q, link=link_points(ph.surface_vertices, ph.tet_vertices, ph.tets)[:2])
        after = physics_moments(q, link=link_points(q.surface_vertices, q.tet_vertices, q.tets)[:2])
        np.testing.assert_allclose(after.square, fresh.square, rtol=0.05)
        similar = ph.in_query_frame(T, density=2500.0, adapt="similarity").radiation_moments
        # The lookup does not compute them; with_radiation_moments does, through the stored link.
        assert q.radiation_moments is None
        computed = q.with_radiation_moments()
        assert computed.radiation_moments is not None and computed.with_radiation_moments() is computed
        close_moments(computed.radiation_moments, fresh, q, 1e-6)
        assert not np.allclose(computed.radiation_moments.square, similar.square, rtol=1e-3)  # the stretch matters
    assert checked >= 3


def test_with_radiation_moments_keeps_carried_moments_and_needs_a_link(entries):
    """Carried moments are returned as they are (not recomputed); without moments or a link there is
    nothing to compute them with (the query-frame recomputation itself: the test above, parametrized)."""
    T = _similarity(0.5, [0.1, 0.2, -0.3, 0.9], [1.0, 2.0, 3.0])
    mapped = entries[0].in_query_frame(T, density=2500.0, adapt="similarity")
    assert mapped.with_radiation_moments() is mapped
    bare = replace(mapped, radiation_moments=None, surface_link=None)
    assert bare.with_radiation_moments().radiation_moments is None


def test_sound_model_uses_the_stored_moments(entries):
    ph = entries[0]
    listener = ph.center + np.array([0.5, 0.2, 4.0])
    stored = sound_model(ph, listener, "glass")
    direct = sound_model(ph, listener, "glass", moments=physics_moments(ph, link=ph.surface_link))
    np.testing.assert_allclose(stored.transfer, direct.transfer, rtol=1e-10)
