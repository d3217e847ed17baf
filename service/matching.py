"""A query -> its descriptor (SDK) -> search (index) -> the match result.

Everything geometric is the SDK's: :func:`shapedb.geometry.describe` for mesh
queries, :func:`shapedb.wire.descriptor_from_wire` for precomputed ones,
:meth:`shapedb.payload.Physics.in_query_frame` for ``frame=query`` and
:func:`shapedb.link.link_points` for the barycentric link (paper eq. 7).

Responses are built as plain trees in the shape
of :class:`service.schemas.MatchResponse` (``model_dump(exclude_none=True)``),
without the model round trip.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from service.codecs import arrays_as_lists
from service.errors import GridMismatch, InvalidRequest, MeshTooLarge, NoMatch, VariantUnavailable
from service.indexes import VariantIndex
from service.schemas import MATCH_LIST_ARRAYS, MatchOptions, MatchRequest, physics_ref
from service.settings import Settings
from service.state import LoadedDatabase
from shapedb.errors import MeshShapeError, WireError
from shapedb.geometry import describe, invert_transform, query_mass
from shapedb.link import link_points
from shapedb.payload import Physics, decode_physics, encode_physics
from shapedb.wire import decode_array, descriptor_from_wire, encode_array
from store.errors import PayloadCorruptError

VERTEX_DTYPES = ("<f8", "<f4")
FACE_DTYPES = ("<i4", "<i8", "<u4")


@dataclass
class Query:
    """A validated query: options, its descriptor, and the mesh vertices for the link."""

    options: MatchOptions
    descriptor: object  # shapedb.geometry.Descriptor
    vertices: np.ndarray | None = None
    #: The descriptor's frames were validated by the SDK's wire decoding (the
    #: index may skip its own value scans).
    validated: bool = False


def _mesh_array(obj, name: str, codes: tuple, kinds: str, limit: int, max_bytes: int) -> np.ndarray:
    """A mesh array from a typed array or nested lists, with the size limit checked first."""
    if isinstance(obj, dict):
        shape = obj.get("shape")
        if isinstance(shape, list) and shape and isinstance(shape[0], int) and shape[0] > limit:
            raise MeshTooLarge(f"{name} has {shape[0]} rows, over the limit of {limit}")
        arr = decode_array(obj, name, shape=(None, 3), max_bytes=max_bytes)
        if obj["dtype"] not in codes:
            raise WireError(f"{name}: dtype must be one of {codes}, got {obj['dtype']}")
        return arr
    if isinstance(obj, list):
        if len(obj) > limit:
            raise MeshTooLarge(f"{name} has {len(obj)} rows, over the limit of {limit}")
        try:
            arr = np.asarray(obj)
        except (ValueError, TypeError, OverflowError):
            raise MeshShapeError(f"{name} must be an (n, 3) array of numbers") from None
        if arr.dtype.kind not in kinds or arr.ndim != 2 or arr.shape[1] != 3:
            raise MeshShapeError(f"{name} must be an (n, 3) array of numbers, got shape {arr.shape} "
                                 f"of {arr.dtype}")
        return arr
    raise MeshShapeError(f"{name} must be a typed array {{dtype, shape, data}} or a list of triples")


def check_mesh(vertices: np.ndarray, faces: np.ndarray, settings: Settings) -> None:
    if len(vertices) > settings.max_vertices:
        raise MeshTooLarge(f"the mesh has {len(vertices)} vertices, over the limit of {settings.max_vertices}")
    if len(faces) > settings.max_faces:
        raise MeshTooLarge(f"the mesh has {len(faces)} faces, over the limit of {settings.max_faces}")


def mesh_query(vertices, faces, options: MatchOptions, db: LoadedDatabase, settings: Settings) -> Query:
    """Validate a mesh query and compute its descriptor on the database's grid."""
    check_mesh(vertices, faces, settings)
    kind = options.kind or settings.default_kind
    occ = options.occupancy or settings.default_occupancy
    desc = describe(vertices, faces, kind=kind, grid=db.grid, occupancy=occ, open_mesh=options.open_mesh)
    return Query(options, desc, np.asarray(vertices, dtype=np.float64))


def stored_physics(blob: bytes, entry_id: int) -> Physics:
    """The decoded payload ``blob`` of ``entry_id`` (checked against its checksum by the read).

    Raises
    ------
    PayloadCorruptError (500 ``data_corrupt``) when it does not decode: the service's own data.
    """
    try:
        return decode_physics(blob)
    except WireError as exc:
        raise PayloadCorruptError(entry_id, f"payload {entry_id} cannot be decoded: {exc}") from None


def parse_request(obj, db: LoadedDatabase, settings: Settings) -> Query:
    """A validated :class:`Query` from a decoded JSON/msgpack body."""
    req = MatchRequest.model_validate(obj)
    if req.mesh is not None:
        v = _mesh_array(req.mesh.vertices, "mesh.vertices", VERTEX_DTYPES, "iuf", settings.max_vertices,
                        settings.max_body_bytes)
        f = _mesh_array(req.mesh.faces, "mesh.faces", FACE_DTYPES, "iu", settings.max_faces,
                        settings.max_body_bytes)
        return mesh_query(v, f, req, db, settings)
    desc = descriptor_from_wire(req.descriptor)
    if desc.grid != db.grid:
        raise GridMismatch(f"the descriptor's grid is {desc.grid}, the database's is {db.grid}")
    if req.kind is not None and req.kind != desc.kind:
        raise InvalidRequest(f"kind {req.kind} differs from the descriptor's kind {desc.kind}")
    if req.occupancy is not None and req.occupancy != desc.occupancy:
        raise InvalidRequest(f"occupancy {req.occupancy} differs from the descriptor's {desc.occupancy}")
    return Query(req, desc, None, validated=True)




