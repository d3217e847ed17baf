"""The shape families of the database and the deterministic task list of a preset.

Six grid families (``docs/shapes.md``), after the paper's section 3.1: each
base shape is scaled along the axes its symmetry leaves free, with the aspect
ratios on a geometric grid. Every surface is generated with trimesh at a
fixed resolution (independent of the parameters) and is closed and
outward-oriented.

Three fragment families, for the paper's fracture application: the convex
Voronoi cells (``builder.fracture``) of a slab, a beam and a ball, at several
cell counts, with uniform and impact-clustered seeds, drawn from seeded
generators (:data:`FRAGMENT_PLANS`).

A task is ``(id, family, params, name, vertices, faces)``; its id is its
position in the list, so the list of a preset never changes between runs
(user meshes from ``--from-meshes`` follow, sorted by file name).
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field

import numpy as np

from builder.errors import BuilderError


class ShapeSpecError(BuilderError, ValueError):
    """An unknown preset or family, or bad shape parameters."""


# Fixed surface resolutions (independent of the parameters).
SPHERE_SUBDIVISIONS = 3          # icosphere: 642 vertices, 1280 faces
BOX_SUBDIVISIONS = 3             # 12 * 4^3 = 768 faces
SECTIONS = 32                    # around a circle
MAX_RINGS = 16                   # along the side of a cylinder or tube (see axial_rings)
TORUS_MINOR_SECTIONS = 16
PRISM_SUBDIVISIONS = 3           # 8 * 4^3 = 512 faces

RATIO_MIN = 0.1
"""Smallest aspect ratio of a family axis (the largest is 1)."""

LENGTH_RANGE = (0.1, 3.0)
"""Half-length / radius range of the extruded families (cylinder, prism, tube)."""

TORUS_MINOR_RANGE = (0.1, 0.8)
"""Tube radius / major radius of the torus."""

TUBE_INNER_RANGE = (0.2, 0.9)
"""Inner / outer radius of the hollow cylinder."""


@dataclass(frozen=True)
class Task:
    """One shape to build.

    id : int, the entry id (position in the task list)
    family : str
    params : dict name -> float
    name : str, human readable, unique within a preset
    vertices : (n, 3) float64
    faces : (m, 3) int64
    source : str, the mesh file of a user task ("" for generated shapes)
    load_error : str, why the file could not be read ("" when it could)
    """

    id: int
    family: str
    params: dict
    name: str
    vertices: np.ndarray = field(repr=False)
    faces: np.ndarray = field(repr=False)
    source: str = ""
    load_error: str = ""


def geometric_grid(lo, hi, k):
    """k values (float64) geometrically spaced from lo to hi (k >= 1; k = 1 gives hi)."""
    if k < 1:
        raise ShapeSpecError(f"a grid needs k >= 1 values, got {k}")
    if k == 1:
        return np.array([float(hi)])
    return np.geomspace(lo, hi, k)


def _subdivided(vertices, faces, times):
    import trimesh.remesh

    v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    for _ in range(times):
        v, f = trimesh.remesh.subdivide(v, f)
    return v, f


def _scaled(mesh_vf, scale):
    v, f = mesh_vf
    return np.ascontiguousarray(v * np.asarray(scale, dtype=np.float64)), np.ascontiguousarray(f, dtype=np.int64)


def ellipsoid(b, c):
    """Ellipsoid with semi-axes (1, b, c): ball, disc-like, needle-like."""
    import trimesh.creation

    m = trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS)
    return _scaled((m.vertices, m.faces), (1.0, b, c))


def box(b, c):
    """Box with half-extents (1, b, c): the paper's plates and beams."""
    import trimesh.creation

    m = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    return _scaled(_subdivided(m.vertices, m.faces, BOX_SUBDIVISIONS), (1.0, b, c))


def axial_rings(h):
    """Rings along a side of half-length h: side edges about as long as a section's arc (int)."""
    arc = 2.0 * math.pi / SECTIONS
    return int(min(MAX_RINGS, max(1, math.ceil(2.0 * h / arc))))


