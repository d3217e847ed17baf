"""Reproducible, seeded query sets for the evaluation (``bench/evaluate.py``).

Four sets:

``in_family``
    Members of the database's families (``builder.shapes``) with parameters
    strictly between the preset's grid points (a random position between 25 %
    and 75 % of a grid interval, in log space), meshed with other resolutions
    or another tessellation than the builder's (uv spheres instead of
    icospheres, other section and subdivision counts), under a random
    rotation, translation and uniform scale.
``fragment``
    Voronoi fragments (``builder.fracture``) of a plate, a beam and a ball,
    each broken into 20 to 100 pieces clustered around an impact point.
``out_of_family``
    Solids no family generates: capsule, cone, star prism, L-bracket,
    T-beam, U-channel, cross, hexagonal prism, lathe (vase), hemisphere,
    pyramid, and convex hulls of unions of primitives' points, under a random
    pose.
``real``
    Real CAD and scanned meshes shipped as test fixtures
    (``tests/fixtures/meshes``, see its ``LICENSE.md``; cycled in name order),
    equal vertices merged, under a random pose.

Every query is a closed, outward triangle mesh. ``python bench/queries.py
--db DIR --out DIR`` writes them as OBJ files and a ``manifest.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import dataclass, field

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.extrude import extrude  # noqa: E402
from builder.fracture import voronoi_fracture  # noqa: E402
from builder.shapes import FAMILY_BY_NAME, PRESETS  # noqa: E402

SETS = ("in_family", "fragment", "out_of_family", "real")
REAL_MESH_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "fixtures", "meshes")
"""Directory of the ``real`` set's mesh files."""
DIAGNOSTIC_SETS = ("on_grid",)
"""Not a target set: database members themselves (on the grid), re-meshed and posed like ``in_family``,
to separate the error of the pose / tessellation / descriptor from the database's density."""
SCALE_RANGE = (0.1, 10.0)
"""Uniform scales of the posed queries, log-uniform."""
FRAGMENT_RANGE = (20, 100)
"""Pieces per fractured solid."""
FRAGMENT_SEED_LIMIT = 1000
"""The fragment families of the presets (``builder.shapes.FRAGMENT_PLANS``) use fracture seeds from here up."""


@dataclass(frozen=True)
class Query:
    """One query mesh.

    qid : str, unique, e.g. ``in_family-003``
    set : one of SETS
    kind : family name, fractured solid, or out-of-family generator
    vertices : (n, 3) float64, faces : (m, 3) int64
    params : dict of floats/ints describing the shape (family parameters, resolution, piece index)
    pose : dict with ``rotation`` (3x3 list), ``translation`` (3,), ``scale`` (float), or empty
    """

    qid: str
    set: str
    kind: str
    vertices: np.ndarray = field(repr=False)
    faces: np.ndarray = field(repr=False)
    params: dict = field(default_factory=dict)
    pose: dict = field(default_factory=dict)


def _vf(mesh):
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def _subdivide(v, f, times):
    import trimesh.remesh

    for _ in range(times):
        v, f = trimesh.remesh.subdivide(v, f)
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)


def random_pose(rng):
    """A random proper rotation, translation and log-uniform scale: dict."""
    from scipy.spatial.transform import Rotation

    R = Rotation.random(random_state=rng).as_matrix()
    scale = float(math.exp(rng.uniform(math.log(SCALE_RANGE[0]), math.log(SCALE_RANGE[1]))))
    t = rng.normal(0.0, 3.0, 3) * scale
    return {"rotation": R.tolist(), "translation": t.tolist(), "scale": scale}


def apply_pose(vertices, pose):
    """``(n, 3) float64``: ``scale * R @ v + t`` per vertex."""
    R = np.asarray(pose["rotation"], dtype=np.float64)
    return pose["scale"] * (vertices @ R.T) + np.asarray(pose["translation"], dtype=np.float64)


# ----------------------------------------------------------- in-family meshes
# Same solids as builder.shapes (same parameters), other tessellations.

def _ellipsoid(b, c, res):
    import trimesh.creation

    v, f = _vf(trimesh.creation.uv_sphere(radius=1.0, count=[res, res]))
    return v * (1.0, b, c), f