def variant_of(db: LoadedDatabase, kind: str, occupancy: str) -> VariantIndex:
    v = db.variant(kind, occupancy)
    if v is None:
        raise VariantUnavailable(f"the database has no {kind}/{occupancy} index; it has {sorted(db.indexes)}")
    return v


def search(db: LoadedDatabase, q: Query, settings: Settings):
    """Run the index search. Returns (VariantIndex, SearchResult, mode, micros)."""
    o, d = q.options, q.descriptor
    if o.k > settings.max_k:
        raise InvalidRequest(f"k must be at most {settings.max_k}")
    vi = variant_of(db, d.kind, d.occupancy)
    t0 = time.perf_counter()
    if vi.kind == "moment":
        moments = np.asarray(d.moments, dtype=np.float64)[None, :]
        res, mode = vi.index.search(moments, k=o.k, genus=d.genus), "exact"
    else:
        improved = vi.kind == "improved_voxel"
        frames = [(f.bits, f.centroids if improved else None) for f in d.frames]
        radius = settings.search_radius if o.radius is None else o.radius
        res = vi.index.search(frames, k=o.k, mode=o.mode, radius=radius, validated=q.validated, genus=d.genus)
        mode = o.mode
    micros = int((time.perf_counter() - t0) * 1e6)
    return vi, res, mode, micros


def _arr(x, dtype=None) -> dict:
    """A typed array ``{dtype, shape, data}`` with raw bytes (:class:`service.schemas.TypedArray`)."""
    return encode_array(np.asarray(x, dtype=dtype), binary=True)


def query_mass_tree(d) -> dict:
    """``query_mass`` of a response: the query's own volume, centre and inertia (unit density, its frame)."""
    m = query_mass(d)
    return {"volume": float(m.volume), "center": _arr(m.center, np.float64), "inertia": _arr(m.inertia, np.float64)}


def answer(db: LoadedDatabase, q: Query, settings: Settings, observe, binary: bool) -> dict:
    """The response tree of one validated query, in the encoding's form: :func:`run`'s, with
    the small arrays as nested lists for a JSON answer to a query with ``arrays=lists``."""
    tree = run(db, q, settings, observe)
    return tree if binary or q.options.arrays != "lists" else arrays_as_lists(tree, MATCH_LIST_ARRAYS)


def run(db: LoadedDatabase, q: Query, settings: Settings, observe=None) -> dict:
    """The response tree of one validated query (see docs/api.md, POST /v1/match).

    Exactly ``MatchResponse(...).model_dump(exclude_none=True)``: the same
    keys, in field order, and the same value types, built directly
    (:class:`service.schemas.MatchResponse` is the list of the keys; the
    compiled path writes the same, tests/service/test_fastmatch.py).
    """
    o, d = q.options, q.descriptor
    vi, res, mode, micros = search(db, q, settings)
    if observe is not None:
        observe(vi.variant, mode, micros)
    row_ids = vi.row_ids
    hits = []
    for h in res:
        eid = int(row_ids[h.entry_id])
        hits.append({"entry_id": eid, "distance": float(h.distance), "frame": int(h.frame_index),
                     "physics_ref": physics_ref(eid)})
    if not hits:  # paper mode with an empty window
        raise NoMatch("no entry within the search window; widen radius or use mode=exact")
    best = hits[0]
    entry_id, frame = best["entry_id"], best["frame"]
    T = np.asarray(d.frames[frame].T, dtype=np.float64)
    st = res.stats
    out = {
        "entry_id": entry_id, "distance": best["distance"], "kind": vi.kind, "occupancy": d.occupancy,
        "frame": frame, "T": _arr(T), "T_inv": _arr(invert_transform(T)), "scale": float(d.scale),
        "query_mass": query_mass_tree(d), "flags": dict(d.flags), "database": db.ref,
        "search": {"mode": mode, "buckets_visited": st.buckets_visited, "entries_scanned": st.entries_scanned,
                   "micros": micros},
        "hits": hits, "physics_frame": o.frame,
    }
    physics = link = None
    want_link = q.vertices is not None and o.frame == "query"
    if o.include_physics or want_link:
        blob = db.payload_bytes(entry_id)
        if o.frame == "normalized":
            physics = blob if o.include_physics else None
        else:
            ph = stored_physics(blob, entry_id).in_query_frame(T, density=o.density, moments=d.moments,
                                                               adapt=o.adapt, kind=vi.kind,
                                                               distance=best["distance"], genus=d.genus,
                                                               db_genus=vi.genus_of(res[0].entry_id))
            if o.include_physics:
                physics = encode_physics(ph.with_radiation_moments(), binary=True)
            if want_link:
                idx, w, inside = link_points(q.vertices, ph.tet_vertices, ph.tets)
                link = {"tet_index": _arr(idx, np.int64), "weights": _arr(w, np.float64),
                        "inside": _arr(inside.astype(np.uint8))}
    if physics is not None:
        out["physics"] = physics
    if not o.include_physics:
        out["physics_ref"] = physics_ref(entry_id)
    if link is not None:
        out["link"] = link
    return out