def _revolved(profile):
    """Closed surface of a (radius, z) profile revolved about z in SECTIONS sections."""
    import trimesh.creation

    m = trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=SECTIONS)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def cylinder(b, h):
    """Elliptic cylinder, axis z: section semi-axes (1, b), half-length h."""
    z = np.linspace(-h, h, axial_rings(h) + 1)
    profile = [[0.0, -h]] + [[1.0, zz] for zz in z] + [[0.0, h]]
    return _scaled(_revolved(profile), (1.0, b, 1.0))


def _unit_prism():
    """Closed prism over the triangle (-1, 0), (1, 0), (0, 1), z in [-1, 1]."""
    tri = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    v = np.vstack([np.c_[tri, -np.ones(3)], np.c_[tri, np.ones(3)]])
    f = np.array([[0, 2, 1], [3, 4, 5],                      # bottom (-z), top (+z)
                  [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 0, 3], [2, 3, 5]])
    return _subdivided(v, f, PRISM_SUBDIVISIONS)


def wedge(b, h):
    """Triangular prism (wedge), axis z: isosceles section of base 2 and height b, half-length h."""
    return _scaled(_unit_prism(), (1.0, b, h))


def torus(r, b):
    """Torus of major radius 1 and tube radius r, scaled by b along y (elliptic ring)."""
    import trimesh.creation

    m = trimesh.creation.torus(major_radius=1.0, minor_radius=r, major_sections=SECTIONS,
                               minor_sections=TORUS_MINOR_SECTIONS)
    return _scaled((m.vertices, m.faces), (1.0, b, 1.0))


def tube(t, h):
    """Hollow circular cylinder, axis z: outer radius 1, inner radius t, half-length h."""
    z = np.linspace(-h, h, axial_rings(h) + 1)
    profile = [[t, -h]] + [[1.0, zz] for zz in z] + [[t, zz] for zz in z[::-1]]
    return _scaled(_revolved(profile), (1.0, 1.0, 1.0))


# ------------------------------------------------------------- fragment families

PLATE_HALF_EXTENTS = (1.0, 0.75, 0.08)
"""The slab the ``fragment_plate`` family breaks (bench/queries.py breaks another one)."""

BEAM_HALF_EXTENTS = (1.0, 0.1, 0.07)
"""The beam the ``fragment_beam`` family breaks (bench/queries.py breaks another one)."""

FRAGMENT_MIN_VOLUME_REL = 0.02
"""A kept cell has at least this times the mean cell volume (solid volume / cell count)."""

FRAGMENT_MIN_AXIS_RATIO = 0.05
"""A kept cell's smallest principal radius of gyration is at least this times its largest."""

FRAGMENT_SOLIDS = ("plate", "beam", "ball")
"""The convex solids that fragment families break, in task order."""


def fracture_solid(kind):
    """The convex solid of a fragment family.

    ``plate``: box of half-extents :data:`PLATE_HALF_EXTENTS`; ``beam``: box of
    half-extents :data:`BEAM_HALF_EXTENTS`; ``ball``: unit icosphere
    (:data:`SPHERE_SUBDIVISIONS`, 1280 faces).

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    """
    import trimesh.creation

    if kind == "plate" or kind == "beam":
        half = PLATE_HALF_EXTENTS if kind == "plate" else BEAM_HALF_EXTENTS
        m = trimesh.creation.box(extents=2.0 * np.asarray(half))
    elif kind == "ball":
        m = trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS)
    else:
        raise ShapeSpecError(f"unknown fracture solid {kind!r}; known: {list(FRAGMENT_SOLIDS)}")
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def cell_axis_ratio(mass):
    """Smallest over largest principal radius of gyration of a MassProperties (float in [0, 1])."""
    inertia = np.asarray(mass.inertia, dtype=np.float64)
    second = np.trace(inertia) / 2.0 - np.linalg.eigvalsh(inertia)   # principal second moments
    radii = np.sqrt(np.clip(second, 0.0, None))
    return float(radii.min() / radii.max()) if radii.max() > 0 else 0.0


def _admissible(vertices, faces, mean_volume):
    from shapedb.geometry import surface_mass_properties

    mass = surface_mass_properties(vertices, faces)
    return mass.volume >= FRAGMENT_MIN_VOLUME_REL * mean_volume and cell_axis_ratio(mass) >= FRAGMENT_MIN_AXIS_RATIO


