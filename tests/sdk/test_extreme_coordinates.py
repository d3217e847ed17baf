"""Meshes at the edges of float64: a typed error and no numpy warning, or the right answer.

The mass integrals and a frame's inertia reach the 7th power of a mesh's size,
so the SDK refuses coordinates beyond ``COORD_MAX`` (``NonFiniteError``) and a
bounding box smaller than ``EXTENT_MIN`` (``DegenerateMeshError``) before any
arithmetic. Every test turns warnings into errors: a RuntimeWarning from numpy
(overflow, invalid value) fails it. Inside the range the answers are checked
against the unit-size mesh scaled analytically: volume ``s^3``, inertia ``s^5``,
normalized moments unchanged.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

import shapedb
from shapedb.errors import DegenerateMeshError, NonFiniteError
from shapedb.geometry import KINDS, describe, mass_properties, moments_inertia, prepare_solid, query_mass
from shapedb.geometry.tolerances import COORD_MAX, EXTENT_MIN
from tests.conftest import rotation_from_quaternion

BOX = trimesh.creation.box((1.0, 2.0, 3.0))
V = np.asarray(BOX.vertices, dtype=np.float64) @ rotation_from_quaternion([0.9, 0.2, -0.3, 0.1]).T + [0.3, -0.2, 0.1]
F = np.asarray(BOX.faces, dtype=np.int64)
REL = 1e-9

TOO_LARGE = [1e300, 1e200, 1e100, 1e62, 1e45, 10 * COORD_MAX]
TOO_SMALL = [1e-300, 1e-200, 1e-100, 1e-65, 1e-45, EXTENT_MIN / 10]
INSIDE = [COORD_MAX / 10, 1e30, 1.0, 1e-30, EXTENT_MIN * 10]


@pytest.fixture(params=["default", "numpy", "c"])
def backend(request):
    """Each describe backend the SDK offers (``shapedb.set_describe_backend``), else the one it has."""
    if request.param == "default":
        yield None
        return
    setter = getattr(shapedb, "set_describe_backend", None)
    if setter is None:
        pytest.skip("this SDK has one describe backend")
    try:
        previous = setter(request.param)
    except ImportError as exc:
        pytest.skip(str(exc))
    yield request.param
    setter(previous)


@pytest.fixture(autouse=True)
def warnings_are_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def _every_path(v):
    """The SDK's computations on a mesh: mass properties, solid, descriptors of every kind, query mass."""
    mass_properties(v, F)
    prepare_solid(v, F)
    for kind in KINDS:
        query_mass(describe(v, F, kind=kind))


@pytest.mark.parametrize("s", TOO_LARGE)
def test_too_large_is_refused_by_name(s, backend):
    with pytest.raises(NonFiniteError, match="COORD_MAX"):
        _every_path(V * s)
    with pytest.raises(NonFiniteError, match="beyond COORD_MAX"):
        describe(V * s, F)


@pytest.mark.parametrize("s", TOO_SMALL)
def test_too_small_is_refused_by_name(s, backend):
    with pytest.raises(DegenerateMeshError, match="EXTENT_MIN"):
        describe(V * s, F)
    with pytest.raises(DegenerateMeshError, match="EXTENT_MIN"):
        mass_properties(V * s, F)


def test_one_far_vertex_is_named():
    v = V.copy()
    v[5, 2] = -1e300
    with pytest.raises(NonFiniteError, match="vertex 5 has a coordinate of magnitude 1e\\+300"):
        describe(v, F)


def test_small_solid_with_a_far_unreferenced_vertex_is_refused():
    """The extent that counts is the solid's, after cleaning (an unreferenced vertex does not widen it)."""
    v = np.vstack([V * 1e-60, [[1.0, 1.0, 1.0]]])
    with pytest.raises(DegenerateMeshError, match="EXTENT_MIN"):
        prepare_solid(v, F)


@pytest.mark.parametrize("s", INSIDE)
def test_inside_the_range_the_answer_scales(s, backend):
    ref = describe(V, F)
    ref_mass = mass_properties(V, F)
    d = describe(V * s, F)
    m = mass_properties(V * s, F)
    qm = query_mass(d)
    assert m.volume == pytest.approx(ref_mass.volume * s**3, rel=REL)
    np.testing.assert_allclose(m.inertia / s**5, ref_mass.inertia, rtol=REL, atol=REL * np.abs(ref_mass.inertia).max())
    np.testing.assert_allclose(m.center / s, ref_mass.center, rtol=REL, atol=REL)
    assert d.volume == pytest.approx(ref.volume * s**3, rel=REL)
    assert d.scale == pytest.approx(ref.scale * s, rel=REL)
    np.testing.assert_allclose(d.moments, ref.moments, rtol=REL)
    np.testing.assert_allclose(qm.inertia / s**5, ref_mass.inertia, rtol=REL, atol=REL * np.abs(ref_mass.inertia).max())
    # the inertia a descriptor without its exact tensor implies (distinct moments: exact)
    implied = moments_inertia(d.moments, d.frames[0].T, d.scale)
    assert np.all(np.isfinite(implied))
    np.testing.assert_allclose(implied / s**5, ref_mass.inertia, rtol=1e-6, atol=1e-6 * np.abs(ref_mass.inertia).max())


def test_client_match_refuses_locally_before_any_request():
    """Client.match describes locally: the typed error comes before the (unreachable) service is asked."""
    from shapedb import Client

    with Client("http://127.0.0.1:9", retries=0, timeout=0.5) as c:
        with pytest.raises(NonFiniteError, match="COORD_MAX"):
            c.match(V * 1e300, F)
        with pytest.raises(DegenerateMeshError, match="EXTENT_MIN"):
            c.match(V * 1e-300, F)
