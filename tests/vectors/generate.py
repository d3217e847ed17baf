"""Generate the shared geometry-protocol test vectors (``tests/vectors/*.msgpack``).

Run: ``.venv/bin/python tests/vectors/generate.py``. The Python tests and the
C tests read the files; ``README.md`` beside this script documents the layout.
Each vector is checked not to sit on a knife edge (docs/descriptors.md,
section 6): a 1e-12 relative perturbation of its vertices must not change any
occupancy bit, frame count or degeneracy class.
"""

import os
import sys

import msgpack
import numpy as np
import trimesh

from shapedb.errors import DescriptorError, MeshError, WireError
from shapedb.geometry import describe, distance
from shapedb.geometry.mesh import prepare_solid
from shapedb.geometry.topology import surface_topology
from shapedb.wire import (
    CENTER_RANGE,
    FRAME_ORIGIN_MAX,
    MOMENT_RANGE,
    SCALE_RANGE,
    VOLUME_RANGE,
    descriptor_from_wire,
    descriptor_to_wire,
    encode_array,
)

HERE = os.path.dirname(os.path.abspath(__file__))
VARIANTS = [("moment", "surface"), ("voxel", "surface"), ("improved_voxel", "surface"),
            ("voxel", "nodes"), ("improved_voxel", "nodes")]
GRID = 10


def _rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def extrude(polygon, triangles, height):
    """Closed prism over a simple CCW polygon (k, 2) with a given triangulation (t, 3)."""
    poly = np.asarray(polygon, dtype=np.float64)
    k = len(poly)
    v = np.vstack([np.c_[poly, np.zeros(k)], np.c_[poly, np.full(k, height)]])
    tri = np.asarray(triangles, dtype=np.int64)
    faces = [tri[:, ::-1], tri + k]
    for i in range(k):
        j = (i + 1) % k
        faces.append([[i, j, j + k], [i, j + k, i + k]])
    return trimesh.Trimesh(v, np.vstack(faces), process=False)


def voxel_surface(filled):
    """Closed, outward surface (vertices (n, 3), faces (m, 3)) of a set of unit cubes.

    ``filled`` is an (a, b, c) bool array; every face between a filled and an
    empty cell becomes two triangles. Cells that touch along an edge only
    would make the surface non-manifold: callers avoid them.
    """
    filled = np.pad(np.asarray(filled, dtype=bool), 1)
    quads = []
    for axis in range(3):
        u, w = (axis + 1) % 3, (axis + 2) % 3  # e_u x e_w = e_axis
        for step in (1, -1):
            for cell in np.argwhere(filled & ~np.roll(filled, -step, axis=axis)):
                o = cell.astype(np.float64)
                o[axis] += 1.0 if step > 0 else 0.0
                du, dw = np.eye(3)[u], np.eye(3)[w]
                if step < 0:
                    du, dw = dw, du
                quads.append([o, o + du, o + du + dw, o + dw])
    q = np.asarray(quads)
    v = q.reshape(-1, 3)
    idx = np.arange(len(v)).reshape(-1, 4)
    faces = np.vstack([idx[:, [0, 1, 2]], idx[:, [0, 2, 3]]])
    solid = prepare_solid(v, faces, open_mesh="reject")  # merges the repeated corners, orients outward
    return solid.vertices, solid.faces


def _double_torus():
    """A slab of 5 x 3 x 1 cells with two holes: genus 2."""
    cells = np.ones((5, 3, 1), dtype=bool)
    cells[1, 1, 0] = cells[3, 1, 0] = False
    v, f = voxel_surface(cells)
    return trimesh.Trimesh(v * [1.0, 1.0, 0.7], f, process=False)


def _two_spheres():
    a = trimesh.creation.icosphere(1, radius=1.0)
    b = trimesh.creation.icosphere(1, radius=0.6)
    b.apply_translation([2.2, 0.3, -0.1])
    return trimesh.Trimesh(np.vstack([a.vertices, b.vertices]), np.vstack([a.faces, b.faces + len(a.vertices)]),
                           process=False)