@functools.lru_cache(maxsize=64)
def fracture_cells(kind, n_cells, seed, impact):
    """The Voronoi cells of one fracture and the indices of the admissible ones.

    Parameters
    ----------
    kind : str, one of FRAGMENT_SOLIDS
    n_cells : int, seeds of the fracture
    seed : int, seed of the fracture's generators
    impact : bool, seeds clustered around :func:`builder.fracture.impact_point`
        (drawn from ``default_rng((seed, 1))``) instead of uniform

    Returns
    -------
    cells : tuple of n_cells (vertices (n_i, 3) float64, faces (m_i, 3) int64), read-only
    kept : tuple of int, cells of at least FRAGMENT_MIN_VOLUME_REL times the mean volume
        and FRAGMENT_MIN_AXIS_RATIO, in index order
    """
    from builder.fracture import impact_point, voronoi_fracture
    from shapedb.geometry import surface_mass_properties

    v, f = fracture_solid(kind)
    point = impact_point(v, (seed, 1)) if impact else None
    cells = voronoi_fracture(v, f, n_cells, seed=seed, impact=point)
    for cv, cf in cells:
        cv.flags.writeable = False
        cf.flags.writeable = False
    mean_volume = surface_mass_properties(v, f).volume / n_cells
    kept = tuple(i for i, (cv, cf) in enumerate(cells) if _admissible(cv, cf, mean_volume))
    return tuple(cells), kept


def _as_count(value, name):
    x = float(value)
    if not x.is_integer() or x < 0:
        raise ShapeSpecError(f"fragment parameter {name} must be a non-negative integer, got {value!r}")
    return int(x)


def _fragment_maker(kind):
    def make(n, seed, impact, cell):
        """One admissible Voronoi cell of the fracture (n, seed, impact) of the solid."""
        n, seed, impact, cell = (_as_count(x, k) for x, k in ((n, "n"), (seed, "seed"), (impact, "impact"),
                                                               (cell, "cell")))
        if n < 1 or impact > 1:
            raise ShapeSpecError(f"fragment needs n >= 1 and impact 0 or 1, got n={n}, impact={impact}")
        cells, kept = fracture_cells(kind, n, seed, bool(impact))
        if cell not in kept:
            raise ShapeSpecError(f"cell {cell} of the {kind} fracture (n={n}, seed={seed}, impact={impact}) "
                                 f"is not an admissible cell; admissible: {list(kept)}")
        cv, cf = cells[cell]
        return np.array(cv, dtype=np.float64), np.array(cf, dtype=np.int64)

    make.__name__ = f"fragment_{kind}"
    return make


FRAGMENT_PLANS = {
    "starter": (("plate", 4, 1004, 0, 1), ("beam", 4, 1004, 0, 1), ("ball", 8, 1058, 1, 1)),
    "tiny": (("plate", 4, 1004, 0, 3), ("beam", 4, 1004, 0, 2), ("ball", 8, 1058, 1, 3)),
    "demo": tuple((solid, n, seed, impact, take) for solid in FRAGMENT_SOLIDS
                  for n, seed, impact, take in ((4, 1004, 0, 4), (8, 1008, 0, 8), (16, 1066, 1, 10),
                                                (32, 1082, 1, 10))),
    "paper": tuple((solid, n, seed, impact, n) for solid in FRAGMENT_SOLIDS
                   for n, seed, impact in ((4, 1004, 0), (4, 1104, 0), (8, 1008, 0), (8, 1108, 0),
                                           (16, 1016, 0), (16, 1066, 1), (32, 1082, 1), (32, 1182, 1))),
}
"""Fractures of each preset: (solid, cell count, seed, impact 0/1, cells kept).

The first ``take`` admissible cells (by index) of each fracture become tasks.
Seeds are 1000 and above; bench/queries.py breaks other solids with seeds
below 1000, so no query is a database entry.
"""


@dataclass(frozen=True)
class Family:
    """A shape family: generator, parameter names and how its members are chosen.

    grid : "triangle" (both ratios in [RATIO_MIN, 1], second <= first: k(k+1)/2 shapes),
        "rect" (first parameter k values, second ceil(k/2) values over its range)
        or "fracture" (the cells of the preset's FRAGMENT_PLANS for ``solid``)
    solid : str, the fractured solid of a "fracture" family ("" otherwise)
    """

    name: str
    description: str
    params: tuple
    make: object
    grid: str
    ranges: tuple
    solid: str = ""


