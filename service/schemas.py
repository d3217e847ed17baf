"""Request and response models of the HTTP API (docs/api.md).

Requests are validated with these models after the body has been decoded
(JSON or msgpack, :mod:`service.codecs`); typed arrays inside them are
decoded by the SDK (:mod:`shapedb.wire`), not here. Responses are built from
the response models and dumped to a plain tree (``bytes`` kept as bytes) that
the codecs encode.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from store.progress import STATES as PROGRESS_STATES

Kind = Literal["moment", "voxel", "improved_voxel"]
Occupancy = Literal["surface", "nodes"]

#: Largest density accepted (kg/m^3); osmium is 22 590.
MAX_DENSITY = 1e6


# ------------------------------------------------------------------ requests

class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class MeshIn(_Strict):
    """A surface mesh: typed arrays ``(n, 3) <f8|<f4`` and ``(m, 3) <i4|<i8|<u4``, or nested lists."""

    vertices: Any
    faces: Any


class MatchOptions(_Strict):
    """Options of a match, from the body (JSON/msgpack) or the query string (mesh files)."""

    kind: Kind | None = None
    occupancy: Occupancy | None = None
    mode: Literal["exact", "paper"] = "exact"
    radius: int | None = Field(None, ge=0, le=32768)
    k: int = Field(1, ge=1)
    include_physics: bool = True
    frame: Literal["normalized", "query"] = "normalized"
    adapt: Literal["affine", "similarity"] = "affine"
    density: float | None = Field(None, gt=0.0, le=MAX_DENSITY, allow_inf_nan=False)
    open_mesh: Literal["hull", "reject"] = "hull"
    #: JSON answers: ``lists`` writes the small arrays (:data:`MATCH_LIST_ARRAYS`) as nested lists.
    arrays: Literal["typed", "lists"] = "typed"


class MatchRequest(MatchOptions):
    """``POST /v1/match`` with a JSON or msgpack body: exactly one of ``mesh`` and ``descriptor``."""

    mesh: MeshIn | None = None
    descriptor: dict | None = None

    @model_validator(mode="after")
    def _one_query(self):
        if (self.mesh is None) == (self.descriptor is None):
            raise ValueError("give exactly one of mesh and descriptor")
        return self


class FileQuery(MatchOptions):
    """Query-string options of a mesh-file body (strings coerced: ``k=3``, ``include_physics=false``)."""

    model_config = ConfigDict(extra="forbid", strict=False)
    format: Literal["obj", "stl", "ply", "off", "glb"] | None = None


class BatchRequest(_Strict):
    """``POST /v1/match/batch``: each query is validated on its own (errors go in its slot)."""

    queries: list[Any]


class LoadRequest(_Strict):
    """``POST /v1/admin/databases/load``: a directory under ``db_root`` (relative to it, or absolute)."""

    path: str = Field(min_length=1, max_length=4096)
    wait: bool = False


# ----------------------------------------------------------------- responses

#: ``physics_ref`` of a response: the route serving the entry's physics blob
#: (``GET /v1/entries/{id}/physics``).
PHYSICS_REF = "/v1/entries/{}/physics"


def physics_ref(entry_id: int) -> str:
    return PHYSICS_REF.format(entry_id)


class TypedArray(BaseModel):
    """``{dtype, shape, data}``: raw bytes in msgpack, base64 text in JSON."""

    dtype: str
    shape: list[int]
    data: bytes


#: A small array of a response: typed, or (JSON with ``arrays=lists``) nested lists of numbers.
Vector = TypedArray | list[float | None]
Matrix = TypedArray | list[list[float | None]]

#: Key paths of the small arrays that ``arrays=lists`` writes as nested
#: lists in a JSON match answer (``physics``: the frame=query map), and in an entry's metadata.
MATCH_LIST_ARRAYS = (("T",), ("T_inv",), ("query_mass", "center"), ("query_mass", "inertia"),
                     ("physics", "mass", "center"), ("physics", "mass", "inertia"),
                     ("physics", "mass", "surface_inertia"), ("physics", "modes", "frequencies_hz"),
                     ("physics", "modes", "eigenvalues"))
ENTRY_LIST_ARRAYS = (("meta", "source", "T"), ("meta", "frequencies_hz"))
#: ... and in each summary of ``GET /v1/entries``.
SUMMARY_LIST_ARRAYS = (("frequencies_hz",),)


class DatabaseRef(BaseModel):
    name: str
    version: str


class SearchInfo(BaseModel):
    mode: str
    buckets_visited: int
    entries_scanned: int
    micros: int


class HitOut(BaseModel):
    entry_id: int
    distance: float
    frame: int
    physics_ref: str


class LinkOut(BaseModel):
    """Barycentric link of every query vertex (input order) to the retrieved tet mesh."""

    tet_index: TypedArray
    weights: TypedArray
    inside: TypedArray


class QueryMassOut(BaseModel):
    """The query's own mass properties: unit density, in the query's frame (docs/api.md)."""

    volume: float
    center: Vector
    inertia: Matrix


class MatchResponse(BaseModel):
    """The match response: its fields, in this order, and those of the nested models are the one
    list of its keys. :func:`service.matching.run` builds its tree in this order, and the compiled
    path (service/fastpath/_fastmatch.c) writes the same keys; tests/service/test_fastmatch.py
    checks both against this model. The first 14 are always sent, then ``physics``
    (``include_physics``) or ``physics_ref`` (otherwise), and ``link`` (a mesh query answered in
    the query's frame)."""

    entry_id: int
    distance: float
    kind: str
    occupancy: str
    frame: int
    T: Matrix
    T_inv: Matrix
    scale: float
    query_mass: QueryMassOut
    flags: dict
    database: DatabaseRef
    search: SearchInfo
    hits: list[HitOut]
    physics_frame: str
    physics: bytes | dict | None = None
    physics_ref: str | None = None
    link: LinkOut | None = None


class ErrorDetail(BaseModel):
    code: str
    message: str


class ErrorResponse(BaseModel):
    error: ErrorDetail


class VariantInfo(BaseModel):
    entries: int
    ram_bytes: int


class BuildProgress(BaseModel):
    """The background build's progress record (store/progress.py; docs/api.md, "Background build")."""
    state: Literal[PROGRESS_STATES]  # the tuple's members
    preset: str | None
    path: str | None
    done: int | None
    failed: int | None
    total: int | None
    started: float | None
    updated: float | None
    error: str | None
    pid: int | None


class FilesState(BaseModel):
    """The served database's files (store.reader.FileCheck; docs/api.md, "The files under a running server")."""
    state: Literal["ok", "deleted", "moved", "replaced", "inaccessible", "truncated", "modified"]
    message: str | None = None


class ReadersInfo(BaseModel):
    """LMDB's reader table of the served database: its size and the dead processes' slots cleared."""
    slots: int
    stale_cleared: int


class IndexSource(BaseModel):
    """Where the indexes were read from: the stored columns, or the records (and why not the columns)."""
    source: str
    why: str | None = None


class InfoResponse(BaseModel):
    database: DatabaseRef
    path: str
    entries: int
    grid: int
    variants: dict[str, VariantInfo]
    descriptor_ram_bytes: int
    payload_disk_bytes: int
    load_seconds: float
    index_source: IndexSource
    loaded_at: float
    swaps: int
    pid: int
    manifest: dict
    limits: dict
    files: FilesState
    readers: ReadersInfo
    build: BuildProgress | None = None


class EntrySummary(BaseModel):
    """One entry of ``GET /v1/entries``: fields of its meta record (docs/database.md, "Meta record")."""
    entry_id: int
    name: str | None
    family: str | None
    params: dict[str, Any]
    counts: dict[str, int]
    frequencies_hz: Vector | None


class EntryListResponse(BaseModel):
    """``GET /v1/entries``: a page of the entries (id order), of one family or of all; ``total``
    counts the entries of the filter."""
    database: DatabaseRef
    family: str | None
    total: int
    offset: int
    limit: int
    entries: list[EntrySummary]
