"""What the OpenAPI schema says of request bodies and error responses.

The body routes read their bodies themselves (JSON, msgpack or a mesh file,
:mod:`service.codecs`), so FastAPI cannot infer their request bodies; and
every error is the one typed body of :mod:`service.errors`, not FastAPI's
validation-error shape. The routes declare both with the helpers below, so
that the schema describes what the server does (``tests/service/test_openapi.py``
checks the server against it with schemathesis).
"""

from __future__ import annotations

from pydantic import BaseModel

from service import schemas
from service.codecs import JSON, MSGPACK, MSGPACK_TYPES
from service.schemas import ErrorResponse

#: Why each error status is answered (docs/api.md, "Errors").
ERROR_STATUS = {
    400: "Malformed body: not JSON/msgpack, empty, or an unreadable mesh file",
    401: "No bearer token, or not the configured one",
    403: "The path is not a database under the configured root",
    404: "Not found: unknown entry, no match in the paper window, or admin routes off",
    409: "Another database load is in progress",
    413: "Body, mesh or batch over a configured limit",
    415: "Unsupported Content-Type",
    422: "Invalid request: wrong types or values, bad descriptor or mesh",
    500: "A stored record of the served database fails its checksum (data_corrupt) or does not decode",
    503: "No database is loaded yet",
}


_REF = "#/components/schemas/{model}"


def _ref(model: type[BaseModel] | None) -> dict:
    return {} if model is None else {"$ref": _REF.format(model=model.__name__)}


def errors(*statuses: int) -> dict:
    """``responses=`` of a route answering these error statuses, each with the typed error
    body, in JSON or in msgpack (the encoding the client asked for, :mod:`service.codecs`)."""
    unknown = [s for s in statuses if s not in ERROR_STATUS]
    if unknown:
        raise ValueError(f"no description for error status {unknown}")
    return {s: {"model": ErrorResponse, "description": ERROR_STATUS[s],
                "content": {MSGPACK: {"schema": _ref(ErrorResponse)}}} for s in statuses}


def msgpack_too(model: type[BaseModel] | None = None) -> dict:
    """``responses=`` entry: the 200 response also comes in msgpack (``model``'s fields,
    typed arrays as raw bytes), when the client asks for it."""
    return {200: {"content": {MSGPACK: {"schema": _ref(model)}}}}


def request_body(model: type[BaseModel], binary_types: tuple[str, ...] = (),
                 binary_query: type[BaseModel] | None = None) -> dict:
    """``openapi_extra=`` of a route that reads its body itself: a required body, ``model``
    in JSON and in every msgpack media type (msgpack carries the same fields, with raw
    bytes for typed arrays), and an opaque binary body for each of ``binary_types``,
    whose options are the fields of ``binary_query`` in the query string."""
    ref = _ref(model)
    content = {JSON: {"schema": ref}, **{t: {"schema": ref} for t in sorted(MSGPACK_TYPES)}}
    content.update({t: {"schema": {"type": "string", "format": "binary"}} for t in binary_types})
    extra: dict = {"requestBody": {"required": True, "content": content}}
    if binary_query is not None:
        props = binary_query.model_json_schema()["properties"]
        extra["parameters"] = [{"name": name, "in": "query", "required": False, "schema": sub,
                                "description": "mesh-file bodies only (JSON and msgpack bodies carry "
                                               "their options in the body)"} for name, sub in props.items()]
    return extra


def install(app) -> None:
    """Add the request models that :func:`request_body` names (by ``$ref``) to the app's
    schema components, from :mod:`service.schemas`."""
    generate = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            doc = generate()
            components = doc.setdefault("components", {}).setdefault("schemas", {})
            for name in sorted(_body_refs(doc) - components.keys()):
                js = getattr(schemas, name).model_json_schema(ref_template=_REF)
                for sub_name, sub in js.pop("$defs", {}).items():
                    components.setdefault(sub_name, sub)
                components[name] = js
        return app.openapi_schema

    app.openapi = openapi


def _body_refs(doc: dict) -> set[str]:
    """Names of the component schemas the request bodies of ``doc`` refer to."""
    return {media["schema"]["$ref"].rsplit("/", 1)[1]
            for ops in doc.get("paths", {}).values() for op in ops.values()
            for media in op.get("requestBody", {}).get("content", {}).values()
            if "$ref" in media.get("schema", {})}
