"""Domain errors of the service and their HTTP status, in ONE function.

Every error response has the body ``{"error": {"code": str, "message": str}}``,
encoded like any other response (JSON or msgpack, see :mod:`service.codecs`).
:func:`error_status` is the only place that decides a status code; the
exception handlers installed by :func:`install_handlers` all go through it.
"""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from shapedb.errors import DescriptorError, MeshError, ShapedbError, WireError
from service.index.errors import IndexBuildError, IndexQueryError
from service.store.errors import CorruptDatabaseError, DatabaseError, EntryNotFoundError

log = logging.getLogger("shapedb.service")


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
    status, code, msg = error_status(exc)
    return status, {"error": {"code": code, "message": msg}}


def error_headers(exc: BaseException, status: int) -> dict | None:
    """Headers an error response must carry: the exception's own (Starlette's 405 names
    the allowed methods in ``Allow``, RFC 9110 15.5.6), and a Bearer challenge with a 401."""
    headers = dict(getattr(exc, "headers", None) or {}) if isinstance(exc, StarletteHTTPException) else {}
    if status == 401:
        headers["WWW-Authenticate"] = "Bearer"
    return headers or None


def install_handlers(app: FastAPI) -> None:
    """Route every exception through :func:`error_status` and the response codec."""
    from service.codecs import encode_response

    async def handle(request: Request, exc: Exception):
        status, body = error_body(exc)
        if status >= 500:
            log.error("request %s %s failed", request.method, request.url.path, exc_info=exc)
        return encode_response(request, body, status=status, headers=error_headers(exc, status))

    app.add_exception_handler(StarletteHTTPException, handle)
    app.add_exception_handler(RequestValidationError, handle)
    app.add_exception_handler(ValidationError, handle)
    app.add_exception_handler(ShapedbError, handle)
    # Last resort: the process never crashes and the body keeps its shape.
    # (Starlette re-raises what reaches this handler, and uvicorn then closes
    # the connection; LastResortMiddleware answers first, so it does not.)
    app.add_exception_handler(Exception, handle)


class LastResortMiddleware:
    """Pure ASGI: an exception no handler took (a bug) becomes the typed 500, and the
    keep-alive connection stays open (Starlette's server-error handler answers too,
    but re-raises, and uvicorn then drops the connection under the client)."""

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def send_wrapper(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        except Exception as exc:
            if started:  # too late to answer: let the server log it and close
                raise
            from service.codecs import encode_response

            log.error("request %s %s failed", scope.get("method"), scope.get("path"), exc_info=exc)
            status, body = error_body(exc)
            await encode_response(Request(scope), body, status=status)(scope, receive, send)