GRID_FAMILIES = (
    Family("ellipsoid", "ellipsoid, semi-axes (1, b, c), c <= b <= 1 (the paper's ball)",
           ("b", "c"), ellipsoid, "triangle", ((RATIO_MIN, 1.0), (RATIO_MIN, 1.0))),
    Family("box", "box, half-extents (1, b, c), c <= b <= 1 (the paper's plate and beam)",
           ("b", "c"), box, "triangle", ((RATIO_MIN, 1.0), (RATIO_MIN, 1.0))),
    Family("cylinder", "elliptic cylinder, section semi-axes (1, b), half-length h",
           ("b", "h"), cylinder, "rect", ((RATIO_MIN, 1.0), LENGTH_RANGE)),
    Family("wedge", "triangular prism, isosceles section of base 2 and height b, half-length h",
           ("b", "h"), wedge, "rect", ((RATIO_MIN, 1.0), LENGTH_RANGE)),
    Family("torus", "torus, major radius 1, tube radius r, scaled by b along y (non-convex)",
           ("r", "b"), torus, "rect", (TORUS_MINOR_RANGE, (0.3, 1.0))),
    Family("tube", "hollow cylinder, outer radius 1, inner radius t, half-length h (non-convex)",
           ("t", "h"), tube, "rect", (TUBE_INNER_RANGE, LENGTH_RANGE)),
)
_FRAGMENT_DESCRIPTIONS = {
    "plate": "convex Voronoi cell of a slab, half-extents (1, 0.75, 0.08)",
    "beam": "convex Voronoi cell of a beam, half-extents (1, 0.1, 0.07)",
    "ball": "convex Voronoi cell of a unit ball (icosphere, 1280 faces)",
}
FRAGMENT_FAMILIES = tuple(
    Family(f"fragment_{kind}", _FRAGMENT_DESCRIPTIONS[kind] + ": n cells, seed, impact 0/1, cell index",
           ("n", "seed", "impact", "cell"), _fragment_maker(kind), "fracture", (), kind)
    for kind in FRAGMENT_SOLIDS)
FAMILIES = GRID_FAMILIES + FRAGMENT_FAMILIES
"""Every family, in task order."""
FAMILY_BY_NAME = {f.name: f for f in FAMILIES}

#: Values per axis (k) of each preset's grid families: triangle families give k(k+1)/2 shapes,
#: rect k*ceil(k/2). The fragment families follow FRAGMENT_PLANS. ``starter`` (17 shapes) is what
#: ``make run`` serves while the default database (``demo``) builds.
PRESETS = {"starter": 2, "tiny": 4, "demo": 13, "paper": 39}


def family_params(family, k):
    """Parameter dicts of a family for k values per axis, in a fixed order.

    Returns
    -------
    list of dict name -> float (rounded to 6 decimals so names and keys are stable)
    """
    if family.grid == "fracture":
        raise ShapeSpecError(f"family {family.name} has no grid: its members follow FRAGMENT_PLANS "
                             "(family_specs)")
    (lo1, hi1), (lo2, hi2) = family.ranges
    n1, n2 = family.params
    out = []
    if family.grid == "triangle":
        values = geometric_grid(lo1, hi1, k)
        for i in range(k - 1, -1, -1):          # first ratio from 1 downwards
            for j in range(i, -1, -1):          # second ratio <= first
                out.append({n1: round(float(values[i]), 6), n2: round(float(values[j]), 6)})
    elif family.grid == "rect":
        first = geometric_grid(lo1, hi1, k)
        second = geometric_grid(lo2, hi2, math.ceil(k / 2))
        for a in first[::-1]:
            for b in second:
                out.append({n1: round(float(a), 6), n2: round(float(b), 6)})
    else:
        raise ShapeSpecError(f"unknown grid kind {family.grid!r} of family {family.name}")
    return out


