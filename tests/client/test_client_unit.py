"""The HTTP client against a scripted transport: retries, errors, ETags, bodies."""

import asyncio
import hashlib

import httpx
import msgpack
import numpy as np
import pytest
import trimesh

import shapedb.client as client_mod
from shapedb import AsyncClient, Client
from shapedb.errors import (
    BlobMismatchError,
    MeshShapeError,
    NotFoundError,
    RequestRejectedError,
    ServerError,
    ServiceUnavailableError,
    TransportError,
)
from shapedb.wire import descriptor_from_wire, encode_array

BOX = trimesh.creation.box((2.0, 1.0, 0.5))


@pytest.fixture(autouse=True)
def no_backoff(monkeypatch):
    monkeypatch.setattr(client_mod, "BACKOFF", 0.0)


def _match_response(entry_id=7):
    return {"entry_id": entry_id, "distance": 0.125, "kind": "improved_voxel", "occupancy": "surface", "frame": 0,
            "T": encode_array(np.eye(4)), "T_inv": encode_array(np.eye(4)), "scale": 1.0,
            "database": {"name": "tiny", "version": "sha256:x"}, "physics": None,
            "physics_ref": f"/v1/entries/{entry_id}/physics"}


def _mp(obj, status=200, headers=None):
    h = {"content-type": "application/msgpack"}
    h.update(headers or {})
    return httpx.Response(status, content=msgpack.packb(obj, use_bin_type=True), headers=h)


class Script:
    """A transport answering from a list of responses (or exceptions), recording requests."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.requests = []

    def __call__(self, request):
        self.requests.append(request)
        a = self.answers.pop(0)
        if isinstance(a, Exception):
            raise a
        return a


def _client(script, **kw):
    return Client("http://127.0.0.1:9", transport=httpx.MockTransport(script), **kw)


def test_local_descriptor_is_sent_not_the_mesh():
    s = Script([_mp(_match_response())])
    res = _client(s).match(BOX.vertices, BOX.faces, include_physics=False)
    body = msgpack.unpackb(s.requests[0].content)
    assert "mesh" not in body and body["descriptor"]["kind"] == "improved_voxel"
    desc = descriptor_from_wire(body["descriptor"])
    assert len(desc.frames) == 4  # the box's admissible frames travel with it
    assert s.requests[0].headers["content-type"] == "application/msgpack"
    assert res.entry_id == 7 and res.T.shape == (4, 4) and res.physics_ref.endswith("/7/physics")


def test_remote_mesh_query_sends_arrays():
    s = Script([_mp(_match_response())])
    _client(s).match(BOX.vertices, BOX.faces, local=False)
    body = msgpack.unpackb(s.requests[0].content)
    assert body["mesh"]["vertices"]["shape"] == [8, 3] and body["mesh"]["faces"]["dtype"] == "<i8"


def test_retries_on_503_and_connection_errors_only():
    s = Script([httpx.ConnectError("refused"), _mp({"error": {"code": "not_ready", "message": "loading"}}, 503),
                _mp(_match_response())])
    assert _client(s, retries=2).match(BOX.vertices, BOX.faces).entry_id == 7
    assert len(s.requests) == 3


def test_no_retry_on_4xx_or_500():
    for status, exc in [(422, RequestRejectedError), (500, ServerError), (404, NotFoundError)]:
        s = Script([_mp({"error": {"code": "bad", "message": "no"}}, status)])
        with pytest.raises(exc) as info:
            _client(s, retries=3).match(BOX.vertices, BOX.faces)
        assert len(s.requests) == 1 and info.value.status == status and info.value.code == "bad"


def test_retries_exhausted():
    s = Script([httpx.ConnectError("refused")] * 3)
    with pytest.raises(TransportError):
        _client(s, retries=2).info()
    s = Script([_mp({"error": {"code": "not_ready", "message": "x"}}, 503)] * 2)
    with pytest.raises(ServiceUnavailableError):
        _client(s, retries=1).info()


def _etag(blob: bytes) -> str:
    """The service's ETag of a blob (docs/api.md): a database prefix and the blob's sha256."""
    return f'"0123456789abcdef-{hashlib.sha256(blob).hexdigest()}"'


def test_physics_etag_cache():
    blob = msgpack.packb({"format": 1})
    tag = _etag(blob)
    s = Script([httpx.Response(200, content=blob, headers={"etag": tag, "content-type": "application/msgpack"}),
                httpx.Response(304, headers={"etag": tag})])
    c = _client(s)
    assert c.physics(3) == blob
    assert c.physics(3) == blob
    assert s.requests[1].headers["if-none-match"] == tag


def test_physics_blob_not_matching_its_etag_is_refused_and_not_cached():
    blob = msgpack.packb({"format": 1, "x": 1.0})
    bad = bytearray(blob)
    bad[-1] ^= 0x01
    s = Script([httpx.Response(200, content=bytes(bad), headers={"etag": _etag(blob)}),
                httpx.Response(200, content=blob, headers={"etag": _etag(blob)})])
    c = _client(s)
    with pytest.raises(BlobMismatchError):
        c.physics(3)
    assert c.physics(3) == blob
    assert "if-none-match" not in s.requests[1].headers  # nothing was cached from the bad blob


def test_physics_with_a_foreign_etag_is_returned_uncached():
    blob = msgpack.packb({"format": 1})
    s = Script([httpx.Response(200, content=blob, headers={"etag": '"abc"'})] * 2)
    c = _client(s)
    assert c.physics(3) == blob and c.physics(3) == blob
    assert "if-none-match" not in s.requests[1].headers


def test_etag_sha256_parses_the_service_form():
    sha = hashlib.sha256(b"x").hexdigest()
    assert client_mod.etag_sha256(f'"abcd-{sha}"') == sha
    assert client_mod.etag_sha256(f'W/"abcd-{sha}"') == sha
    assert client_mod.etag_sha256(f'"abcd-{sha.upper()}"') is None
    assert client_mod.etag_sha256(f'"abcd-{sha[:-1]}"') is None


def test_batch_keeps_order_and_json_wire():
    s = Script([httpx.Response(200, json={"results": [
        {**_match_response(i), "T": encode_array(np.eye(4), False), "T_inv": encode_array(np.eye(4), False)}
        for i in (5, 2, 9)]})])
    res = _client(s, wire_format="json").match_batch([(BOX.vertices, BOX.faces)] * 3)
    assert [r.entry_id for r in res] == [5, 2, 9]
    assert s.requests[0].headers["content-type"] == "application/json"


def test_async_client():
    s = Script([_mp({"error": {"code": "x", "message": "y"}}, 503), _mp(_match_response(11))])

    async def go():
        async with AsyncClient("http://127.0.0.1:9", transport=httpx.MockTransport(s)) as c:
            return await c.match(BOX.vertices, BOX.faces)

    assert asyncio.run(go()).entry_id == 11


def test_bad_options():
    with pytest.raises(ValueError, match="wire_format"):
        Client("http://x", wire_format="xml")


@pytest.mark.parametrize("local", [True, False])
def test_a_match_without_mesh_or_descriptor_is_refused_before_sending(local):
    s = Script([])
    with pytest.raises(MeshShapeError, match="vertices"):
        _client(s).match(BOX.vertices, None, local=local)
    with pytest.raises(TypeError, match="meshes or descriptors"):
        _client(s).match_batch()
    assert s.requests == []