def _l_shape():
    poly = [(0, 0), (2, 0), (2, 0.6), (0.6, 0.6), (0.6, 1.5), (0, 1.5)]
    return extrude(poly, [(0, 1, 2), (0, 2, 3), (0, 3, 4), (0, 4, 5)], 0.4)


def shapes():
    rng = np.random.default_rng(20261212)
    box = trimesh.creation.box((2.0, 1.0, 0.5))
    dup = trimesh.Trimesh(box.vertices[box.faces].reshape(-1, 3), np.arange(36).reshape(-1, 3), process=False)
    inv = trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)
    cloud = rng.normal(size=(40, 3)) * [1.5, 1.0, 0.6]
    base = {
        "box_coarse": box,
        "box_fine": box.subdivide().subdivide(),
        "box_duplicated_vertices": dup,
        "box_inverted": inv,
        "cube": trimesh.creation.box((1.0, 1.0, 1.0)),
        "square_beam": trimesh.creation.box((3.0, 0.7, 0.7)),
        "cylinder_32": trimesh.creation.cylinder(0.4, 2.0, sections=32),
        "cylinder_7": trimesh.creation.cylinder(0.5, 1.2, sections=7),
        "icosphere_2": trimesh.creation.icosphere(2),
        "torus": trimesh.creation.torus(1.0, 0.3, major_sections=24, minor_sections=12),
        "fragment": trimesh.convex.convex_hull(cloud),
        "l_shape": _l_shape(),
        "two_spheres": _two_spheres(),
        "double_torus": _double_torus(),
        "tetrahedron": trimesh.Trimesh([[0, 0, 0], [1.3, 0, 0], [0.2, 0.9, 0], [0.4, 0.3, 0.8]],
                                       [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]], process=False),
    }
    out = []
    for name, mesh in base.items():
        R = _rotation(rng)
        scale = float(rng.uniform(0.3, 3.0))
        shift = rng.uniform(-5, 5, size=3)
        v = (np.asarray(mesh.vertices, dtype=np.float64) @ R.T) * scale + shift
        out.append((name, v, np.asarray(mesh.faces, dtype=np.int64)))
    return out


def rejected():
    """Meshes every implementation refuses, by name: (name, vertices (n, 3) float64, faces (m, 3) int64).

    Around the coordinate range (COORD_MAX, EXTENT_MIN: before cleaning, and
    the extent again after it), plus one of each earlier check.
    """
    box = trimesh.creation.box((2.0, 1.0, 0.5))
    v, f = np.asarray(box.vertices, dtype=np.float64), np.asarray(box.faces, dtype=np.int64)
    beyond = v.copy()
    beyond[5, 1] = -3e40
    nan = v.copy()
    nan[3, 2] = np.nan
    high = f.copy()
    high[4, 1] = len(v)
    return [
        ("coordinate_beyond_coord_max", beyond, f),
        ("scaled_1e100", v * 1e100, f),
        ("scaled_1e150", v * 1e150, f),
        ("scaled_1e-100", v * 1e-100, f),
        ("too_small_after_cleaning", np.vstack([v * 1e-45, [[1.0, 1.0, 1.0]]]), f),  # the extra vertex is unused
        ("nan_coordinate", nan, f),
        ("face_index_high", v, high),
        ("three_faces", v, f[:3]),
    ]


def write_errors():
    """errors/errors.msgpack: each rejected mesh with the SDK's error code and message."""
    cases = []
    for name, v, f in rejected():
        try:
            describe(v, f, backend="numpy")
        except MeshError as exc:
            cases.append({"name": name, "vertices": encode_array(v), "faces": encode_array(f),
                          "code": exc.code, "message": str(exc)})
        else:
            raise SystemExit(f"error vector {name} is accepted by the SDK")
    os.makedirs(os.path.join(HERE, "errors"), exist_ok=True)
    with open(os.path.join(HERE, "errors", "errors.msgpack"), "wb") as fh:
        fh.write(msgpack.packb({"cases": cases}, use_bin_type=True))
    return len(cases)