def _box(b, c, res):
    import trimesh.creation

    v, f = _subdivide(*_vf(trimesh.creation.box(extents=(2.0, 2.0, 2.0))), res)
    return v * (1.0, b, c), f


def _cylinder(b, h, res):
    import trimesh.creation

    v, f = _vf(trimesh.creation.cylinder(radius=1.0, height=2.0, sections=res))
    return v * (1.0, b, h), f


def _wedge(b, h, res):
    tri = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    v, f = extrude(tri, 2.0)
    v, f = _subdivide(v - (0.0, 0.0, 1.0), f, res)
    return v * (1.0, b, h), f


def _torus(r, b, res):
    import trimesh.creation

    v, f = _vf(trimesh.creation.torus(major_radius=1.0, minor_radius=r, major_sections=res,
                                      minor_sections=max(8, res // 2)))
    return v * (1.0, b, 1.0), f


def _tube(t, h, res):
    import trimesh.creation

    v, f = _vf(trimesh.creation.annulus(r_min=t, r_max=1.0, height=2.0, sections=res))
    return v * (1.0, 1.0, h), f


#: family -> (mesher(p1, p2, res), resolutions other than the builder's)
IN_FAMILY_MESHERS = {
    "ellipsoid": (_ellipsoid, (16, 24, 40)),   # uv spheres (builder: icosphere)
    "box": (_box, (0, 1, 2)),                  # subdivisions (builder: 3)
    "cylinder": (_cylinder, (16, 24, 48)),     # sections (builder: 32)
    "wedge": (_wedge, (0, 1, 2)),              # subdivisions (builder: 3)
    "torus": (_torus, (20, 24, 40)),           # major sections (builder: 32 x 16)
    "tube": (_tube, (16, 24, 48)),             # sections (builder: 32)
}


def off_grid_value(lo, hi, k, u):
    """Value at fractional grid index ``u`` of a ``k``-point geometric grid from lo to hi."""
    if k <= 1:
        return float(hi)
    return float(lo * (hi / lo) ** (u / (k - 1)))


def off_grid_params(family, k, rng):
    """Parameters of ``family`` strictly between the grid points of a k-value preset: dict."""
    fam = FAMILY_BY_NAME[family]
    (lo1, hi1), (lo2, hi2) = fam.ranges
    k1 = k
    k2 = k if fam.grid == "triangle" else math.ceil(k / 2)
    u1 = rng.integers(0, max(1, k1 - 1)) + rng.uniform(0.25, 0.75)
    u2 = rng.integers(0, max(1, k2 - 1)) + rng.uniform(0.25, 0.75)
    if fam.grid == "triangle" and u2 > u1:  # second ratio <= first
        u1, u2 = u2, u1
    n1, n2 = fam.params
    return {n1: off_grid_value(lo1, hi1, k1, u1), n2: off_grid_value(lo2, hi2, k2, u2)}


def in_family_queries(families, k, n, seed=0):
    """``n`` off-grid, re-meshed, posed members of ``families`` (cycled in order).

    Parameters
    ----------
    families : sequence of family names (of builder.shapes)
    k : int, the preset's values per axis (builder.shapes.PRESETS)
    n : int
    seed : int

    Returns
    -------
    list of Query
    """
    rng = np.random.default_rng([seed, 1])
    out = []
    for i in range(n):
        family = families[i % len(families)]
        mesher, resolutions = IN_FAMILY_MESHERS[family]
        params = off_grid_params(family, k, rng)
        res = int(resolutions[rng.integers(len(resolutions))])
        v, f = mesher(*params.values(), res)
        pose = random_pose(rng)
        out.append(Query(f"in_family-{i:03d}", "in_family", family, apply_pose(v, pose), f,
                         {**params, "resolution": res}, pose))
    return out


def on_grid_queries(families, k, n, seed=0):
    """``n`` grid members of ``families`` (cycled), re-meshed and posed like :func:`in_family_queries`."""
    from builder.shapes import family_params

    rng = np.random.default_rng([seed, 4])
    out = []
    for i in range(n):
        family = families[i % len(families)]
        mesher, resolutions = IN_FAMILY_MESHERS[family]
        grid = family_params(FAMILY_BY_NAME[family], k)
        params = {name: float(x) for name, x in grid[int(rng.integers(len(grid)))].items()}
        res = int(resolutions[rng.integers(len(resolutions))])
        v, f = mesher(*params.values(), res)
        pose = random_pose(rng)
        out.append(Query(f"on_grid-{i:03d}", "on_grid", family, apply_pose(v, pose), f,
                         {**params, "resolution": res}, pose))
    return out


# ----------------------------------------------------------------- fragments

def fracture_solids():
    """The three solids the paper breaks: name -> (vertices, faces)."""
    import trimesh.creation

    plate = _subdivide(*_vf(trimesh.creation.box(extents=(2.0, 1.6, 0.2))), 0)
    beam = _subdivide(*_vf(trimesh.creation.box(extents=(2.0, 0.24, 0.24))), 0)
    ball = _vf(trimesh.creation.icosphere(subdivisions=3, radius=1.0))
    return {"plate": plate, "beam": beam, "ball": ball}


def fragment_queries(n, seed=0):
    """``n`` Voronoi fragments drawn from the plate, beam and ball (cycled).

    Each solid is broken once (20 to 100 pieces, seeds clustered around an
    impact point on its surface); the fragments of each are drawn without
    replacement. The slab and beam differ from the database's fragment
    families' and every fracture seed is below :data:`FRAGMENT_SEED_LIMIT`, so
    no query is a database entry.

    Returns
    -------
    list of Query (vertices in the solid's frame: no extra pose)
    """
    if not 0 <= seed < FRAGMENT_SEED_LIMIT // 10:
        raise ValueError(f"seed must be in [0, {FRAGMENT_SEED_LIMIT // 10}): the fractures' seeds "
                         f"(seed * 10 + solid) stay below the database fragment families' {FRAGMENT_SEED_LIMIT}")
    rng = np.random.default_rng([seed, 2])
    solids = fracture_solids()
    pools = {}
    for j, (name, (v, f)) in enumerate(solids.items()):
        n_pieces = int(rng.integers(FRAGMENT_RANGE[0], FRAGMENT_RANGE[1] + 1))
        impact = v[int(rng.integers(len(v)))] * 0.9
        pieces = voronoi_fracture(v, f, n_pieces, seed=seed * 10 + j, impact=impact)
        pools[name] = (n_pieces, impact, list(rng.permutation(len(pieces))), pieces)
    out = []
    names = list(solids)
    for i in range(n):
        name = names[i % len(names)]
        n_pieces, impact, order, pieces = pools[name]
        if not order:
            raise ValueError(f"asked for more fragments of {name} than its {n_pieces} pieces")
        p = int(order.pop(0))
        pv, pf = pieces[p]
        out.append(Query(f"fragment-{i:03d}", "fragment", name, pv, pf,
                         {"n_pieces": n_pieces, "piece": p, "impact": [float(x) for x in impact]}))
    return out


# ------------------------------------------------------------ out of family

def _star(rng):
    k = int(rng.integers(5, 8))
    r_in = rng.uniform(0.35, 0.6)
    ang = np.arange(2 * k) * math.pi / k
    rad = np.where(np.arange(2 * k) % 2 == 0, 1.0, r_in)
    return extrude(np.c_[rad * np.cos(ang), rad * np.sin(ang)], rng.uniform(0.2, 1.0)), {"points": k, "r_in": r_in}


def _l_bracket(rng):
    a, b, t = rng.uniform(1.0, 2.0), rng.uniform(0.6, 1.5), rng.uniform(0.15, 0.4)
    poly = [(0, 0), (a, 0), (a, t), (t, t), (t, b), (0, b)]
    return extrude(poly, rng.uniform(0.3, 1.0)), {"a": a, "b": b, "t": t}


def _t_beam(rng):
    w, h, t = rng.uniform(0.8, 1.5), rng.uniform(0.6, 1.5), rng.uniform(0.1, 0.3)
    poly = [(-w / 2, h - t), (-t / 2, h - t), (-t / 2, 0), (t / 2, 0), (t / 2, h - t), (w / 2, h - t),
            (w / 2, h), (-w / 2, h)]
    return extrude(poly, rng.uniform(1.5, 3.0)), {"w": w, "h": h, "t": t}


def _u_channel(rng):
    w, h, t = rng.uniform(0.8, 1.5), rng.uniform(0.5, 1.2), rng.uniform(0.1, 0.25)
    poly = [(0, 0), (w, 0), (w, h), (w - t, h), (w - t, t), (t, t), (t, h), (0, h)]
    return extrude(poly, rng.uniform(1.0, 3.0)), {"w": w, "h": h, "t": t}


def _cross(rng):
    a, t = rng.uniform(0.8, 1.5), rng.uniform(0.2, 0.5)
    poly = [(t, t), (a, t), (a, -t), (t, -t), (t, -a), (-t, -a), (-t, -t), (-a, -t), (-a, t), (-t, t), (-t, a), (t, a)]
    return extrude(poly, rng.uniform(0.2, 0.8)), {"a": a, "t": t}


def _hex_prism(rng):
    ang = np.arange(6) * math.pi / 3
    return extrude(np.c_[np.cos(ang), np.sin(ang)], rng.uniform(0.2, 3.0)), {}


def _capsule(rng):
    import trimesh.creation

    r = rng.uniform(0.2, 0.6)
    return _vf(trimesh.creation.capsule(height=rng.uniform(0.5, 2.5), radius=r, count=[24, 24])), {"radius": r}


def _cone(rng):
    import trimesh.creation

    r = rng.uniform(0.3, 1.0)
    return _vf(trimesh.creation.cone(radius=r, height=rng.uniform(0.5, 2.0), sections=32)), {"radius": r}


def _vase(rng):
    import trimesh.creation

    z = np.linspace(0.0, 1.5, 7)
    r = 0.35 + 0.25 * np.sin(z * rng.uniform(2.0, 4.0) + rng.uniform(0, 1)) + 0.1
    profile = np.vstack([[0.0, 0.0], np.c_[r, z], [0.0, 1.5]])
    return _vf(trimesh.creation.revolve(profile, sections=32)), {}


def _hemisphere(rng):
    import trimesh.creation

    v = np.asarray(trimesh.creation.icosphere(subdivisions=3).vertices)
    v = np.vstack([v[v[:, 2] > 0], np.c_[v[np.abs(v[:, 2]) < 0.3][:, :2], np.zeros(np.sum(np.abs(v[:, 2]) < 0.3))]])
    return _vf(trimesh.convex.convex_hull(v * (1.0, rng.uniform(0.6, 1.0), 1.0))), {}


def _pyramid(rng):
    import trimesh

    h = rng.uniform(0.5, 2.0)
    v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0], [0, 0, h]], dtype=float)
    return _vf(trimesh.convex.convex_hull(v)), {"h": h}


