"""The shape families of the database and the deterministic task list of a preset.

Six families (``docs/shapes.md``), after the paper's section 3.1: each base
shape is scaled along the axes its symmetry leaves free, with the aspect
ratios on a geometric grid. Every surface is generated with trimesh at a
fixed resolution (independent of the parameters) and is closed and
outward-oriented.

A task is ``(id, family, params, name, vertices, faces)``; its id is its
position in the list, so the list of a preset never changes between runs
(user meshes from ``--from-meshes`` follow, sorted by file name).
"""

from __future__ import annotations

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


@dataclass(frozen=True)
class Family:
    """A shape family: generator, parameter names and how its grid is swept.

    grid : "triangle" (both ratios in [RATIO_MIN, 1], second <= first: k(k+1)/2 shapes)
        or "rect" (first parameter k values, second ceil(k/2) values over its range)
    """

    name: str
    description: str
    params: tuple
    make: object
    grid: str
    ranges: tuple


FAMILIES = (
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
FAMILY_BY_NAME = {f.name: f for f in FAMILIES}

#: Values per axis (k) of each preset: triangle families give k(k+1)/2 shapes, rect k*ceil(k/2).
PRESETS = {"tiny": 4, "demo": 13, "paper": 39}


def family_params(family, k):
    """Parameter dicts of a family for k values per axis, in a fixed order.

    Returns
    -------
    list of dict name -> float (rounded to 6 decimals so names and keys are stable)
    """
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
    k = PRESETS[preset]
    return [(fam.name, p) for fam in FAMILIES for p in family_params(fam, k)]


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