def _wire_cases(base):
    """(name, wire dict, field) of descriptors around each range of the wire form: ``field`` is the
    field a decoder must name when it refuses the descriptor, None when it must accept it."""
    up, down = np.inf, -np.inf

    def edit(**changes):
        w = {k: (list(v) if isinstance(v, list) else v) for k, v in base.items()}
        w["frames"] = [dict(f) for f in base["frames"]]
        w.update(changes)
        return w

    def frame0(**changes):
        w = edit()
        w["frames"][0].update(changes)
        return w

    t0 = np.asarray(descriptor_from_wire(base).frames[0].T)
    scale = base["scale"]
    nbits = len(descriptor_from_wire(base).frames[0].bits)
    cent = np.asarray(descriptor_from_wire(base).frames[0].centroids).copy()
    cent[0, 1] = np.nextafter(1.0, up)
    far = t0.copy()
    far[0, 3] = np.nextafter(FRAME_ORIGIN_MAX / scale, up) * 1.5
    m = list(base["moments"])
    return [
        ("as_generated", edit(), None),
        ("volume_at_max", edit(volume=VOLUME_RANGE[1]), None),
        ("volume_at_min", edit(volume=VOLUME_RANGE[0]), None),
        ("volume_above_max", edit(volume=float(np.nextafter(VOLUME_RANGE[1], up))), "volume"),
        ("volume_below_min", edit(volume=float(np.nextafter(VOLUME_RANGE[0], down))), "volume"),
        ("volume_nan", edit(volume=float("nan")), "volume"),
        ("volume_bool", edit(volume=True), "volume"),
        ("volume_string", edit(volume="1.0"), "volume"),
        ("scale_zero", edit(scale=0.0), "scale"),
        ("scale_above_max", edit(scale=float(np.nextafter(SCALE_RANGE[1], up))), "scale"),
        ("center_at_coord_max", edit(center=[CENTER_RANGE[1], 0.0, CENTER_RANGE[0]]), None),
        ("center_beyond_coord_max", edit(center=[0.0, float(np.nextafter(CENTER_RANGE[1], up)), 0.0]), "center"),
        ("center_two_numbers", edit(center=[0.0, 0.0]), "center"),
        ("moment_negative", edit(moments=[-1e-300, m[1], m[2]]), "moments"),
        ("moment_at_max", edit(moments=[m[0], m[1], MOMENT_RANGE[1]]), None),
        ("moment_above_max", edit(moments=[m[0], m[1], float(np.nextafter(MOMENT_RANGE[1], up))]), "moments"),
        ("moments_unsorted", edit(moments=[m[2] + 1.0, m[1], m[0]]), "moments"),
        ("protocol_2", edit(protocol=2), "protocol"),
        ("grid_3", edit(grid=3), "grid"),
        ("frames_empty", edit(frames=[]), "frames"),
        ("frame_T_scaled_twice", frame0(T=encode_array(t0 * np.array([[2.0], [2.0], [2.0], [1.0]]))),
         "frames[0].T"),
        ("frame_T_not_similarity", frame0(T=encode_array(t0 * np.array([[1.0], [1.01], [1.0], [1.0]]))),
         "frames[0].T"),
        ("frame_T_origin_far", frame0(T=encode_array(far)), "frames[0].T"),
        ("frame_bits_empty", frame0(bits=encode_array(np.zeros(nbits, dtype=np.uint8))), "frames[0].bits"),
        ("frame_bits_short", frame0(bits=encode_array(np.ones(nbits - 1, dtype=np.uint8))), "frames[0].bits"),
        ("frame_centroid_above_1", frame0(centroids=encode_array(cent)), "frames[0].centroids"),
    ]