def fragment_params(family, preset):
    """Parameter dicts of a fragment family in a preset, in FRAGMENT_PLANS order.

    Returns
    -------
    list of dict with float values ``n``, ``seed``, ``impact``, ``cell``

    Raises
    ------
    ShapeSpecError if a fracture has fewer admissible cells than its plan keeps.
    """
    out = []
    for solid, n, seed, impact, take in FRAGMENT_PLANS[preset]:
        if solid != family.solid:
            continue
        _, kept = fracture_cells(solid, n, seed, bool(impact))
        if len(kept) < take:
            raise ShapeSpecError(f"the {solid} fracture (n={n}, seed={seed}, impact={impact}) has only "
                                 f"{len(kept)} admissible cells, the plan keeps {take}")
        out += [{"n": float(n), "seed": float(seed), "impact": float(impact), "cell": float(c)}
                for c in kept[:take]]
    return out


def family_specs(family, preset):
    """Parameter dicts of any family in a preset, in task order (list of dict name -> float)."""
    if preset not in PRESETS:
        raise ShapeSpecError(f"unknown preset {preset!r}; known: {sorted(PRESETS)}")
    if family.grid == "fracture":
        return fragment_params(family, preset)
    return family_params(family, PRESETS[preset])


def shape_name(family, params):
    """Stable, human-readable entry name, e.g. ``box-b0.5-c0.1``."""
    return family + "".join(f"-{k}{v:.4g}" for k, v in params.items())


def make_shape(family, params):
    """Surface mesh of one family member.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    """
    fam = FAMILY_BY_NAME.get(family)
    if fam is None:
        raise ShapeSpecError(f"unknown family {family!r}; known: {sorted(FAMILY_BY_NAME)}")
    if set(params) != set(fam.params):
        raise ShapeSpecError(f"family {family} takes parameters {fam.params}, got {sorted(params)}")
    return fam.make(*(float(params[p]) for p in fam.params))


def preset_specs(preset):
    """(family, params) pairs of a preset, in task order (no meshes generated).

    Raises
    ------
    ShapeSpecError for an unknown preset.
    """
    if preset not in PRESETS:
        raise ShapeSpecError(f"unknown preset {preset!r}; known: {sorted(PRESETS)}")
    return [(fam.name, p) for fam in FAMILIES for p in family_specs(fam, preset)]


MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb")
USER_FAMILY = "user"


def user_mesh_files(directory):
    """Mesh files of a directory (not recursive), sorted by file name."""
    if not os.path.isdir(directory):
        raise ShapeSpecError(f"--from-meshes: {directory} is not a directory")
    names = sorted(n for n in os.listdir(directory) if os.path.splitext(n)[1].lower() in MESH_SUFFIXES)
    return [os.path.join(os.path.abspath(directory), n) for n in names]


def task_list(preset, from_meshes=None, limit=None):
    """The deterministic task list of a preset, then the user meshes.

    Parameters
    ----------
    preset : str, a key of PRESETS
    from_meshes : str or None, a directory of mesh files (OBJ/STL/PLY/OFF/GLB)
    limit : int or None, keep only the first ``limit`` preset shapes (tests, benchmarks)

    Yields
    ------
    Task, ids 0, 1, 2, ... in order. A user file that cannot be read still
    yields a task (with empty arrays) so that the pipeline records the failure.
    """
    specs = preset_specs(preset)
    if limit is not None:
        specs = specs[:limit]
    i = 0
    for family, params in specs:
        v, f = make_shape(family, params)
        yield Task(i, family, params, shape_name(family, params), v, f)
        i += 1
    if from_meshes is not None:
        from shapedb.errors import MeshError
        from shapedb.meshfile import load_mesh_file

        for path in user_mesh_files(from_meshes):
            error = ""
            try:
                v, f = load_mesh_file(path)
            except (MeshError, OSError) as exc:
                v, f = np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
                error = f"{type(exc).__name__}: {exc}"
            yield Task(i, USER_FAMILY, {}, os.path.basename(path), v, f, source=path, load_error=error)
            i += 1


def task_count(preset, from_meshes=None, limit=None):
    """Number of tasks of :func:`task_list` without generating meshes."""
    n = len(preset_specs(preset))
    if limit is not None:
        n = min(n, limit)
    if from_meshes is not None:
        n += len(user_mesh_files(from_meshes))
    return n
