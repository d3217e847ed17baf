"""The smallest Starlette app bench/bench_http.py compares the service with.

One route, ``/``: ``GET`` answers a small fixed body (``{"status": "ok",
"n": 1}``, 14 bytes in msgpack, 22 in JSON), msgpack when ``Accept`` names
msgpack, else JSON; ``POST`` reads the request body, drops it, and answers
the same. No middleware, no database, no validation: what uvicorn and
Starlette cost per request on this machine, under the uvicorn settings the
service runs with (bench_http.py starts both the same way)::

    python -m uvicorn --factory bench.minimal_app:create_app --host 127.0.0.1 --port PORT \\
        --workers N --log-level warning --timeout-graceful-shutdown 10
"""

from __future__ import annotations

import json

import msgpack
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import Response
from starlette.routing import Route

BODY = {"status": "ok", "n": 1}
"""The fixed answer (dict), encoded once."""

MSGPACK_BODY = msgpack.packb(BODY, use_bin_type=True)
JSON_BODY = json.dumps(BODY, separators=(",", ":")).encode()


async def root(request: Request) -> Response:
    """``GET /``: the fixed body; ``POST /``: the body read and dropped, then the fixed body."""
    if request.method == "POST":
        await request.body()
    if b"msgpack" in request.headers.get("accept", "").encode():
        return Response(MSGPACK_BODY, media_type="application/msgpack")
    return Response(JSON_BODY, media_type="application/json")


def create_app() -> Starlette:
    """The app (uvicorn factory, as ``shapedb serve`` builds the service: one per worker)."""
    return Starlette(routes=[Route("/", root, methods=["GET", "POST"])])