def _hull_union(rng):
    import trimesh

    pts = []
    for _ in range(int(rng.integers(2, 4))):
        c = rng.normal(0, 0.8, 3)
        if rng.random() < 0.5:
            s = np.asarray(trimesh.creation.icosphere(subdivisions=2, radius=rng.uniform(0.3, 0.8)).vertices)
        else:
            s = np.asarray(trimesh.creation.box(extents=rng.uniform(0.3, 1.2, 3)).vertices)
        pts.append(s + c)
    return _vf(trimesh.convex.convex_hull(np.vstack(pts))), {}


OUT_OF_FAMILY = {
    "capsule": _capsule, "cone": _cone, "star_prism": _star, "l_bracket": _l_bracket, "t_beam": _t_beam,
    "u_channel": _u_channel, "cross": _cross, "hex_prism": _hex_prism, "vase": _vase,
    "hemisphere": _hemisphere, "pyramid": _pyramid, "hull_union": _hull_union,
}


def out_of_family_queries(n, seed=0):
    """``n`` posed solids from :data:`OUT_OF_FAMILY` (generators cycled in order): list of Query."""
    rng = np.random.default_rng([seed, 3])
    kinds = list(OUT_OF_FAMILY)
    out = []
    for i in range(n):
        kind = kinds[i % len(kinds)]
        (v, f), params = OUT_OF_FAMILY[kind](rng)
        pose = random_pose(rng)
        params = {k: float(x) for k, x in params.items()}
        out.append(Query(f"out_of_family-{i:03d}", "out_of_family", kind, apply_pose(v, pose), f, params, pose))
    return out


