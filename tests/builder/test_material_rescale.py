"""Rescaling stored frequencies to another material equals a modal analysis with that material.

On the tets of a tiny-database entry (as the builder meshed it), builder.modal solves
with steel and with another material: of the same nu the rescaled frequencies and
mode shapes equal the direct ones to the solver's rounding; of another nu (0.2 or
0.35) they stay within the bound bench/bench_poisson.py measures (docs/physics.md, "Sound").
"""

import numpy as np
import pytest

from builder.materials import STEEL, DampedMaterial, Material
from builder.modal import modal_analysis
from shapedb.materials import material_by_name, rescale_frequencies, rescale_mode_shapes
from shapedb.payload import decode_physics
from store.reader import DatabaseReader
from tests.tinydb import tiny_db_path

POISSON_BOUND = 0.05
"""|f(nu') / f_rescaled - 1| over the first 6 modes, nu' in 0.2..0.35 from the build's 0.3 (bench_poisson)."""


@pytest.fixture(scope="module")
def tets():
    """Tets of the first wedge entry of the tiny database (a few hundred tets)."""
    reader = DatabaseReader(tiny_db_path())
    try:
        for entry_id, _ in reader.iter_descriptors():
            if reader.meta(entry_id).get("family") == "wedge":
                ph = decode_physics(reader.payload_bytes(entry_id))
                return ph.tet_vertices, ph.tets
    finally:
        reader.close()
    raise AssertionError("the tiny database has no wedge entry")


@pytest.fixture(scope="module")
def base(tets):
    return modal_analysis(*tets, STEEL, n_modes=8)


@pytest.mark.parametrize("name", ["glass", "wood", "plastic"])
def test_same_poisson_ratio_rescales_exactly(tets, base, name):
    table = material_by_name(name)
    other = DampedMaterial(name, table.young, STEEL.poisson, table.density, table.alpha, table.beta)
    direct = modal_analysis(*tets, other.elastic(), n_modes=8)
    np.testing.assert_allclose(rescale_frequencies(base.frequencies_hz, STEEL, other), direct.frequencies_hz,
                               rtol=1e-8)
    scaled = rescale_mode_shapes(base.modes, STEEL, other)
    # Same shapes up to sign (and rotation within a degenerate pair): compare the projector per mode.
    for m in range(8):
        gap = np.min(np.abs(np.delete(base.frequencies_hz, m) / base.frequencies_hz[m] - 1))
        if gap > 1e-3:
            a, b = scaled[m].ravel(), direct.modes[m].ravel()
            np.testing.assert_allclose(np.abs(a @ b), b @ b, rtol=1e-6)
            np.testing.assert_allclose(a @ a, b @ b, rtol=1e-6)


@pytest.mark.parametrize("nu", [0.2, 0.35])
def test_other_poisson_ratio_stays_within_the_measured_bound(tets, base, nu):
    other = Material("other", 7.0e10, nu, 2700.0)
    direct = modal_analysis(*tets, other, n_modes=6)
    err = np.sort(direct.frequencies_hz) / np.sort(rescale_frequencies(base.frequencies_hz[:6], STEEL, other)) - 1
    assert np.max(np.abs(err)) <= POISSON_BOUND
    assert np.max(np.abs(err)) > 1e-4  # nu does matter: the rescaling is not exact here
