"""The convex-fragment families of the presets (builder.shapes, docs/shapes.md).

References: convexity against scipy's hull, the tiling of the solid (cell
volumes sum to the solid's exact volume), the documented counts, and the grid
families' own construction for their unchanged task order.
"""

import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from builder.shapes import (
    FAMILY_BY_NAME,
    FRAGMENT_FAMILIES,
    FRAGMENT_MIN_AXIS_RATIO,
    FRAGMENT_MIN_VOLUME_REL,
    FRAGMENT_PLANS,
    GRID_FAMILIES,
    PRESETS,
    ShapeSpecError,
    cell_axis_ratio,
    family_params,
    fracture_cells,
    fracture_solid,
    make_shape,
    preset_specs,
    shape_name,
    task_count,
)
from shapedb.geometry import is_closed, prepare_solid, surface_mass_properties

# docs/shapes.md, "Fragment families": cells per family and preset (plate, beam, ball).
DOCUMENTED = {"starter": (1, 1, 1), "tiny": (3, 2, 3), "demo": (32, 32, 32), "paper": (120, 120, 120)}
DOCUMENTED_TOTAL = {"starter": 17, "tiny": 60, "demo": 642, "paper": 5040}
FRACTURES = sorted({plan[:4] for plans in FRAGMENT_PLANS.values() for plan in plans})


@pytest.mark.parametrize("solid,n,seed,impact", FRACTURES, ids=["-".join(map(str, f)) for f in FRACTURES])
def test_cells_are_closed_convex_and_tile_the_solid(solid, n, seed, impact):
    cells, kept = fracture_cells(solid, n, seed, bool(impact))
    assert len(cells) == n
    total = surface_mass_properties(*fracture_solid(solid)).volume
    volumes = []
    for v, f in cells:
        assert v.dtype == np.float64 and f.dtype == np.int64
        assert is_closed(f, len(v))
        s = prepare_solid(v, f, open_mesh="reject")
        assert not s.inverted and s.mass.volume > 0
        # convex: V_hull - V is rounding only
        assert ConvexHull(v).volume - s.mass.volume <= 1e-9 * s.mass.volume
        volumes.append(s.mass.volume)
    assert abs(sum(volumes) - total) <= 1e-9 * total
    # the kept cells are exactly those passing the documented thresholds
    mean = total / n
    expect = [i for i, (v, f) in enumerate(cells)
              if volumes[i] >= FRAGMENT_MIN_VOLUME_REL * mean
              and cell_axis_ratio(surface_mass_properties(v, f)) >= FRAGMENT_MIN_AXIS_RATIO]
    assert list(kept) == expect


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_counts_as_documented(preset):
    specs = preset_specs(preset)
    counts = tuple(sum(1 for fam, _ in specs if fam == f.name) for f in FRAGMENT_FAMILIES)
    assert counts == DOCUMENTED[preset]
    assert len(specs) == task_count(preset) == DOCUMENTED_TOTAL[preset]


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_grid_families_first_and_unchanged(preset):
    k = PRESETS[preset]
    grid = [(fam.name, p) for fam in GRID_FAMILIES for p in family_params(fam, k)]
    specs = preset_specs(preset)
    assert specs[:len(grid)] == grid
    assert all(FAMILY_BY_NAME[fam].grid == "fracture" for fam, _ in specs[len(grid):])


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_names_unique_and_params_describe_the_cell(preset):
    specs = preset_specs(preset)
    names = [shape_name(fam, p) for fam, p in specs]
    assert len(set(names)) == len(names)
    plans = FRAGMENT_PLANS[preset]
    for fam, p in specs:
        if FAMILY_BY_NAME[fam].grid != "fracture":
            continue
        assert set(p) == {"n", "seed", "impact", "cell"} and all(isinstance(x, float) for x in p.values())
        solid = FAMILY_BY_NAME[fam].solid
        assert (solid, int(p["n"]), int(p["seed"]), int(p["impact"])) in {plan[:4] for plan in plans}
        assert 0 <= p["cell"] < p["n"]