def write_wire_errors(base):
    """errors/descriptors.msgpack: descriptors around each range of the wire form, each either
    accepted by the SDK or refused with its error code and a message that begins with the field's
    name and then a space or a colon."""
    cases = []
    for name, wire, field in _wire_cases(base):
        try:
            descriptor_from_wire(wire)
        except (DescriptorError, WireError) as exc:
            if field is None or str(exc)[:len(field) + 1] not in (field + " ", field + ":"):
                raise SystemExit(f"wire vector {name} is refused by the SDK: {exc}") from None
            cases.append({"name": name, "descriptor": msgpack.packb(wire, use_bin_type=True), "code": exc.code,
                          "field": field})
        else:
            if field is not None:
                raise SystemExit(f"wire vector {name} is accepted by the SDK")
            cases.append({"name": name, "descriptor": msgpack.packb(wire, use_bin_type=True), "code": "ok",
                          "field": ""})
    with open(os.path.join(HERE, "errors", "descriptors.msgpack"), "wb") as fh:
        fh.write(msgpack.packb({"cases": cases}, use_bin_type=True))
    return len(cases)


def _signature(desc):
    return (desc.flags["degenerate"], len(desc.frames),
            [None if f.bits is None else f.bits.tobytes() for f in desc.frames])


def check_knife_edge(name, v, f, kind, occ):
    ref = describe(v, f, kind=kind, grid=GRID, occupancy=occ, backend="numpy")  # the reference implementation
    for seed in (1.0, 2.0, 3.0):
        # A function of the coordinates, so that equal vertices stay equal.
        noise = np.sin(v @ np.array([12.9898, 78.233, 37.719]) * 1000.0 * seed)[:, None]
        pert = v * (1.0 + 1e-12 * noise)
        if _signature(describe(pert, f, kind=kind, grid=GRID, occupancy=occ, backend="numpy")) != _signature(ref):
            raise SystemExit(f"vector {name} ({kind}/{occ}) sits on a knife edge: choose another transform")
    return ref


def main():
    vectors = []
    descs = {}
    for name, v, f in shapes():
        solid = prepare_solid(v, f)
        entry = {
            "name": name,
            "vertices": encode_array(v),
            "faces": encode_array(f),
            "volume": solid.mass.volume,
            "center": encode_array(solid.mass.center),
            "inertia": encode_array(solid.mass.inertia),
            "components": surface_topology(solid.faces, len(solid.vertices))[0],
            "genus": surface_topology(solid.faces, len(solid.vertices))[1],
            "descriptors": {},
        }
        for kind, occ in VARIANTS:
            d = check_knife_edge(name, v, f, kind, occ)
            entry["descriptors"][f"{kind}/{occ}"] = descriptor_to_wire(d)
            descs[(name, kind, occ)] = d
        vectors.append(entry)
        with open(os.path.join(HERE, f"{name}.msgpack"), "wb") as fh:
            fh.write(msgpack.packb(entry, use_bin_type=True))
    names = [e["name"] for e in vectors]
    pairs = {}
    for kind, occ in VARIANTS:
        dist = np.zeros((len(names), len(names)))
        frame = np.zeros((len(names), len(names)), dtype=np.int64)
        for i, a in enumerate(names):
            for j, b in enumerate(names):
                dist[i, j], frame[i, j] = distance(descs[(a, kind, occ)], descs[(b, kind, occ)].canonical())
        pairs[f"{kind}/{occ}"] = {"distance": encode_array(dist), "frame": encode_array(frame)}
    with open(os.path.join(HERE, "pairs.msgpack"), "wb") as fh:
        fh.write(msgpack.packb({"names": names, "grid": GRID, "pairs": pairs}, use_bin_type=True))
    n_errors = write_errors()
    n_wire = write_wire_errors(vectors[names.index("cube")]["descriptors"]["improved_voxel/surface"])
    print(f"wrote {len(names)} vectors, pairs.msgpack, {n_errors} rejected meshes and {n_wire} wire cases "
          f"(errors/) to {HERE}", file=sys.stderr)


if __name__ == "__main__":
    main()
