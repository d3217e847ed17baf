"""One task -> one database entry (docs/database.md), as a pure function.

:func:`run_task` takes a picklable :class:`~builder.shapes.Task` and
:class:`BuildOptions` and returns a picklable :class:`TaskResult` holding
either the three msgpack records (meta, descriptors, payload) or a failure
record, plus per-stage timings. It runs unchanged in a process pool or on a
Dask worker.

Stages (names used in timings and failure records)::

    load          a user mesh file could not be read
    prepare       shapedb.geometry.prepare_solid, open meshes rejected
    normalize     canonical T = normalization_of(solid).transform(0); the normalized surface
    tetrahedralize  fTetWild on the normalized surface
    mass_check    tet mass properties vs surface integrals (builder.masscheck)
    describe      the five descriptor variants of the normalized surface, canonical frame
    modal         free-free modal analysis (builder.modal)
    collision     convex pieces + primitives (sectors for ring families, else hull/CoACD)
    sound         the surface vertices' barycentric link to the tets and the modes' radiation moments
    encode        msgpack records (payload_record, meta_record; packed by store.layout.pack)
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from builder.collision import CollisionShape, collision_shape
from builder.errors import BuilderError
from builder.masscheck import check_mass, envelope_bounds
from builder.materials import STEEL, Material
from builder.modal import ModalResult, modal_analysis
from builder.sectors import sector_collision_shape
from builder.tetra import tetrahedralize, thin_edge_length_fac
from shapedb.errors import ShapedbError
from shapedb.geometry import (
    MassProperties,
    Solid,
    describe_solid,
    normalization_of,
    prepare_solid,
    tet_mass_properties,
)
from shapedb.link import SurfaceLink, link_points
from shapedb.payload import PAYLOAD_FORMAT, sound_dict
from shapedb.radiation import RadiationMoments, radiation_moments, surface_mode_shapes
from shapedb.wire import encode_array
from store.layout import pack, payload_checksums

VARIANTS = ("moment/surface", "voxel/surface", "improved_voxel/surface", "voxel/nodes", "improved_voxel/nodes")
STAGES = ("load", "prepare", "normalize", "tetrahedralize", "mass_check", "describe", "modal", "collision", "sound",
          "encode")

#: Families whose collision shape comes from angular sectors: family -> name of the y-scale parameter.
SECTOR_FAMILIES = {"torus": "b", "tube": None}

#: Errors that make one shape fail without stopping the build. ValueError is included because
#: the stage functions raise it for data they cannot handle (e.g. too few DOFs for the modes).
STAGE_ERRORS = (BuilderError, ShapedbError, ValueError)


@dataclass(frozen=True)
class BuildOptions:
    """Everything besides the task list that determines the content of a database.

    edge_length_fac, epsilon : fTetWild target edge and envelope, relative to the bbox diagonal
    thickness_fac : the target edge of slender solids is at most this times their width
        (builder.tetra.thin_edge_length_fac)
    n_modes : elastic modes per entry
    element_order : 2 (quadratic tetrahedra, converged on these meshes) or 1 (linear; locks in bending)
    material : Material of the modal analysis
    grid : descriptor grid
    max_pieces : CoACD's piece limit (user meshes that are not convex)
    sectors : angular sectors of the torus and tube families
    """

    edge_length_fac: float = 0.1
    thickness_fac: float = 0.7
    epsilon: float = 5e-3
    n_modes: int = 16
    element_order: int = 2
    material: Material = STEEL
    grid: int = 10
    max_pieces: int = 16
    sectors: int = 16

    def to_dict(self):
        """Plain dict (msgpack/JSON friendly)."""
        return asdict(self)


@dataclass
class TaskResult:
    """What a worker sends back to the writer.

    id, family, name : of the task
    ok : bool
    records : (meta, descriptors, payload) msgpack bytes, when ok
    failure : msgpack bytes of the failure record, when not ok
    stage, reason : of the failure ("" when ok)
    timings : dict stage -> seconds
    """

    id: int
    family: str
    name: str
    ok: bool
    records: tuple | None = None
    failure: bytes | None = None
    stage: str = ""
    reason: str = ""
    timings: dict = field(default_factory=dict)


def apply_transform(T, points):
    """Points (n, 3) float64 mapped by the (4, 4) float64 transform T."""
    return points @ T[:3, :3].T + T[:3, 3]


def _mass_dict(tet_mass, surface_mass, source_T, source_volume):
    return {
        "volume": float(tet_mass.volume),
        "center": encode_array(np.asarray(tet_mass.center, dtype=np.float64)),
        "inertia": encode_array(np.asarray(tet_mass.inertia, dtype=np.float64)),
        "surface_volume": float(surface_mass.volume),
        "surface_inertia": encode_array(np.asarray(surface_mass.inertia, dtype=np.float64)),
        "source_T": encode_array(np.asarray(source_T, dtype=np.float64)),
        "source_volume": float(source_volume),
    }


def descriptor_record(solid, grid):
    """The descriptor record of docs/database.md: every variant, canonical frame only.

    The canonical frame of an entry is its normalized frame itself: the
    normalization of the normalized solid (its scale ~1, centre ~0, moments,
    degeneracy) is used with the identity rotation, so every variant's ``T``
    is the identity up to rounding and the descriptors are those of the
    payload's surface as stored. (Re-normalizing instead is not idempotent for
    shapes with equal principal moments: the in-plane axes would turn, and
    the payload would no longer be in the descriptor's frame.)

    Parameters
    ----------
    solid : Solid, the normalized surface
    grid : int

    Returns
    -------
    dict variant -> dict of typed arrays, and ``genus`` (int, the surface's
    genus, docs/descriptors.md section 4) in each
    """
    norm = replace(normalization_of(solid), rotations=np.eye(3)[None])
    out = {}
    for variant in VARIANTS:
        kind, _, occupancy = variant.partition("/")
        desc = describe_solid(solid, kind, grid, occupancy, norm=norm)
        frame = desc.frames[0]
        rec = {"T": encode_array(np.asarray(frame.T, dtype=np.float64))}
        if desc.genus is not None:
            rec["genus"] = int(desc.genus)
        if kind == "moment":
            rec["moments"] = encode_array(np.asarray(norm.moments, dtype=np.float64))
        else:
            rec["bits"] = encode_array(np.asarray(frame.bits, dtype=np.uint8))
        if kind == "improved_voxel":
            rec["centroids"] = encode_array(np.asarray(frame.centroids, dtype=np.float64))
        out[variant] = rec
    return out


def _primitive_dict(prim):
    return {k: (encode_array(np.asarray(v, dtype=np.float64)) if isinstance(v, np.ndarray) else
                (float(v) if isinstance(v, (float, np.floating)) else v)) for k, v in prim.items()}


def collision_dict(shape):
    """The payload's ``collision`` map of a CollisionShape."""
    return {
        "method": shape.method,
        "pieces": [{"vertices": encode_array(np.asarray(v, dtype=np.float64)),
                    "faces": encode_array(np.asarray(f, dtype=np.int32))} for v, f in shape.pieces],
        "primitives": [_primitive_dict(p) for p in shape.primitives],
    }


