"""Error responses: the exception handlers and the last-resort middleware.

Every exception becomes the status of :func:`service.errors.error_status` and
the body of :func:`service.errors.error_body`, encoded as the request asked
(:func:`service.codecs.encode_response`).
"""

from __future__ import annotations

import logging

import lmdb
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.codecs import encode_response
from service.errors import error_body
from shapedb.errors import ShapedbError
from store.errors import PayloadCorruptError

log = logging.getLogger("shapedb.service")


def error_headers(exc: BaseException, status: int) -> dict | None:
    """Headers an error response must carry: the exception's own (Starlette's 405 names
    the allowed methods in ``Allow``, RFC 9110 15.5.6), and a Bearer challenge with a 401."""
    headers = dict(getattr(exc, "headers", None) or {}) if isinstance(exc, StarletteHTTPException) else {}
    if status == 401:
        headers["WWW-Authenticate"] = "Bearer"
    return headers or None


async def handle(request: Request, exc: Exception):
    """The response of any exception raised while handling ``request``."""
    status, body = error_body(exc)
    if status == 503:  # no database, or a lost one (logged once where found), or a full reader table
        if body["error"]["code"] == "readers_full":
            log.warning("request %s %s: %s", request.method, request.url.path, body["error"]["message"])
    elif status >= 500 and not isinstance(exc, PayloadCorruptError):  # that one is logged once per entry
        log.error("request %s %s failed", request.method, request.url.path, exc_info=exc)
    return encode_response(request, body, status=status, headers=error_headers(exc, status))


def install_handlers(app: FastAPI) -> None:
    """Route every exception through :func:`handle`."""
    app.add_exception_handler(StarletteHTTPException, handle)
    app.add_exception_handler(RequestValidationError, handle)
    app.add_exception_handler(ValidationError, handle)
    app.add_exception_handler(ShapedbError, handle)
    app.add_exception_handler(lmdb.Error, handle)  # a full reader table (503), a read LMDB refuses (500)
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
            log.error("request %s %s failed", scope.get("method"), scope.get("path"), exc_info=exc)
            status, body = error_body(exc)
            await encode_response(Request(scope), body, status=status)(scope, receive, send)
