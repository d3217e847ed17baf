"""shapedb.materials: the table, the damping convention, the rescaling between materials."""

import math

import numpy as np
import pytest

import builder.materials
from shapedb.errors import ShapedbError
from shapedb.materials import (
    MATERIALS,
    DampedMaterial,
    InvalidMaterialError,
    Material,
    UnknownMaterialError,
    material_by_name,
    material_of,
    rescale_frequencies,
    rescale_mode_shapes,
)

REQUIRED = ("steel", "aluminium", "iron", "glass", "ceramic", "wood", "plastic")


def test_the_builder_uses_the_sdk_dataclass():
    assert builder.materials.Material is Material
    assert builder.materials.STEEL == Material("steel", 200e9, 0.3, 7850.0)


@pytest.mark.parametrize("name", REQUIRED)
def test_table_entries_are_physical_and_sourced(name):
    m = material_by_name(name)
    assert m.name == name
    assert 1e8 < m.young < 1e12 and 0.0 < m.poisson < 0.5 and 100 < m.density < 20000
    assert m.alpha >= 0 and m.beta >= 0 and (m.alpha > 0 or m.beta > 0)
    assert len(m.source) > 20


def test_lookup_is_case_insensitive_and_knows_aluminum():
    assert material_by_name(" Steel ") is MATERIALS["steel"]
    assert material_by_name("aluminum") is MATERIALS["aluminium"]


@pytest.mark.parametrize("name", ["unobtainium", "", 3])
def test_unknown_material_is_typed_and_lists_the_known(name):
    with pytest.raises(UnknownMaterialError) as exc:
        material_by_name(name)
    assert isinstance(exc.value, ShapedbError) and isinstance(exc.value, ValueError)
    assert exc.value.code == "unknown_material"
    for known in REQUIRED:
        assert known in str(exc.value)


def test_damping_convention_matches_the_damped_eigenproblem():
    """C = alpha M + beta K: the eigenvalues of the damped system are -xi w +- i w sqrt(1 - xi^2)."""
    rng = np.random.default_rng(2)
    a = rng.normal(size=(4, 4))
    k = a @ a.T * 1e6 + np.eye(4) * 1e5
    b = rng.normal(size=(4, 4))
    m = b @ b.T + np.eye(4)
    mat = DampedMaterial("x", 1e9, 0.3, 1000.0, alpha=3.0, beta=2e-5)
    c = mat.alpha * m + mat.beta * k
    minv = np.linalg.inv(m)
    companion = np.block([[np.zeros((4, 4)), np.eye(4)], [-minv @ k, -minv @ c]])
    lam = np.linalg.eigvals(companion)
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(lam.imag)]
    w = np.sqrt(np.sort(np.linalg.eigvals(minv @ k).real))
    xi = mat.damping_ratio(w)
    assert np.all(xi < 1)
    np.testing.assert_allclose(-lam.real, mat.decay_rate(w), rtol=1e-8)
    np.testing.assert_allclose(lam.imag, w * np.sqrt(1 - xi**2), rtol=1e-8)
    np.testing.assert_allclose(mat.decay_rate(w), xi * w, rtol=1e-14)


def test_rescaling_follows_the_specific_modulus():
    steel, glass = material_by_name("steel"), material_by_name("glass")
    f = np.array([100.0, 250.0, 1000.0])
    g = rescale_frequencies(f, steel, glass)
    np.testing.assert_allclose(g, f * math.sqrt((6.2e10 / 2600) / (2.0e11 / 7850)), rtol=1e-14)
    np.testing.assert_allclose(rescale_frequencies(g, glass, steel), f, rtol=1e-14)
    shapes = np.ones((2, 3, 3))
    np.testing.assert_allclose(rescale_mode_shapes(shapes, steel, glass), math.sqrt(7850 / 2600), rtol=1e-14)


def test_elastic_part_and_payload_dict():
    m = material_by_name("wood")
    e = m.elastic()
    assert type(e) is Material and (e.young, e.poisson, e.density) == (m.young, m.poisson, m.density)
    assert material_of({"name": "steel", "young": 2e11, "poisson": 0.3, "density": 7850}) == \
        Material("steel", 2e11, 0.3, 7850.0)
    with pytest.raises(InvalidMaterialError):
        material_of({"name": "steel", "young": 2e11})
    with pytest.raises(InvalidMaterialError):
        material_of({"name": "steel", "young": "stiff", "poisson": 0.3, "density": 1.0})


@pytest.mark.parametrize("kwargs", [
    {"alpha": -1.0}, {"beta": -1e-9}, {"alpha": math.nan}, {"beta": math.inf}, {"alpha": "1"},
    {"young": 0.0}, {"poisson": 0.5}, {"density": -1.0}, {"name": ""},
])
def test_invalid_damped_material_is_typed(kwargs):
    values = {"name": "x", "young": 1e9, "poisson": 0.3, "density": 1000.0} | kwargs
    with pytest.raises(InvalidMaterialError) as exc:
        DampedMaterial(**values)
    assert isinstance(exc.value, ValueError) and exc.value.code == "invalid_material"