def _collision(task, normalized, source_T, options):
    y_param = SECTOR_FAMILIES.get(task.family, False)
    if y_param is not False:
        y_scale = 1.0 if y_param is None else float(task.params[y_param])
        return sector_collision_shape(task.vertices, source_T, y_scale, options.sectors)
    return collision_shape(normalized.vertices, normalized.faces, max_pieces=options.max_pieces)


def failure_record(task, stage, reason, timings):
    """The ``failures`` record (msgpack bytes) of docs/database.md."""
    return pack({"task": task.id, "family": task.family, "params": dict(task.params), "name": task.name,
                 "source": task.source, "stage": stage, "reason": reason, "timings": dict(timings)})


@dataclass
class EntryParts:
    """What the stages of one task produce: the inputs of its records.

    solid : the prepared source mesh
    source_T : (4, 4) float64, the source frame -> the normalized (canonical) frame
    normalized : the normalized surface
    tet_vertices : (p, 3) float64, tets : (m, 4) int, the tetrahedra of ``normalized``
    tet_mass : mass properties of the tetrahedra
    descriptors : :func:`descriptor_record` of ``normalized``
    modes : the modal analysis, with sensitivities
    collision : the collision shape
    sound : (SurfaceLink, RadiationMoments) of :func:`sound_parts`, or None (computed when encoding)
    """

    solid: Solid
    source_T: np.ndarray
    normalized: Solid
    tet_vertices: np.ndarray
    tets: np.ndarray
    tet_mass: MassProperties
    descriptors: dict
    modes: ModalResult
    collision: CollisionShape
    sound: tuple[SurfaceLink, RadiationMoments] | None = None