def real_mesh(path):
    """Vertices ``(n, 3) float64`` and faces ``(m, 3) int64`` of a fixture mesh file, equal vertices merged.

    Raises
    ------
    ValueError
        If the file's surface is not closed.
    """
    from shapedb.geometry.mesh import check_arrays, clean, is_closed
    from shapedb.meshfile import load_mesh_file

    v, f = clean(*check_arrays(*load_mesh_file(path)))
    if not is_closed(f, len(v)):
        raise ValueError(f"{path}: not a closed surface")
    return v, f


def real_mesh_names(directory=REAL_MESH_DIR):
    """The OBJ and STL file names of ``directory``, sorted."""
    return sorted(x for x in os.listdir(directory) if x.lower().endswith((".obj", ".stl")))


def real_queries(n, seed=0, directory=REAL_MESH_DIR):
    """``n`` posed real meshes from ``directory`` (its OBJ/STL files cycled in name order): list of Query.

    :func:`query_sets` asks for at most one query per file (their ground truths are the costly part).
    """
    names = real_mesh_names(directory)
    if n and not names:
        raise ValueError(f"no .obj / .stl mesh in {directory}")
    rng = np.random.default_rng([seed, 5])
    meshes = {}
    out = []
    for i in range(n):
        name = names[i % len(names)]
        if name not in meshes:
            meshes[name] = real_mesh(os.path.join(directory, name))
        v, f = meshes[name]
        pose = random_pose(rng)
        out.append(Query(f"real-{i:03d}", "real", os.path.splitext(name)[0], apply_pose(v, pose), f,
                         {"file": name}, pose))
    return out


