"""The server against its own OpenAPI schema (schemathesis, over HTTP, on the tiny database).

Every operation of ``/openapi.json`` is called with requests generated from
the schema, valid and invalid, and each response is checked: never a 5xx,
only documented status codes, the documented content type, headers and
body schema (the typed error body included), schema-invalid requests
refused, and an undeclared method answered 405 with ``Allow``. With the
admin token, so that the admin routes are exercised beyond their 401.

Not checked: that every schema-valid request is accepted. The schema cannot
say which directories hold a database, nor which bytes are a mesh or a
valid descriptor; those are refused with a typed 4xx, as the other API tests
check in detail.
"""

from __future__ import annotations

import base64

import msgpack
import schemathesis
from hypothesis import HealthCheck, reject, settings
from schemathesis.checks import positive_data_acceptance

from service.app import create_app
from service.codecs import MESH_FILE_TYPES, MSGPACK, MSGPACK_TYPES
from service.settings import Settings
from tests.liveserver import TOKEN


def _schema():
    """The schema the server serves at /openapi.json (checked equal below), from an app
    that is built but not started: nothing is loaded."""
    return create_app(Settings(db=None)).openapi()


@schemathesis.serializer(*MSGPACK_TYPES)
def _msgpack(ctx, value):
    try:
        return msgpack.packb(value, use_bin_type=True)
    except OverflowError:  # an integer beyond 64 bits: msgpack cannot carry it, no request to send
        reject()


@schemathesis.deserializer(MSGPACK)
def _msgpack_response(ctx, response):
    """A msgpack response as the JSON form of the same response (docs/api.md: same keys,
    raw bytes where JSON has base64 text), so both are held to the one response schema."""
    return _as_json_tree(msgpack.unpackb(response.content))


def _as_json_tree(obj):
    if isinstance(obj, bytes):
        return base64.b64encode(obj).decode("ascii")
    if isinstance(obj, dict):
        return {k: _as_json_tree(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_as_json_tree(v) for v in obj]
    return obj


for _t in MESH_FILE_TYPES:  # opaque bytes, as application/octet-stream
    schemathesis.serializer.alias(_t, "application/octet-stream")

schema = schemathesis.openapi.from_dict(_schema())


def test_the_server_serves_this_schema(server):
    with server.client() as c:
        assert c.get("/openapi.json").json() == _schema()


@schema.parametrize()
@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                 HealthCheck.function_scoped_fixture])
def test_server_conforms_to_its_schema(case, server):
    case.call_and_validate(base_url=server.url, headers={"Authorization": f"Bearer {TOKEN}"},
                           excluded_checks=[positive_data_acceptance])
