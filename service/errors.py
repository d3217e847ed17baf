"""Domain errors of the service and their HTTP status, in ONE function.

Every error response has the body ``{"error": {"code": str, "message": str}}``
(:func:`error_body`), encoded like any other response (JSON or msgpack, see
:mod:`service.codecs`). :func:`error_status` is the only place that decides a
status code; the exception handlers and the last-resort middleware
(:mod:`service.handlers`) and the batch route's per-query errors all go
through it. It imports error types only (the SDK's, the index's, the
store's, LMDB's), so that any module can import it without a cycle.
"""

from __future__ import annotations

import lmdb
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.index.errors import IndexBuildError, IndexQueryError
from shapedb.errors import (
    DescriptorError,
    InvalidMaterialError,
    MeshError,
    ShapedbError,
    SoundInputError,
    UnknownMaterialError,
    WireError,
)
from store.errors import CorruptDatabaseError, DatabaseError, EntryNotFoundError, PayloadCorruptError


class ServiceError(ShapedbError):
    """Base of the service's own errors."""

    code = "service_error"


class MalformedBody(ServiceError):
    code = "malformed_body"


class UnsupportedMediaType(ServiceError):
    code = "unsupported_media_type"


class BodyTooLarge(ServiceError):
    code = "body_too_large"


class MeshTooLarge(ServiceError):
    code = "mesh_too_large"


class BatchTooLarge(ServiceError):
    code = "batch_too_large"


class InvalidRequest(ServiceError):
    code = "invalid_request"


class GridMismatch(InvalidRequest):
    code = "grid_mismatch"


class VariantUnavailable(InvalidRequest):
    code = "variant_unavailable"


class NotReady(ServiceError):
    code = "not_ready"


class DatabaseUnavailable(ServiceError):
    """The database cannot be read: its data.mdb changed in place under the server (truncated
    or rewritten), or no database could be loaded (the refusal says why). Until an admin load
    of a sound database (docs/api.md, "The files under a running server")."""

    code = "database_unavailable"


class ReadersFull(ServiceError):
    """LMDB's reader table is full with every slot held by a live process (the slots of dead
    ones were cleared first): retry; more slots need more ``SHAPEDB_THREADS`` or workers."""

    code = "readers_full"


class AdminDisabled(ServiceError):
    code = "not_found"


class Unauthorized(ServiceError):
    code = "unauthorized"


class Forbidden(ServiceError):
    code = "forbidden"


class PathForbidden(ServiceError):
    code = "path_forbidden"


class LoadConflict(ServiceError):
    code = "load_in_progress"


class DatabaseRefused(ServiceError):
    """A database offered for loading failed to open or to verify."""

    code = "database_refused"


class NotFound(ServiceError):
    code = "not_found"


class NoMatch(NotFound):
    """Paper mode: no entry in the scanned window."""

    code = "no_match"


def error_status(exc: BaseException) -> tuple[int, str, str]:
    """``(status, code, message)`` of any exception: the one error -> HTTP mapping.

    Order matters: subclasses before their bases. LMDB's own errors (a read the store does not
    translate) are first turned into ours (:func:`_from_lmdb`).
    """
    if isinstance(exc, lmdb.Error):
        exc = _from_lmdb(exc)
    msg = str(exc) or type(exc).__name__
    table: tuple[tuple[type[BaseException] | tuple, int], ...] = (
        (MalformedBody, 400),
        (Unauthorized, 401),
        ((Forbidden, PathForbidden), 403),
        ((AdminDisabled, NotFound, EntryNotFoundError), 404),
        (LoadConflict, 409),
        ((BodyTooLarge, MeshTooLarge, BatchTooLarge), 413),
        (UnsupportedMediaType, 415),
        ((InvalidRequest, DatabaseRefused), 422),
        ((MeshError, DescriptorError, WireError, IndexQueryError), 422),
        ((InvalidMaterialError, UnknownMaterialError, SoundInputError), 422),
        ((NotReady, DatabaseUnavailable, ReadersFull), 503),
        (PayloadCorruptError, 500),
        ((CorruptDatabaseError, IndexBuildError, DatabaseError), 500),
    )
    for types, status in table:
        if isinstance(exc, types):
            return status, getattr(exc, "code", "error"), msg
    if isinstance(exc, (ValidationError, RequestValidationError)):
        return 422, "invalid_request", _validation_message(exc)
    if isinstance(exc, StarletteHTTPException):
        code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
        return exc.status_code, code, str(exc.detail)
    return 500, "internal_error", "internal error (logged)"


def _from_lmdb(exc: lmdb.Error) -> ServiceError | DatabaseError:
    """A full reader table: ReadersFull (503); any other LMDB error at read (a page the map does
    not hold, a corrupt page): DatabaseError (500 ``database_error``)."""
    if isinstance(exc, lmdb.ReadersFullError):
        return ReadersFull(f"LMDB's reader table is full (its slots are held by live processes): {exc}; retry")
    return DatabaseError(f"LMDB: {exc}")


def _validation_message(exc) -> str:
    parts = []
    for e in exc.errors()[:5]:
        loc = ".".join(str(x) for x in e.get("loc", ()) if x not in ("body",)) or "request"
        parts.append(f"{loc}: {e.get('msg')}")
    more = len(exc.errors()) - 5
    return "; ".join(parts) + (f" (+{more} more)" if more > 0 else "")


def error_body(exc: BaseException) -> tuple[int, dict]:
    """``(status, {"error": {"code", "message"}})`` of any exception."""
    status, code, msg = error_status(exc)
    return status, {"error": {"code": code, "message": msg}}