def query_sets(families, k, n_per_set, seed=0, diagnostic=0):
    """The four sets (and optionally the on-grid diagnostic set): dict set name -> list of Query.

    Parameters
    ----------
    families : sequence of family names present in the database
    k : int, values per axis of the database's preset
    n_per_set : int or dict set -> int
    seed : int
    diagnostic : int, queries of the ``on_grid`` set (0: none)
    """
    n = n_per_set if isinstance(n_per_set, dict) else {s: int(n_per_set) for s in SETS}
    out = {
        "in_family": in_family_queries(families, k, n["in_family"], seed),
        "fragment": fragment_queries(n["fragment"], seed),
        "out_of_family": out_of_family_queries(n["out_of_family"], seed),
        "real": real_queries(min(n.get("real", 0), len(real_mesh_names())), seed),
    }
    if diagnostic:
        out["on_grid"] = on_grid_queries(families, k, int(diagnostic), seed)
    return out


def db_families(manifest):
    """(families, k) of a database manifest: the family names in manifest order and the preset's k."""
    fams = [name for name in manifest.get("families", {}) if name in IN_FAMILY_MESHERS]
    k = PRESETS.get(manifest.get("name"), PRESETS["demo"])
    return fams, k


def write_obj(path, vertices, faces):
    """Write an OBJ file (vertices ``%.17g``, 1-based faces)."""
    with open(path, "w") as fh:
        for p in vertices:
            fh.write(f"v {p[0]:.17g} {p[1]:.17g} {p[2]:.17g}\n")
        for t in faces:
            fh.write(f"f {t[0] + 1} {t[1] + 1} {t[2] + 1}\n")


def write_queries(sets, out_dir):
    """Write every query as ``<qid>.obj`` and a ``manifest.json``; returns the manifest path."""
    os.makedirs(out_dir, exist_ok=True)
    manifest = []
    for queries in sets.values():
        for q in queries:
            write_obj(os.path.join(out_dir, q.qid + ".obj"), q.vertices, q.faces)
            manifest.append({"qid": q.qid, "set": q.set, "kind": q.kind, "file": q.qid + ".obj",
                             "params": q.params, "pose": q.pose})
    path = os.path.join(out_dir, "manifest.json")
    with open(path, "w") as fh:
        json.dump(manifest, fh, indent=1)
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description="Write the evaluation query sets as OBJ files + manifest.json")
    ap.add_argument("--db", help="database directory (its families and preset); default: the demo preset's")
    ap.add_argument("--out", required=True)
    ap.add_argument("--queries", type=int, default=20, help="queries per set")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.db:
        from store.reader import DatabaseReader

        reader = DatabaseReader(args.db)
        families, k = db_families(reader.manifest)
        reader.close()
    else:
        families, k = list(IN_FAMILY_MESHERS), PRESETS["demo"]
    path = write_queries(query_sets(families, k, args.queries, args.seed), args.out)
    print(path)


if __name__ == "__main__":
    main()