def sound_parts(parts):
    """The payload's radiation data: the surface link and the modes' radiation moments.

    The link of every normalized surface vertex to the tets (:func:`shapedb.link.link_points`) is
    rounded to the payload's dtypes (weights float32), and the moments
    (:func:`shapedb.radiation.radiation_moments`, about the tets' centre of mass) are computed from
    that rounded link and the float32 mode shapes as stored, so a reader recomputing them from the
    payload gets the stored values.

    Returns
    -------
    (SurfaceLink with tets (n,) int64 and weights (n, 4) float64, RadiationMoments of the k modes)
    """
    surface = parts.normalized.vertices.astype(np.float64)
    index, weights, _ = link_points(surface, parts.tet_vertices, parts.tets)
    link = SurfaceLink(index.astype(np.int64), weights.astype(np.float32).astype(np.float64))
    shapes = parts.modes.modes.astype(np.float32).astype(np.float64)
    at_surface = surface_mode_shapes(surface, parts.tet_vertices, parts.tets, shapes, link)
    center = np.asarray(parts.tet_mass.center, dtype=np.float64)
    return link, radiation_moments(surface, parts.normalized.faces, at_surface, center)


def payload_record(entry_id, parts, material):
    """The ``payloads`` record (dict, before packing) of docs/database.md.

    Parameters
    ----------
    entry_id : int
    parts : EntryParts
    material : Material of the modal analysis
    """
    normalized, modes = parts.normalized, parts.modes
    link, moments = parts.sound if parts.sound is not None else sound_parts(parts)
    return {
        "format": PAYLOAD_FORMAT, "id": entry_id,
        "surface": {"vertices": encode_array(normalized.vertices.astype(np.float64)),
                    "faces": encode_array(normalized.faces.astype(np.int32))},
        "tets": {"vertices": encode_array(parts.tet_vertices.astype(np.float64)),
                 "tets": encode_array(parts.tets.astype(np.int32))},
        "mass": _mass_dict(parts.tet_mass, normalized.mass, parts.source_T, parts.solid.mass.volume),
        "modes": {"material": asdict(material),
                  "eigenvalues": encode_array(modes.eigenvalues.astype(np.float64)),
                  "frequencies_hz": encode_array(modes.frequencies_hz.astype(np.float64)),
                  "shapes": encode_array(modes.modes.astype(np.float32)),
                  "rigid_removed": int(modes.n_rigid_removed),
                  "element_order": int(modes.order),
                  "sensitivities": encode_array(modes.sensitivities.astype(np.float64)),
                  "sound": sound_dict(link, moments)},
        "collision": collision_dict(parts.collision),
    }