def test_task_list_is_deterministic():
    a = preset_specs("demo")
    fracture_cells.cache_clear()
    b = preset_specs("demo")
    assert a == b
    frag = [(fam, p) for fam, p in a if fam.startswith("fragment_")][::7]
    meshes = [make_shape(fam, p) for fam, p in frag]
    fracture_cells.cache_clear()
    for (fam, p), (v, f) in zip(frag, meshes):
        v2, f2 = make_shape(fam, p)
        np.testing.assert_array_equal(v, v2)
        np.testing.assert_array_equal(f, f2)


def test_make_shape_returns_fresh_arrays():
    fam, p = next((fam, p) for fam, p in preset_specs("tiny") if fam == "fragment_plate")
    v, f = make_shape(fam, p)
    v[:] = 0.0
    v2, _ = make_shape(fam, p)
    assert np.ptp(v2, axis=0).min() > 0


def test_fragment_shapes_spread():
    """Plate cells are flat, beam cells elongated, ball cells chunky (principal radii of gyration)."""
    def radii(fam, preset="demo"):
        out = []
        for name, p in preset_specs(preset):
            if name == fam:
                inertia = surface_mass_properties(*make_shape(name, p)).inertia
                r = np.sort(np.sqrt(np.trace(inertia) / 2.0 - np.linalg.eigvalsh(inertia)))
                out.append(r)
        return np.asarray(out)

    plate, beam, ball = radii("fragment_plate"), radii("fragment_beam"), radii("fragment_ball")
    # flat: smallest radius well below the middle one
    assert np.median(plate[:, 0] / plate[:, 1]) < 0.5
    # elongated: middle radius well below the largest
    assert np.median(beam[:, 1] / beam[:, 2]) < 0.6
    # chunky: smallest radius not far below the largest
    assert np.median(ball[:, 0] / ball[:, 2]) > 0.4


def test_cell_axis_ratio_of_a_box():
    import trimesh.creation

    m = trimesh.creation.box(extents=(2.0, 1.0, 0.2))
    mass = surface_mass_properties(np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64))
    # radii of gyration of a box are proportional to its half-extents
    assert math.isclose(cell_axis_ratio(mass), 0.1, rel_tol=1e-9)


def test_bad_fragment_params():
    with pytest.raises(ShapeSpecError, match="cell"):
        make_shape("fragment_plate", {"n": 4.0, "seed": 1004.0, "impact": 0.0, "cell": 4.0})
    with pytest.raises(ShapeSpecError, match="integer"):
        make_shape("fragment_plate", {"n": 4.5, "seed": 1004.0, "impact": 0.0, "cell": 0.0})
    with pytest.raises(ShapeSpecError, match="impact"):
        make_shape("fragment_ball", {"n": 4.0, "seed": 1004.0, "impact": 2.0, "cell": 0.0})
    with pytest.raises(ShapeSpecError, match="parameters"):
        make_shape("fragment_beam", {"n": 4.0, "seed": 1004.0})
    with pytest.raises(ShapeSpecError, match="no grid"):
        family_params(FAMILY_BY_NAME["fragment_beam"], 4)
    with pytest.raises(ShapeSpecError, match="solid"):
        fracture_solid("torus")


def test_evaluation_fragments_are_not_entries():
    """bench/queries.py's held-out fragments are other cells: no query cell is a database cell."""
    from bench.queries import fracture_solids, fragment_queries

    db = [make_shape(fam, p) for fam, p in preset_specs("paper") if FAMILY_BY_NAME[fam].grid == "fracture"]
    db_keys = {(len(v), round(float(surface_mass_properties(v, f).volume), 9)) for v, f in db}
    queries = fragment_queries(60)
    assert len(queries) == 60
    for q in queries:
        assert (len(q.vertices), round(float(surface_mass_properties(q.vertices, q.faces).volume), 9)) not in db_keys
    # and the solids differ (the queries' ball is the same solid; its seeds are below 1000)
    qs = fracture_solids()
    for kind in ("plate", "beam"):
        assert not np.allclose(np.ptp(qs[kind][0], axis=0), np.ptp(fracture_solid(kind)[0], axis=0))
    assert min(seed for plans in FRAGMENT_PLANS.values() for _, _, seed, _, _ in plans) >= 1000
