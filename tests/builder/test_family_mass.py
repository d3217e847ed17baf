"""Tet mass properties agree with the surface integrals on every shape family."""

import pytest

from builder.masscheck import check_mass, envelope_bounds
from builder.pipeline import BuildOptions
from builder.shapes import FAMILIES, GRID_FAMILIES, family_params, family_specs, make_shape
from builder.tetra import tetrahedralize
from shapedb.geometry import prepare_solid, tet_mass_properties


@pytest.mark.parametrize("family", FAMILIES, ids=[f.name for f in FAMILIES])
def test_tet_mass_matches_surface(family):
    params = (family_specs(family, "tiny") if family.grid == "fracture" else family_params(family, 3))[1]
    v, f = make_shape(family.name, params)
    solid = prepare_solid(v, f, open_mesh="reject")
    assert solid.closed and not solid.inverted
    opts = BuildOptions()
    tv, tt = tetrahedralize(solid.vertices, solid.faces, edge_length_fac=opts.edge_length_fac,
                            epsilon=opts.epsilon)
    tm = tet_mass_properties(tv, tt)
    bounds = envelope_bounds(solid.vertices, solid.faces, solid.mass, opts.epsilon)
    diffs = check_mass(tm, solid.mass, bounds)
    # fTetWild does much better than the envelope bound: well under half of it.
    assert diffs["volume"] <= 0.5 * bounds["volume"]
    assert abs(tm.volume / solid.mass.volume - 1.0) < 0.05


def test_check_mass_rejects_a_lost_half():
    v, f = make_shape("box", {"b": 0.5, "c": 0.5})
    solid = prepare_solid(v, f, open_mesh="reject")
    tv, tt = tetrahedralize(solid.vertices, solid.faces, edge_length_fac=0.2, epsilon=2e-3)
    centre = tv[tt].mean(axis=1)
    half = tt[centre[:, 0] > 0]
    from builder.masscheck import MassCheckError

    with pytest.raises(MassCheckError, match="volume"):
        check_mass(tet_mass_properties(tv, half), solid.mass,
                   envelope_bounds(solid.vertices, solid.faces, solid.mass, 2e-3))


def test_every_grid_family_generates_closed_meshes_of_fixed_resolution():
    from builder.shapes import axial_rings

    for fam in GRID_FAMILIES:
        sizes = {}
        for params in family_params(fam, 3):
            v, f = make_shape(fam.name, params)
            solid = prepare_solid(v, f, open_mesh="reject")
            assert solid.closed and not solid.inverted
            # the resolution depends on nothing but the side length of the revolved families
            rings = axial_rings(params["h"]) if fam.name in ("cylinder", "tube") else 0
            sizes.setdefault(rings, set()).add((len(v), len(f)))
        assert all(len(s) == 1 for s in sizes.values()), fam.name
