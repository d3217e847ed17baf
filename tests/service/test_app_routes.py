"""The app's routes (service.app.add_routes): every route of every resource router, once,
in the OpenAPI schema with its router's tag, and routed to its own endpoint."""

from __future__ import annotations

from starlette.routing import Match

from service.app import create_app
from service.routers import ROUTERS
from service.settings import Settings


def _app():
    return create_app(Settings(db=None))


def test_every_router_route_once_and_ahead_of_the_docs():
    app = _app()
    declared = [route for router in ROUTERS for route in router.routes]
    assert [r for r in app.router.routes if r in declared] == declared  # in order, once each
    docs = [r.path for r in app.router.routes if r not in declared]
    assert set(docs) == {"/openapi.json", "/docs", "/docs/oauth2-redirect", "/redoc"}
    assert app.router.routes[: len(declared)] == declared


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
    """The first full match of every declared (method, path) is the route that declares it."""
    app = _app()
    for router in ROUTERS:
        for route in router.routes:
            path = route.path.replace("{entry_id}", "7")
            for method in route.methods:
                scope = {"type": "http", "method": method, "path": path, "root_path": "", "path_params": {}}
                first = next(r for r in app.router.routes if r.matches(scope)[0] == Match.FULL)
                assert first is route, (method, path)
