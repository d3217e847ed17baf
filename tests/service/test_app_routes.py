"""The app's routes (service.app.add_routes): every route of every resource router, once,
in the OpenAPI schema with its router's tag, and routed to its own endpoint; the
benchmark's baselines only when enabled."""

from __future__ import annotations

import asyncio

from service.app import create_app
from service.routers import BENCH_ROUTER, ROUTERS
from service.settings import Settings
from service.state import DatabaseState

DOCS = {"/openapi.json", "/docs", "/docs/oauth2-redirect", "/redoc"}


def _app(**kw):
    """An app with no database loaded (its lifespan not run): the routes answer, typed."""
    app = create_app(Settings(db=None, **kw))
    app.state.db = DatabaseState()
    return app


def _routed(app, method: str, path: str):
    """``(route, status)``: the route the app dispatches ``method path`` to (None if none), and
    the status it answers (no database: a route that reads it answers 503)."""
    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": method, "path": path,
             "raw_path": path.encode(), "root_path": "", "scheme": "http", "query_string": b"",
             "headers": [(b"host", b"test")], "client": ("127.0.0.1", 1), "server": ("test", 80)}
    statuses = []

    async def receive():
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message):
        if message["type"] == "http.response.start":
            statuses.append(message["status"])

    asyncio.run(app(scope, receive, send))
    return _declared(scope.get("route")), statuses[0]


def _declared(route):
    """What identifies a route across FastAPI versions (``include_router`` may copy it):
    its path, methods and endpoint."""
    return None if route is None else (route.path, frozenset(route.methods), route.endpoint)


def _requests(routers):
    for router in routers:
        for route in router.routes:
            for method in sorted(route.methods):
                yield route, method, route.path.replace("{entry_id}", "7")


def test_every_router_route_once_and_the_docs():
    declared = [route for router in ROUTERS for route in router.routes]
    assert len({(r.path, m) for r in declared for m in r.methods}) == sum(len(r.methods) for r in declared)
    app = _app()
    for path in DOCS - {"/docs/oauth2-redirect"}:
        assert _routed(app, "GET", path)[1] == 200, path


def test_openapi_lists_each_schema_route_with_its_router_tag():
    schema = _app().openapi()["paths"]
    expected = {}
    for router in ROUTERS:
        for route in router.routes:
            if route.include_in_schema:
                for method in route.methods:
                    expected[(route.path, method.lower())] = router.tags
    got = {(path, method): op["tags"] for path, ops in schema.items() for method, op in ops.items()}
    assert got == expected
    assert ("/v1/match", "post") in got and ("/v1/entries/{entry_id}/physics", "get") in got


def test_each_request_reaches_its_route():
    """Every declared (method, path) is dispatched to the route that declares it."""
    app = _app()
    for route, method, path in _requests(ROUTERS):
        assert _routed(app, method, path)[0] == _declared(route), (method, path)


def test_bench_routes_only_when_enabled():
    """Off (the default): GET and POST /v1/_empty do not exist. On: they answer, from their
    router, every other route is reached as without them, and neither is in the schema."""
    off, on = _app(), _app(bench_routes=True)
    for route, method, path in _requests([BENCH_ROUTER]):
        assert _routed(off, method, path) == (None, 404), (method, path)
        assert _routed(on, method, path) == (_declared(route), 200), (method, path)
    for route, method, path in _requests(ROUTERS):
        assert _routed(on, method, path)[0] == _declared(route), (method, path)
    assert not any(p.startswith("/v1/_empty") for p in on.openapi()["paths"])
