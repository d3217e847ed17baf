"""Mode shapes in the query frame across the query scales the SDK accepts.

Mass-normalized shapes scale as ``(rho L^3)^-1/2``: at 2500 kg/m^3 a 1e-30 m
query's shapes are about 1e44 and a 1e30 m query's about 1e-46, beyond
float32's range both ways. The query frame keeps them in float64 (in memory
and on the wire). Reference: the unit-size query's adapted physics scaled
analytically (shapes ``s^-3/2``, frequencies ``1/s``, mass ``s^3``), on real
entries of the tiny database; every numpy warning is an error.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from shapedb.geometry import describe
from shapedb.payload import Physics, decode_physics, encode_physics
from shapedb.wire import decode_array
from store import DatabaseReader
from tests.conftest import rotation_from_quaternion
from tests.tinydb import tiny_db_path

DENSITY = 2500.0
SCALES = [1e-30, 1e30, 1e-38, 1e38]
ROT = rotation_from_quaternion([0.3, -0.5, 0.2, 0.7])
REL = 1e-9


@pytest.fixture(scope="module")
def entries():
    """Two decoded entries of the tiny database (normalized physics with sensitivities)."""
    reader = DatabaseReader(tiny_db_path())
    try:
        ids = [i for i, _ in reader.iter_descriptors()][:2]
        return [decode_physics(reader.payload_bytes(i)) for i in ids]
    finally:
        reader.close()


@pytest.fixture(autouse=True)
def warnings_are_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def _query(ph: Physics, s: float):
    """The descriptor of ``ph``'s own surface rotated, shifted and scaled by ``s`` (the query)."""
    return describe((ph.surface_vertices @ ROT.T + [0.4, -0.1, 0.2]) * s, ph.surface_faces)


def _adapted(ph: Physics, T: np.ndarray, d, adapt: str) -> Physics:
    return ph.in_query_frame(T, density=DENSITY, moments=d.moments, adapt=adapt, kind=d.kind, distance=0.0)


@pytest.mark.parametrize("s", SCALES)
@pytest.mark.parametrize("adapt", ["affine", "similarity"])
def test_shapes_scale_analytically(entries, s, adapt):
    """The unit query's normalization with the scale divided by ``s`` is the scaled query's: the
    same adaptation, so only the scale differs from the reference."""
    for ph in entries:
        d = _query(ph, 1.0)
        T = d.frames[0].T
        ref = _adapted(ph, T, d, adapt)
        out = _adapted(ph, T @ np.diag([1 / s, 1 / s, 1 / s, 1.0]), d, adapt)
        assert out.mode_shapes.dtype == np.float64 and np.all(np.isfinite(out.mode_shapes))
        scale = float(np.sqrt(s) * s)  # s^3/2
        np.testing.assert_allclose(out.mode_shapes * scale, ref.mode_shapes, rtol=REL,
                                   atol=REL * np.abs(ref.mode_shapes).max())
        assert np.count_nonzero(out.mode_shapes) == np.count_nonzero(ref.mode_shapes)  # none underflows
        np.testing.assert_allclose(out.frequencies_hz * s, ref.frequencies_hz, rtol=REL)
        assert out.mass == pytest.approx(ref.mass * s**3, rel=REL)


@pytest.mark.parametrize("s", SCALES)
def test_scaled_query_described_at_its_size(entries, s):
    """The whole path from the scaled mesh (describe, affine adaptation, similarity) without a warning.
    The entries' spectra have degenerate pairs (a near-identity stretch mixes them arbitrarily),
    so the reference is the shapes' Frobenius norm, which an orthogonal mixing keeps."""
    for ph in entries:
        d1, ds = _query(ph, 1.0), _query(ph, s)
        ref = _adapted(ph, d1.frames[0].T, d1, "affine")
        out = _adapted(ph, ds.frames[0].T, ds, "affine")
        assert out.mode_shapes.dtype == np.float64 and np.all(np.isfinite(out.mode_shapes))
        assert np.linalg.norm(out.mode_shapes) * float(np.sqrt(s) * s) == pytest.approx(
            np.linalg.norm(ref.mode_shapes), rel=1e-6)
        np.testing.assert_allclose(out.frequencies_hz * s, ref.frequencies_hz, rtol=1e-6)


@pytest.mark.parametrize("s", [1e-30, 1e30])
@pytest.mark.parametrize("binary", [True, False])
def test_query_frame_wire_keeps_the_shapes(entries, s, binary):
    d = _query(entries[0], s)
    out = _adapted(entries[0], d.frames[0].T, d, "affine")
    wire = encode_physics(out, binary=binary)
    assert wire["frame"] == "query" and wire["modes"]["shapes"]["dtype"] == "<f8"
    got = decode_array(wire["modes"]["shapes"], "modes.shapes", "<f8", out.mode_shapes.shape)
    np.testing.assert_array_equal(got, out.mode_shapes)


def test_normalized_wire_stays_the_payload_format(entries):
    ph = entries[0]
    assert ph.mode_shapes.dtype == np.float32
    again = decode_physics(encode_physics(ph))
    assert again.mode_shapes.dtype == np.float32
    np.testing.assert_array_equal(again.mode_shapes, ph.mode_shapes)
