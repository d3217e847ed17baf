"""The compiled path of POST /v1/match for its common request (service/fastpath/_fastmatch.c).

A precomputed descriptor in a msgpack body, answered in the normalized frame
in msgpack, is what game servers and the thin clients send for every
fragment. Its Python path (decode, the MatchRequest model, the SDK's
descriptor validation, the search, the response tree and its encoding) costs
several times the HTTP layer itself; the compiled path does the same work in
one call without the GIL.

It only ever accepts: :meth:`FastMatch.match` returns None for anything it
does not show valid, and the route then runs the Python path, which answers
or raises its typed error. When it accepts, its response is the Python path's,
byte for byte, except the measured ``search.micros``
(tests/service/test_fastmatch.py). ``SHAPEDB_FAST_PATH=false`` turns it off.
"""

from __future__ import annotations

import msgpack

from service.codecs import MSGPACK, bin_header, decode_body, dumps, is_msgpack
from service.errors import error_body
from service.fastpath._fastmatch import FastMatch
from service.schemas import PHYSICS_REF
from shapedb.geometry.descriptor import KINDS
from shapedb.geometry.grid import OCCUPANCY_RULES
from shapedb.geometry.tolerances import SIMILARITY_TOL
from shapedb.wire import CENTER_RANGE, FRAME_ORIGIN_MAX, MOMENT_RANGE, SCALE_RANGE, VOLUME_RANGE
from store.errors import PayloadCorruptError

_BATCH_HEAD = b"\x82" + msgpack.packb("database")  # a 2-entry map: database, results
_RESULTS = msgpack.packb("results")


def build(db) -> FastMatch:
    """The FastMatch of a :class:`service.state.LoadedDatabase` (its indexes, grid and name)."""
    variants = []
    for kind in KINDS:
        for occ in OCCUPANCY_RULES:
            vi = db.variant(kind, occ)
            variants.append(None if vi is None else (vi.index.scan, vi.row_ids, KINDS.index(vi.kind), vi.variant))
    return FastMatch(db.grid, KINDS, OCCUPANCY_RULES, tuple(variants), msgpack.packb(db.ref, use_bin_type=True),
                     PHYSICS_REF.encode("ascii"), SIMILARITY_TOL, VOLUME_RANGE, SCALE_RANGE, CENTER_RANGE,
                     MOMENT_RANGE, FRAME_ORIGIN_MAX)


def applies(head, settings) -> bool:
    """Whether the body of a request of :class:`service.codecs.Head` ``head`` may be offered
    to the compiled path: it is on, the body is msgpack, and so is the response the client
    asks for."""
    return settings.fast_path and is_msgpack(head.media_type) and head.wants_msgpack


def _finish(db, got, observe) -> bytes:
    entry_id, head, variant, mode, micros, include_physics = got
    observe(variant, mode, micros)
    if include_physics:  # head ends with the key "physics": its value, the blob as one bin
        return db.with_payload(entry_id, lambda blob: b"".join((head, bin_header(len(blob)), blob)))
    return head


def _finish_item(db, got, observe) -> bytes:
    """One batch slot: :func:`_finish`, or the typed error tree of a payload that fails its checksum."""
    try:
        return _finish(db, got, observe)
    except PayloadCorruptError as exc:
        status, body = error_body(exc)
        body["status"] = status
        return dumps(body, True)


def respond(db, raw: bytes, settings, observe) -> bytes | None:
    """The msgpack response to the POST /v1/match body ``raw``, or None: run the Python path.

    ``observe(variant, mode, micros)`` records the search, as for the Python path.
    """
    got = db.fast.match(raw, settings.max_k, settings.search_radius)
    return None if got is None else _finish(db, got, observe)


def respond_batch(db, raw: bytes, settings, observe, fallback) -> bytes | None:
    """The msgpack response to the POST /v1/match/batch body ``raw``, or None: run the Python path.

    Queries the compiled path declines are answered by ``fallback(query)``
    (the route's own per-query function: a response tree or a typed error
    tree), from the body decoded as the Python path decodes it, so a body it
    refuses as a whole (e.g. invalid UTF-8 in a declined query) raises the
    same error. The response is ``{"database", "results"}`` in msgpack.
    """
    got = db.fast.match_batch(raw, settings.max_k, settings.search_radius, settings.max_batch)
    if got is None:
        return None
    queries = None
    parts = [_BATCH_HEAD, msgpack.packb(db.ref, use_bin_type=True), _RESULTS, _array_header(len(got))]
    for i, item in enumerate(got):
        if item is None:
            if queries is None:
                queries = decode_body(raw, MSGPACK)["queries"]
            parts.append(dumps(fallback(queries[i]), True))
        else:
            parts.append(_finish_item(db, item, observe))
    return b"".join(parts)


def _array_header(n: int) -> bytes:
    packer = msgpack.Packer()
    return packer.pack_array_header(n)
