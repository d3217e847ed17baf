"""Request and response bodies: JSON or msgpack, by Content-Type and Accept.

One response tree serves both encodings: typed arrays are built with raw
``bytes`` in ``data`` (the SDK's ``encode_array(..., binary=True)``) and raw
blobs are ``bytes``; msgpack writes them as ``bin``, JSON as base64 text,
which is exactly the SDK's JSON typed-array form (``binary=False``). With
``arrays=lists`` a JSON answer carries its small arrays as nested lists
instead (:func:`arrays_as_lists`).

Bodies are read with the size limit enforced while reading: the read stops
with a 413 as soon as the limit is passed, whatever Content-Length claims.
"""

from __future__ import annotations

import base64
import json
import math
from typing import NamedTuple

import msgpack
import numpy as np
from fastapi import Request
from fastapi.responses import Response
from starlette.requests import ClientDisconnect

from service.errors import BodyTooLarge, MalformedBody, UnsupportedMediaType
from shapedb.wire import decode_array

JSON = "application/json"
MSGPACK = "application/msgpack"
MSGPACK_TYPES = ("application/msgpack", "application/x-msgpack", "application/vnd.msgpack")
#: Mesh file bodies of POST /v1/match: media type -> SDK file type.
MESH_FILE_TYPES = {
    "model/obj": "obj",
    "text/plain+obj": "obj",
    "model/stl": "stl",
    "application/sla": "stl",
    "model/x-ply": "ply",
    "application/ply": "ply",
    "model/gltf-binary": "glb",
    "model/off": "off",
}
#: ``application/octet-stream`` bodies need ``?format=`` (one of these).
OCTET_FORMATS = ("obj", "stl", "ply", "off", "glb")


def media_type(header: str | None) -> str:
    """The bare media type of a Content-Type header, lower case ('' if absent)."""
    return (header or "").split(";", 1)[0].strip().lower()


def is_msgpack(mt: str) -> bool:
    return mt in MSGPACK_TYPES


def wants_msgpack(request: Request) -> bool:
    """Response encoding: msgpack when Accept asks for it, or, with no usable
    Accept, when the request body was msgpack."""
    return accepts_msgpack(request.headers.get("accept", ""), media_type(request.headers.get("content-type")))


def accepts_msgpack(accept: str, body_type: str) -> bool:
    """:func:`wants_msgpack` from the Accept header and the body's bare media type."""
    if accept == MSGPACK:  # what the SDKs send: the loop below gives the same
        return True
    for part in accept.split(","):
        mt = media_type(part)
        if is_msgpack(mt):
            return True
        if mt in (JSON, "application/*+json"):
            return False
    return is_msgpack(body_type)


class Head(NamedTuple):
    """What the body routes read of a request's headers, in one pass (:func:`request_head`)."""

    media_type: str  #: bare Content-Type, lower case ('' if absent)
    accept: str  #: the Accept header ('' if absent)
    content_length: str | None  #: the Content-Length header as sent, or None

    @property
    def wants_msgpack(self) -> bool:
        return accepts_msgpack(self.accept, self.media_type)


def request_head(scope) -> Head:
    """Content-Type, Accept and Content-Length of an ASGI HTTP scope (the first of each,
    as ``request.headers.get`` reads them), without building a Headers object."""
    ctype = accept = length = None
    for key, value in scope["headers"]:
        if key == b"content-type":
            if ctype is None:
                ctype = value
        elif key == b"accept":
            if accept is None:
                accept = value
        elif key == b"content-length":
            if length is None:
                length = value
    return Head(media_type(ctype.decode("latin-1")) if ctype is not None else "",
                accept.decode("latin-1") if accept is not None else "",
                length.decode("latin-1") if length is not None else None)


async def read_body(request: Request, limit: int) -> bytes:
    """The request body, at most ``limit`` bytes (413 beyond, without reading the rest)."""
    return await receive_body(request.receive, limit, request.headers.get("content-length"))


