"""Domain errors of the service and their HTTP status, in ONE function.

Every error response has the body ``{"error": {"code": str, "message": str}}``
(:func:`error_body`), encoded like any other response (JSON or msgpack, see
:mod:`service.codecs`). :func:`error_status` is the only place that decides a
status code; the exception handlers and the last-resort middleware
(:mod:`service.handlers`) and the batch route's per-query errors all go
through it. It imports error types only (the SDK's, the index's, the
store's), so that any module can import it without a cycle.
"""

from __future__ import annotations

from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.index.errors import IndexBuildError, IndexQueryError
from shapedb.errors import DescriptorError, MeshError, ShapedbError, WireError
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

    Order matters: subclasses before their bases.
    """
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
        (NotReady, 503),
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