def meta_record(task, parts, payload):
    """The ``meta`` record (dict, before packing, without ``timings``) of docs/database.md.

    Parameters
    ----------
    task : builder.shapes.Task
    parts : EntryParts
    payload : bytes, the packed payload record (its size, CRC32 and SHA-256 are recorded)
    """
    normalized = parts.normalized
    return {
        "id": task.id, "family": task.family, "params": {k: float(v) for k, v in task.params.items()},
        "name": task.name, "source": {"volume": float(parts.solid.mass.volume), "T": encode_array(parts.source_T),
                                      "file": task.source},
        "counts": {"surface_vertices": int(len(normalized.vertices)), "surface_faces": int(len(normalized.faces)),
                   "tet_vertices": int(len(parts.tet_vertices)), "tets": int(len(parts.tets)),
                   "pieces": int(len(parts.collision.pieces))},
        "frequencies_hz": encode_array(parts.modes.frequencies_hz.astype(np.float64)),
        "payload_bytes": len(payload), **payload_checksums(payload),
    }


class StageTimer:
    """Seconds per stage of one task, and the stage running now (named in a failure record).

    clock : callable() -> float seconds
    """

    def __init__(self, clock):
        self.clock = clock
        self.stage = "load"
        self.timings = {}

    @contextmanager
    def timed(self, stage):
        """Run a block as ``stage``; its seconds are recorded only when it finishes without raising."""
        self.stage = stage
        t = self.clock()
        yield
        self.timings[stage] = self.clock() - t


def _run_stages(task, options, timer):
    """The stages ``prepare`` .. ``collision`` of one task: EntryParts. A failing stage raises."""
    with timer.timed("prepare"):
        solid = prepare_solid(task.vertices, task.faces, open_mesh="reject")
    with timer.timed("normalize"):
        source_T = normalization_of(solid).transform(0)
        normalized = prepare_solid(apply_transform(source_T, solid.vertices), solid.faces, open_mesh="reject")
    with timer.timed("tetrahedralize"):
        edge = thin_edge_length_fac(normalized.vertices, options.edge_length_fac, options.thickness_fac)
        tet_v, tets = tetrahedralize(normalized.vertices, normalized.faces, edge_length_fac=edge,
                                     epsilon=options.epsilon)
    with timer.timed("mass_check"):
        tet_mass = tet_mass_properties(tet_v, tets)
        check_mass(tet_mass, normalized.mass,
                   envelope_bounds(normalized.vertices, normalized.faces, normalized.mass, options.epsilon))
    with timer.timed("describe"):
        descriptors = descriptor_record(normalized, options.grid)
    with timer.timed("modal"):
        modes = modal_analysis(tet_v, tets, options.material, options.n_modes, order=options.element_order,
                               stretch=True)
    with timer.timed("collision"):
        shape = _collision(task, normalized, source_T, options)
    parts = EntryParts(solid, source_T, normalized, tet_v, tets, tet_mass, descriptors, modes, shape)
    with timer.timed("sound"):
        parts.sound = sound_parts(parts)
    return parts


def run_task(task, options=BuildOptions(), clock=None):
    """Build one entry.

    Parameters
    ----------
    task : builder.shapes.Task
    options : BuildOptions
    clock : callable() -> float seconds, default ``time.perf_counter`` (wall);
        ``time.process_time`` gives CPU seconds per stage (benchmarks)

    Returns
    -------
    TaskResult; a failing stage gives ``ok=False`` with its stage and reason.
    """
    timer = StageTimer(clock or time.perf_counter)

    def fail(reason):
        return TaskResult(task.id, task.family, task.name, False,
                          failure=failure_record(task, timer.stage, reason, timer.timings),
                          stage=timer.stage, reason=reason, timings=timer.timings)

    if task.load_error:
        return fail(task.load_error)
    try:
        parts = _run_stages(task, options, timer)
    except STAGE_ERRORS as exc:
        return fail(f"{type(exc).__name__}: {exc}")

    with timer.timed("encode"):
        payload = pack(payload_record(task.id, parts, options.material))
        meta = meta_record(task, parts, payload)
    records = (pack(dict(meta, timings=dict(timer.timings))), pack(parts.descriptors), payload)
    return TaskResult(task.id, task.family, task.name, True, records=records, timings=timer.timings)