async def receive_body(receive, limit: int, declared: str | None) -> bytes:
    """The body from the ASGI ``receive``, at most ``limit`` bytes (413 beyond, without
    reading the rest); ``declared``: the Content-Length header, or None."""
    if declared is not None:
        try:
            n = int(declared)
        except ValueError:
            raise MalformedBody("Content-Length is not an integer") from None
        if n > limit:
            raise BodyTooLarge(f"body of {n} bytes is over the limit of {limit}")
    # The ASGI messages themselves, as Request.stream() reads them, without its
    # async generator (a per-request cost of the same order as a search).
    chunks, size = [], 0
    while True:
        message = await receive()
        if message["type"] != "http.request":  # http.disconnect: the client has gone
            raise ClientDisconnect()
        chunk = message.get("body", b"")
        size += len(chunk)
        if size > limit:
            raise BodyTooLarge(f"body is over the limit of {limit} bytes")
        chunks.append(chunk)
        if not message.get("more_body", False):
            return chunks[0] if len(chunks) == 1 else b"".join(chunks)


def bin_header(n: int) -> bytes:
    """The msgpack header of a bin value of ``n`` bytes (bin 8, 16 or 32, as msgpack packs it)."""
    if n < 0:
        raise ValueError(f"a bin value has a length >= 0, got {n}")
    if n < 1 << 8:
        return bytes((0xC4, n))
    if n < 1 << 16:
        return b"\xc5" + n.to_bytes(2, "big")
    if n < 1 << 32:
        return b"\xc6" + n.to_bytes(4, "big")
    raise ValueError(f"a msgpack bin value holds at most 2**32 - 1 bytes, got {n}")


def _no_constants(name):
    raise ValueError(f"{name} is not a number in JSON")


def decode_body(raw: bytes, mt: str):
    """The object of a JSON or msgpack body (400 when malformed, 415 for other types)."""
    if not raw:
        raise MalformedBody("the request body is empty")
    if mt in ("", JSON) or mt.endswith("+json"):
        try:
            return json.loads(raw, parse_constant=_no_constants)
        except (ValueError, RecursionError) as exc:  # JSONDecodeError, UnicodeDecodeError are ValueErrors
            raise MalformedBody(f"malformed JSON: {exc}"[:300]) from None
    if is_msgpack(mt):
        try:
            return msgpack.unpackb(raw, raw=False, strict_map_key=True, use_list=True)
        except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError,
                RecursionError) as exc:
            raise MalformedBody(f"malformed msgpack: {exc}"[:300]) from None
    raise UnsupportedMediaType(f"unsupported Content-Type {mt!r}: use {JSON} or {MSGPACK}")


def _json_default(o):
    if isinstance(o, (bytes, bytearray, memoryview)):
        return base64.b64encode(bytes(o)).decode("ascii")
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    raise TypeError(f"cannot encode {type(o).__name__} in JSON")


def _msgpack_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, memoryview):
        return bytes(o)
    raise TypeError(f"cannot encode {type(o).__name__} in msgpack")


def _finite_floats(tree):
    """Replace non-finite floats by None (JSON has no NaN; keep both encodings equal)."""
    if isinstance(tree, float):
        return tree if math.isfinite(tree) else None
    if isinstance(tree, dict):
        return {k: _finite_floats(v) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return [_finite_floats(v) for v in tree]
    return tree


def dumps(tree, binary: bool) -> bytes:
    """Encode a response tree as msgpack (``binary``) or JSON."""
    if binary:
        return msgpack.packb(tree, use_bin_type=True, default=_msgpack_default)
    try:
        return json.dumps(tree, default=_json_default, allow_nan=False, separators=(",", ":")).encode()
    except ValueError:
        return json.dumps(_finite_floats(tree), default=_json_default, allow_nan=False,
                          separators=(",", ":")).encode()


def arrays_as_lists(tree, paths):
    """The response tree with the typed arrays at key ``paths`` (tuples of keys) as nested lists.

    JSON's plain form of the small arrays (``arrays=lists``, docs/api.md
    "Arrays"): the dicts on those paths are copied, the rest is shared; a path
    absent from the tree is skipped.
    """
    for path in paths:
        tree = _at_path(tree, path)
    return tree


def _at_path(node, path):
    if not path:
        return decode_array(node, "response array").tolist() if isinstance(node, dict) else node
    if not isinstance(node, dict) or path[0] not in node:
        return node
    out = dict(node)
    out[path[0]] = _at_path(node[path[0]], path[1:])
    return out


def encode_response(request: Request, tree, status: int = 200, headers: dict | None = None) -> Response:
    binary = wants_msgpack(request)
    return Response(dumps(tree, binary), status_code=status, headers=headers,
                    media_type=MSGPACK if binary else JSON)
