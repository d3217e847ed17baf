"""service.codecs: the one-pass header read of the body routes against Starlette's Headers."""

from __future__ import annotations

import asyncio

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from starlette.requests import ClientDisconnect, Request

from service.codecs import accepts_msgpack, media_type, receive_body, request_head, wants_msgpack
from service.errors import BodyTooLarge, MalformedBody

NAMES = [b"content-type", b"accept", b"content-length", b"host", b"x-accept", b"content-typ"]
VALUES = ["application/msgpack", "application/json", "Application/MsgPack; charset=x", " application/x-msgpack ",
          "application/json, application/msgpack", "application/*+json;q=0.5", "*/*", "", "12", "0x10",
          "model/obj", "caf\u00e9"]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(NAMES), st.sampled_from(VALUES)), max_size=8))
def test_request_head_reads_what_starlette_reads(pairs):
    """Duplicates, absent headers and latin-1 values: the first of each, as Headers.get reads it."""
    scope = {"type": "http", "headers": [(k, v.encode("latin-1")) for k, v in pairs]}
    request = Request(scope)
    head = request_head(scope)
    assert head.media_type == media_type(request.headers.get("content-type"))
    assert head.accept == request.headers.get("accept", "")
    assert head.content_length == request.headers.get("content-length")
    assert head.wants_msgpack == wants_msgpack(request)


def test_accepts_msgpack_rules():
    assert accepts_msgpack("application/msgpack", "")
    assert not accepts_msgpack("application/json", "application/msgpack")
    assert accepts_msgpack("", "application/msgpack")  # no usable Accept: as the body
    assert not accepts_msgpack("*/*", "application/json")
    assert accepts_msgpack("text/html, application/vnd.msgpack", "")


def _receive(messages):
    it = iter(messages)

    async def receive():
        return next(it)
    return receive


def test_receive_body_joins_chunks_and_enforces_the_limit():
    chunks = [{"type": "http.request", "body": b"ab", "more_body": True},
              {"type": "http.request", "body": b"cd", "more_body": False}]
    assert asyncio.run(receive_body(_receive(chunks), 4, None)) == b"abcd"
    with pytest.raises(BodyTooLarge):  # read past the limit, whatever Content-Length says
        asyncio.run(receive_body(_receive(chunks), 3, "1"))
    with pytest.raises(BodyTooLarge):  # declared over the limit: refused before reading
        asyncio.run(receive_body(_receive([]), 3, "4"))
    with pytest.raises(MalformedBody):
        asyncio.run(receive_body(_receive(chunks), 10, "4x"))
    with pytest.raises(ClientDisconnect):
        asyncio.run(receive_body(_receive([{"type": "http.disconnect"}]), 10, None))


@pytest.mark.parametrize("n", [0, 1, 255, 256, 65535, 65536, 124812])
def test_bin_header_is_msgpacks(n):
    import msgpack

    from service.codecs import bin_header

    data = bytes(range(256)) * (n // 256) + bytes(n % 256)
    assert bin_header(n) + data == msgpack.packb(data, use_bin_type=True)
