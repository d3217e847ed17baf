"""Transport-free parts of the HTTP client: request bodies and response parsing.

Shared by :class:`shapedb.client.Client` and :class:`shapedb.client.AsyncClient`
so the two differ only in how bytes travel.
"""

from __future__ import annotations

import json
from typing import Any, NoReturn

import msgpack
import numpy as np
from numpy.typing import ArrayLike

from shapedb.errors import NotFoundError, RequestRejectedError, ServerError, ServiceUnavailableError, WireError
from shapedb.geometry import Descriptor, describe
from shapedb.geometry.mass import MassProperties
from shapedb.results import MatchResult
from shapedb.wire import decode_array, descriptor_to_wire, encode_array

MSGPACK = "application/msgpack"
JSON = "application/json"


def encode_body(obj: Any, wire_format: str) -> tuple[bytes, str]:
    """(bytes, content type) of a request body."""
    if wire_format == "msgpack":
        return msgpack.packb(obj, use_bin_type=True), MSGPACK
    return json.dumps(obj).encode(), JSON


def decode_body(content: bytes, content_type: str) -> Any:
    """A response body as Python objects, by its content type."""
    if content_type.startswith(MSGPACK):
        try:
            return msgpack.unpackb(content, raw=False, strict_map_key=False)
        except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError) as exc:
            raise WireError(f"the response is not valid msgpack: {exc}") from None
    try:
        return json.loads(content)
    except ValueError as exc:
        raise WireError(f"the response is not valid JSON: {exc}") from None


def raise_for_error(status: int, body: Any) -> NoReturn:
    """Raise the typed ServerError of a non-2xx response."""
    err = body.get("error", {}) if isinstance(body, dict) else {}
    code, message = str(err.get("code", "http_error")), str(err.get("message", f"HTTP {status}"))
    cls = NotFoundError if status == 404 else ServiceUnavailableError if status == 503 else \
        RequestRejectedError if 400 <= status < 500 else ServerError
    raise cls(status, code, message)


def query_options(kind: str, occupancy: str, mode: str, include_physics: bool, **extra: Any) -> dict[str, Any]:
    """The query options of a match body; ``extra`` options that are None are left out."""
    opts = {"kind": kind, "occupancy": occupancy, "mode": mode, "include_physics": include_physics}
    opts.update({k: v for k, v in extra.items() if v is not None})
    return opts


def descriptor_query(descriptor: Descriptor, binary: bool, **opts: Any) -> dict[str, Any]:
    """The body of a match by a locally computed descriptor."""
    body = {"descriptor": descriptor_to_wire(descriptor, binary)}
    body.update(query_options(**opts))
    return body


def mesh_query(vertices: ArrayLike, faces: ArrayLike, binary: bool, **opts: Any) -> dict[str, Any]:
    """The body of a match by mesh arrays, vertices (n, 3) float64 and faces (m, 3) int64 (the server describes it)."""
    body = {"mesh": {"vertices": encode_array(np.asarray(vertices, dtype=np.float64), binary),
                     "faces": encode_array(np.asarray(faces, dtype=np.int64), binary)}}
    body.update(query_options(**opts))
    return body


def local_descriptor(vertices: ArrayLike, faces: ArrayLike, kind: str, occupancy: str, grid: int) -> Descriptor:
    """The SDK's descriptor of a mesh, vertices (n, 3) float64 and faces (m, 3) int64 (sent instead of the mesh)."""
    return describe(vertices, faces, kind=kind, grid=grid, occupancy=occupancy)


def _blob(value: Any) -> bytes | None:
    if value is None:
        return None
    if isinstance(value, (bytes, bytearray)):
        return bytes(value)
    import base64

    return base64.b64decode(value)


def parse_batch_item(obj: Any, query_genus: int | None = None) -> MatchResult | ServerError:
    """MatchResult (with the query's genus, when known), or the typed ServerError of a failed batch slot
    (not raised)."""
    if isinstance(obj, dict) and "error" in obj and "entry_id" not in obj:
        try:
            raise_for_error(int(obj.get("status", 422)), obj)
        except ServerError as exc:
            return exc
    return parse_match(obj, query_genus)


def parse_query_mass(obj: Any) -> MassProperties | None:
    """MassProperties from a response's ``query_mass`` object (None when absent)."""
    if obj is None:
        return None
    return MassProperties(float(obj["volume"]), decode_array(obj["center"], "query_mass.center", "<f8", (3,)),
                          decode_array(obj["inertia"], "query_mass.inertia", "<f8", (3, 3)))


def parse_match(obj: Any, query_genus: int | None = None) -> MatchResult:
    """MatchResult from one response object; ``query_genus``: the query's genus, when the client knows it."""
    try:
        return MatchResult(
            entry_id=int(obj["entry_id"]),
            distance=float(obj["distance"]),
            kind=obj["kind"],
            occupancy=obj.get("occupancy", "surface"),
            frame=int(obj.get("frame", 0)),
            T=decode_array(obj["T"], "T", "<f8", (4, 4)),
            T_inv=decode_array(obj["T_inv"], "T_inv", "<f8", (4, 4)),
            scale=float(obj["scale"]),
            database=dict(obj.get("database", {})),
            physics_blob=_blob(obj.get("physics")) if not isinstance(obj.get("physics"), dict) else None,
            physics_ref=obj.get("physics_ref"),
            search=dict(obj.get("search", {})),
            query_mass=parse_query_mass(obj.get("query_mass")),
            query_genus=None if query_genus is None else int(query_genus),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise WireError(f"unexpected match response: {exc!r}") from None
