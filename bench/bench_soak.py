"""Soak: mixed load on ``shapedb serve --workers 2`` for minutes, hot swaps included; memory over time.

Serves a copy of the tiny database (``tests/tinydb.py``) with two workers on
127.0.0.1 under its own ``SHAPEDB_DB_ROOT`` and ``SHAPEDB_ADMIN_TOKEN``, and
a second database of another version beside it (``--second DIR``, or built
here: ``shapedb build --preset tiny --limit N``, the preset's first N shapes).
A copy of tiny would not do: it has tiny's manifest checksum, so an admin
load of it swaps the worker's environment (another path) but every answer,
ETag included, is the same, and no switch can be seen from outside.

``--connections`` keep-alive connections (the raw-socket asyncio client of
bench/bench_http.py) each send a request drawn from a weighted mix, read and
check its answer, and repeat, for ``--seconds`` (default 600) or until
``--max-requests`` answers, at most ``--rate`` requests/s in all:

- ``mesh_file``: a fixture mesh file as the body (OBJ, STL), ``include_physics=false``;
- ``mesh_link``: the same files with ``include_physics=true&frame=query``: the adapted
  physics and the barycentric link of every vertex (35-250 ms at rest, 135-450 kB answers);
- ``descriptor_msgpack``: a precomputed descriptor, msgpack, physics inline (the compiled path);
- ``descriptor_json``: the same in JSON (typed arrays or ``arrays=lists``; the Python path);
- ``batch``: 16 descriptors in one ``POST /v1/match/batch`` (msgpack);
- ``physics_etag``: ``GET /v1/entries/{id}/physics`` with the ETag last seen for that
  entry in ``If-None-Match``: 304, or 200 with another ETag after a swap (the blob's
  sha256 checked against the ETag);
- ``frame_query``: a msgpack descriptor with ``frame=query`` (the adapted physics);
- ``bad``: a request from a catalogue of faults (malformed bodies, refused meshes and
  descriptors, limits, wrong routes and methods, admin without or with a wrong token),
  each with the status and error code it must get.

Every ``--swap-every`` seconds (default 60) an admin load (``wait=true``)
switches between the two databases; then ``/v1/info`` is polled on fresh
connections until both workers report the new version (bounded). Every
``--sample-every`` seconds the RSS (and its anonymous part), open file
descriptors and mapped ``data.mdb`` files of every server process are read
from /proc.

The report: requests and p50/p99 per kind; answers by status and error code;
unexpected answers (any answer a kind must not get) and 5xx; connection
errors by type; each swap (load time, time until both workers switched);
per process, a least-squares line of RSS against time after ``--warmup``
seconds (KB/min), the growth over that span and overall; the load average.
Not a test; tests/bench/test_soak_short.py runs a short one through
:func:`run_soak`.

    .venv/bin/python bench/bench_soak.py                    # 10 minutes
    .venv/bin/python bench/bench_soak.py --seconds 60 --swap-every 20
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import msgpack
import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.bench_http import process_tree, read_response, request_bytes  # noqa: E402
from shapedb.geometry import describe  # noqa: E402
from shapedb.meshfile import load_mesh_file  # noqa: E402
from shapedb.wire import descriptor_to_wire  # noqa: E402
from store import DatabaseReader  # noqa: E402
from tests.liveserver import TOKEN, Server  # noqa: E402
from tests.tinydb import tiny_db_path  # noqa: E402

MSGPACK = "application/msgpack"
JSON = "application/json"
MESHES = REPO / "tests" / "fixtures" / "meshes"
MESH_FILES = {"bunny.obj": "model/obj", "kuka_finger_base.stl": "model/stl", "wsg50_guide.stl": "model/stl",
              "xarm6_link6.stl": "model/stl"}
"""Fixture mesh file -> the Content-Type it is sent with."""

WEIGHTS = {"mesh_file": 6, "mesh_link": 2, "descriptor_msgpack": 25, "descriptor_json": 10, "batch": 6,
           "physics_etag": 25, "frame_query": 8, "bad": 12}
"""Kind -> its weight in the mix (``--weight KIND=W`` changes one)."""

REQUEST_TIMEOUT = 60.0
"""Seconds a request may take before it counts as a connection error (``timeout``)."""

SWITCH_BOUND = 60.0
"""Seconds after an admin load within which both workers must report the new version."""


# ------------------------------------------------------------------ databases

@dataclass(frozen=True)
class Database:
    """A database under the soak's root: its directory name, manifest checksum, entry ids."""

    name: str
    version: str
    entry_ids: tuple[int, ...]


def _describe_db(root: Path, name: str) -> Database:
    r = DatabaseReader(str(root / name))
    try:
        return Database(name, str(r.manifest["checksum"]), tuple(i for i, _ in r.iter_descriptors()))
    finally:
        r.close()


def prepare_databases(root: Path, limit: int, second: Path | None = None) -> tuple[Database, Database]:
    """``root/a``: a copy of the tiny database; ``root/b``: a copy of ``second``, or the first
    ``limit`` shapes of the tiny preset built here (``shapedb build``). Their versions differ."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "a").mkdir()
    shutil.copyfile(Path(tiny_db_path()) / "data.mdb", root / "a" / "data.mdb")
    if second is not None:
        (root / "b").mkdir()
        shutil.copyfile(second / "data.mdb", root / "b" / "data.mdb")
    else:
        cmd = [sys.executable, "-m", "shapedb.cli", "build", "--preset", "tiny", "--limit", str(limit),
               "--name", f"tiny-{limit}", "--out", str(root / "b"), "--workers", "2", "--no-progress"]
        done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    a, b = _describe_db(root, "a"), _describe_db(root, "b")
    if a.version == b.version:
        raise RuntimeError(f"{root / 'b'} has the version of tiny ({a.version}): a swap would not show")
    return a, b


# ------------------------------------------------------------------ requests

@dataclass(frozen=True)
class Bad:
    """A faulty request and the typed answer it must get."""

    name: str
    raw: bytes
    status: int
    code: str


def _descriptors(grid: int) -> list:
    """Descriptors of the fixture meshes and a box (the SDK's describe, the database's grid)."""
    import trimesh

    box = trimesh.creation.box((2.0, 1.1, 0.6))
    meshes = [(np.asarray(box.vertices), np.asarray(box.faces))]
    meshes += [load_mesh_file(MESHES / name) for name in MESH_FILES]
    return [describe(v, f, grid=grid) for v, f in meshes]


def _pack(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def bad_catalogue(grid: int) -> list[Bad]:
    """The faults sent as ``bad`` requests, each with its expected status and error code."""
    import trimesh

    box = trimesh.creation.box((1.0, 2.0, 3.0))
    v, f = np.asarray(box.vertices), np.asarray(box.faces)
    d_json = descriptor_to_wire(describe(v, f, grid=grid), False)
    other_grid = descriptor_to_wire(describe(v, f, grid=grid - 2), True)
    moment = descriptor_to_wire(describe(v, f, kind="moment", grid=grid), True)
    bad_volume = dict(d_json, volume=-1.0)
    tet_v = [[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]
    nan_mesh = {"vertices": {"dtype": "<f8", "shape": [4, 3],
                             "data": np.array([[np.nan, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]).tobytes()},
                "faces": {"dtype": "<i8", "shape": [4, 3],
                          "data": np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]).tobytes()}}
    admin = json.dumps({"path": "a", "wait": True}).encode()
    post = request_bytes
    return [
        Bad("malformed msgpack", post("POST", "/v1/match", b"\xc1\xc1"), 400, "malformed_body"),
        Bad("NaN in JSON", post("POST", "/v1/match", b'{"descriptor": NaN}', JSON, JSON), 400, "malformed_body"),
        Bad("empty body", post("POST", "/v1/match", b"", JSON, JSON), 400, "malformed_body"),
        Bad("trailing data", post("POST", "/v1/match", b'{"descriptor": {}} x', JSON, JSON), 400, "malformed_body"),
        Bad("unknown field", post("POST", "/v1/match", json.dumps({"descriptor": d_json, "bogus": 1}).encode(),
                                  JSON, JSON), 422, "invalid_request"),
        Bad("k out of range", post("POST", "/v1/match", _pack({"descriptor": descriptor_to_wire(
            describe(v, f, grid=grid), True), "k": 100_000})), 422, "invalid_request"),
        Bad("grid mismatch", post("POST", "/v1/match", _pack({"descriptor": other_grid})), 422, "grid_mismatch"),
        Bad("invalid descriptor", post("POST", "/v1/match", json.dumps({"descriptor": bad_volume}).encode(),
                                       JSON, JSON), 422, "invalid_descriptor"),
        Bad("face index", post("POST", "/v1/match", json.dumps({"mesh": {
            "vertices": tet_v, "faces": [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 9]]}}).encode(), JSON, JSON),
            422, "face_index"),
        Bad("non-finite vertex", post("POST", "/v1/match", _pack({"mesh": nan_mesh})), 422, "non_finite"),
        Bad("three faces", post("POST", "/v1/match", json.dumps({"mesh": {
            "vertices": tet_v, "faces": [[0, 2, 1], [0, 1, 3], [0, 3, 2]]}}).encode(), JSON, JSON),
            422, "degenerate_mesh"),
        Bad("open mesh refused", post("POST", "/v1/match", json.dumps({"mesh": {
            "vertices": v.tolist(), "faces": f[2:].tolist()}, "open_mesh": "reject"}).encode(), JSON, JSON),
            422, "not_watertight"),
        Bad("STL without a facet", post("POST", "/v1/match", b"solid x\nfacet nonsense\n" * 8, "model/stl"),
            422, "empty_mesh"),
        Bad("broken OBJ", post("POST", "/v1/match", b"v 1 2\nf 1 2 3\n", "model/obj"), 422, "mesh_file"),
        Bad("octet-stream, no format", post("POST", "/v1/match", b"v 0 0 0\n", "application/octet-stream"),
            422, "invalid_request"),
        Bad("query string on a JSON body", post("POST", "/v1/match?k=2", json.dumps({"descriptor": d_json}).encode(),
                                                JSON, JSON), 422, "invalid_request"),
        Bad("text/plain body", post("POST", "/v1/match", b"hello", "text/plain"), 415, "unsupported_media_type"),
        Bad("batch too large", post("POST", "/v1/match/batch", _pack({"queries": [{"descriptor": moment}] * 65})),
            413, "batch_too_large"),
        Bad("mesh file in a batch", post("POST", "/v1/match/batch", b"v 0 0 0\n", "model/obj"),
            415, "unsupported_media_type"),
        Bad("unknown entry", post("GET", "/v1/entries/987654321/physics"), 404, "entry_not_found"),
        Bad("entry id not an integer", post("GET", "/v1/entries/abc"), 422, "invalid_request"),
        Bad("unknown route", post("GET", "/v1/nope"), 404, "not_found"),
        Bad("method not allowed", post("DELETE", "/v1/match"), 405, "method_not_allowed"),
        Bad("admin without token", post("POST", "/v1/admin/databases/load", admin, JSON, JSON), 401, "unauthorized"),
        Bad("admin, wrong token", post("POST", "/v1/admin/databases/load", admin, JSON, JSON,
                                       {"Authorization": "Bearer " + "x" * len(TOKEN)}), 403, "forbidden"),
        Bad("admin, path out of the root", post("POST", "/v1/admin/databases/load",
                                                json.dumps({"path": "/etc", "wait": True}).encode(), JSON, JSON,
                                                {"Authorization": f"Bearer {TOKEN}"}), 403, "path_forbidden"),
    ]


class Mix:
    """The soak's requests, built once: (raw bytes, check) per kind, drawn at random."""

    def __init__(self, grid: int, entry_ids: tuple[int, ...], batch: int = 16):
        descs = _descriptors(grid)
        self.entry_ids = entry_ids
        self.descriptor_msgpack = [request_bytes("POST", "/v1/match", _pack(
            {"descriptor": descriptor_to_wire(d, True), "include_physics": True})) for d in descs]
        self.descriptor_json = [request_bytes("POST", "/v1/match", json.dumps(
            {"descriptor": descriptor_to_wire(d, False), "include_physics": False, "arrays": arrays}).encode(),
            JSON, JSON) for d in descs for arrays in ("typed", "lists")]
        self.frame_query = [request_bytes("POST", "/v1/match", _pack(
            {"descriptor": descriptor_to_wire(d, True), "frame": "query", "adapt": adapt}))
            for d in descs for adapt in ("affine", "similarity")]
        self.batch = [request_bytes("POST", "/v1/match/batch", _pack({"queries": [
            {"descriptor": descriptor_to_wire(descs[(i + j) % len(descs)], True), "include_physics": False}
            for j in range(batch)]})) for i in range(len(descs))]
        self.mesh_file = [request_bytes("POST", "/v1/match?include_physics=false", (MESHES / name).read_bytes(),
                                        ctype) for name, ctype in MESH_FILES.items()]
        self.mesh_link = [request_bytes("POST", "/v1/match?include_physics=true&frame=query",
                                        (MESHES / name).read_bytes(), ctype) for name, ctype in MESH_FILES.items()]
        self.bad = bad_catalogue(grid)
        self.batch_size = batch


# ------------------------------------------------------------------ statistics

@dataclass
class Stats:
    """What the load saw. ``latency``: kind -> seconds (list of float)."""

    latency: dict = field(default_factory=lambda: collections.defaultdict(list))
    statuses: collections.Counter = field(default_factory=collections.Counter)  # (status, code) -> n
    unexpected: collections.Counter = field(default_factory=collections.Counter)  # (kind, status, code/why) -> n
    connection_errors: collections.Counter = field(default_factory=collections.Counter)  # exception type -> n
    bad_seen: collections.Counter = field(default_factory=collections.Counter)  # bad name -> answered as expected
    bad_wrong: collections.Counter = field(default_factory=collections.Counter)  # (bad name, status, code) -> n
    versions: collections.Counter = field(default_factory=collections.Counter)  # version in match answers -> n
    etag: collections.Counter = field(default_factory=collections.Counter)  # "304", "200 first", "200 changed"
    reconnects: int = 0

    @property
    def requests(self) -> int:
        return sum(len(v) for v in self.latency.values())


def error_code(headers: dict, body: bytes) -> str:
    """The ``error.code`` of a typed error body (JSON or msgpack), or a note on why there is none."""
    try:
        ctype = headers.get(b"content-type", b"")
        obj = msgpack.unpackb(body, raw=False) if b"msgpack" in ctype else json.loads(body)
        return str(obj["error"]["code"])
    except (ValueError, KeyError, TypeError, msgpack.UnpackException):
        return f"untyped body {body[:60]!r}"


def _decode(headers: dict, body: bytes):
    ctype = headers.get(b"content-type", b"")
    return msgpack.unpackb(body, raw=False) if b"msgpack" in ctype else json.loads(body)


def check_answer(kind: str, status: int, headers: dict, body: bytes, stats: Stats, known: set[str]) -> str | None:
    """Why a ``kind`` answer (not ``bad`` or ``physics_etag``) is wrong, or None. Match answers
    must name one of the ``known`` versions; a batch must answer every slot."""
    if status != 200:
        return error_code(headers, body)
    try:
        obj = _decode(headers, body)
    except (ValueError, msgpack.UnpackException) as exc:
        return f"undecodable 200 ({exc})"
    version = obj.get("database", {}).get("version") if isinstance(obj, dict) else None
    if version not in known:
        return f"unknown version {version!r}"
    stats.versions[version] += 1
    if kind == "batch":
        failed = [r for r in obj["results"] if "error" in r]
        if failed:
            return f"batch slot error {failed[0]['error'].get('code')}"
    elif "entry_id" not in obj:
        return "match answer without entry_id"
    return None


# ------------------------------------------------------------------ the load

@dataclass
class Phase:
    """A stretch of the load with its own mix: it ends after ``seconds`` or ``max_requests``
    answers; its first ``warmup`` seconds are left out of its memory line fit."""

    name: str
    seconds: float
    weights: dict
    rate: float = 250.0  # requests/s over all connections, 0: as fast as they answer
    max_requests: int = 1_000_000
    warmup: float = 60.0


@dataclass
class Config:
    """A soak: its phases, connections, swaps and /proc readings (seconds)."""

    phases: tuple = (Phase("mixed", 600.0, dict(WEIGHTS)),)
    connections: int = 8
    reconnect_every: int = 200  # requests on a connection before it is closed and opened again
    swap_every: float = 60.0
    sample_every: float = 3.0
    limit: int = 6
    second: Path | None = None
    seed: int = 0
    server_env: dict = field(default_factory=dict)  # more environment of the server (e.g. MALLOC_ARENA_MAX)


@dataclass
class Swap:
    """One admin load: the target, its answer, and when both workers reported it (seconds)."""

    at: float
    target: str
    status: int
    load_seconds: float
    switch_seconds: float | None
    conflicts: int
    workers_switched: dict


async def _exchange(port: int, raw: bytes, timeout: float = REQUEST_TIMEOUT):
    """One request on a fresh connection, closed afterwards: (status, headers, body)."""
    reader, writer = await asyncio.wait_for(asyncio.open_connection("127.0.0.1", port), timeout)
    try:
        writer.write(raw)
        return await asyncio.wait_for(read_response(reader), timeout)
    finally:
        writer.close()


async def _get(port: int, path: str) -> bytes:
    status, _, body = await _exchange(port, request_bytes("GET", path, accept=JSON, headers={"Connection": "close"}),
                                      10.0)
    if status != 200:
        raise RuntimeError(f"{path} answered {status}: {body[:200]!r}")
    return body


async def worker_pids(port: int, expected: int, bound: float = 60.0) -> set[int]:
    """The pids of the workers answering on ``port`` (``/v1/info``'s ``pid``, fresh connections)
    until ``expected`` distinct ones were seen or ``bound`` seconds passed."""
    seen: set[int] = set()
    deadline = time.monotonic() + bound
    while len(seen) < expected and time.monotonic() < deadline:
        seen.add(int(json.loads(await _get(port, "/v1/info"))["pid"]))
    return seen


def parse_metrics(text: str) -> tuple[int, int]:
    """(pid, requests answered) of one worker's ``/metrics`` text (``shapedb_worker_info``,
    the sum of ``shapedb_http_requests_total``)."""
    pid, total = -1, 0.0
    for line in text.splitlines():
        if line.startswith("shapedb_worker_info{"):
            pid = int(line.split('pid="', 1)[1].split('"', 1)[0])
        elif line.startswith("shapedb_http_requests_total{"):
            total += float(line.rsplit(" ", 1)[1])
    return pid, int(total)


async def worker_requests(port: int, workers: set[int], bound: float = 20.0) -> dict[int, int]:
    """Requests answered so far by each worker (its /metrics, reached on fresh connections)."""
    out: dict[int, int] = {}
    deadline = time.monotonic() + bound
    while set(out) < workers and time.monotonic() < deadline:
        pid, n = parse_metrics((await _get(port, "/metrics")).decode())
        out[pid] = n
    return out


async def _connection(port: int, mix: Mix, phase: Phase, cfg: Config, stats: Stats, stop_at: float,
                      known: set[str], rng: random.Random, etags: dict) -> None:
    """One client connection of a phase: draw a kind, send, check the answer, repeat."""
    kinds, weights = zip(*((k, w) for k, w in phase.weights.items() if w > 0))
    interval = cfg.connections / phase.rate if phase.rate > 0 else 0.0
    next_at = time.monotonic() + rng.random() * interval
    first = stats.requests
    reader = writer = None
    on_connection = 0
    try:
        while time.monotonic() < stop_at and stats.requests - first < phase.max_requests:
            if interval:
                delay = next_at - time.monotonic()
                if delay > 0:
                    await asyncio.sleep(delay)
                next_at = max(next_at + interval, time.monotonic() - interval)
            kind = rng.choices(kinds, weights)[0]
            bad = entry = tag = None
            if kind == "bad":
                bad = rng.choice(mix.bad)
                raw = bad.raw
            elif kind == "physics_etag":
                entry = rng.choice(mix.entry_ids)
                tag = etags.get(entry)
                raw = request_bytes("GET", f"/v1/entries/{entry}/physics",
                                    headers={"If-None-Match": tag} if tag else None)
            else:
                raw = rng.choice(getattr(mix, kind))
            if writer is not None and on_connection >= cfg.reconnect_every:
                writer.close()  # a new connection, which may reach the other worker
                reader = writer = None
            try:
                if writer is None:
                    reader, writer = await asyncio.wait_for(asyncio.open_connection("127.0.0.1", port), 10.0)
                    on_connection = 0
                t0 = time.perf_counter()
                writer.write(raw)
                status, headers, body = await asyncio.wait_for(read_response(reader), REQUEST_TIMEOUT)
                stats.latency[kind].append(time.perf_counter() - t0)
                on_connection += 1
            except (OSError, asyncio.IncompleteReadError, asyncio.TimeoutError, asyncio.LimitOverrunError,
                    ValueError) as exc:
                stats.connection_errors[f"{kind}: {type(exc).__name__}"] += 1
                if writer is not None:
                    writer.close()
                reader = writer = None
                continue
            code = error_code(headers, body) if status >= 400 else ""
            stats.statuses[(status, code)] += 1
            if bad is not None:
                if (status, code) == (bad.status, bad.code):
                    stats.bad_seen[bad.name] += 1
                else:
                    stats.bad_wrong[(bad.name, status, code)] += 1
            else:
                why = (_check_physics(status, headers, body, entry, tag, etags, stats) if entry is not None
                       else check_answer(kind, status, headers, body, stats, known))
                if why:
                    stats.unexpected[(kind, status, why)] += 1
            if headers.get(b"connection", b"").lower() == b"close":
                writer.close()
                reader = writer = None
                stats.reconnects += 1
    finally:
        if writer is not None:
            writer.close()


def _check_physics(status: int, headers: dict, body: bytes, entry: int, sent: str | None, etags: dict,
                   stats: Stats) -> str | None:
    """A physics answer: 304 for the ETag sent; 200 with a new ETag (first fetch, or a swap) whose
    sha256 is the blob's (``sent``: the If-None-Match sent, if any). Returns why it is wrong, or None."""
    if status == 304:
        stats.etag["304"] += 1
        return None if sent is not None and headers.get(b"etag", b"").decode() in ("", sent) else "304 for another tag"
    if status != 200:
        return error_code(headers, body)
    tag = headers.get(b"etag", b"").decode()
    if sent is not None and tag == sent:
        return "200 for the ETag sent (304 expected)"
    sha = tag.strip('"').rpartition("-")[2]
    if hashlib.sha256(body).hexdigest() != sha:
        return "blob sha256 differs from its ETag"
    etags[entry] = tag
    stats.etag["200 changed" if sent is not None else "200 first"] += 1
    return None



async def _until(done: asyncio.Event, seconds: float) -> bool:
    """Wait ``seconds`` or until ``done`` is set; whether it is set."""
    try:
        await asyncio.wait_for(done.wait(), max(0.0, seconds))
    except asyncio.TimeoutError:
        return False
    return True


async def _swapper(port: int, cfg: Config, dbs: tuple[Database, Database], workers: set[int],
                   done: asyncio.Event, swaps: list[Swap], t_start: float) -> None:
    """Every ``swap_every`` s until ``done``: admin load of the other database, then wait for both workers."""
    current = 0
    auth = {"Authorization": f"Bearer {TOKEN}", "Connection": "close"}
    while not await _until(done, t_start + (len(swaps) + 1) * cfg.swap_every - time.monotonic()):
        target = dbs[1 - current]
        body = json.dumps({"path": target.name, "wait": True}).encode()
        conflicts = 0
        t0 = time.monotonic()
        while True:
            status, _, _ = await _exchange(port, request_bytes("POST", "/v1/admin/databases/load", body, JSON, JSON,
                                                               auth), 300.0)
            if status == 409 and conflicts < 30:  # the target's old environment still drains: retry
                conflicts += 1
                await asyncio.sleep(1.0)
                continue
            break
        load_s = time.monotonic() - t0
        switched: dict[int, float] = {}
        if status == 200:
            deadline = time.monotonic() + SWITCH_BOUND
            while set(switched) < workers and time.monotonic() < deadline:
                info = json.loads(await _get(port, "/v1/info"))
                if info["database"]["version"] == target.version and int(info["pid"]) not in switched:
                    switched[int(info["pid"])] = time.monotonic() - t0
                await asyncio.sleep(0.05)
            current = 1 - current
        ok = set(switched) >= workers
        swaps.append(Swap(t0 - t_start, target.name, status, load_s, max(switched.values()) if ok else None,
                          conflicts, switched))


@dataclass
class Sample:
    """One reading of one process from /proc: sizes in KB."""

    t: float
    pid: int
    rss_kb: int
    anon_kb: int
    file_kb: int
    fds: int
    mdb_maps: int


def read_process(pid: int, t: float) -> Sample | None:
    """RSS, RssAnon, RssFile (KB), open fds and mapped ``data.mdb`` files of ``pid``, or None if it has gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        fds = len(os.listdir(f"/proc/{pid}/fd"))
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return None
    vals = {}
    for line in status.splitlines():
        key, _, rest = line.partition(":")
        if key in ("VmRSS", "RssAnon", "RssFile"):
            vals[key] = int(rest.split()[0])
    mdb = {line.split(None, 5)[-1] for line in maps.splitlines() if line.endswith("/data.mdb")}
    return Sample(t, pid, vals.get("VmRSS", 0), vals.get("RssAnon", 0), vals.get("RssFile", 0), fds, len(mdb))


def process_role(pid: int) -> str:
    """A short name for a server process that is neither the master nor a worker (its command line)."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return "other"
    text = " ".join(c.decode(errors="replace") for c in cmd if c)
    return "resource_tracker" if "resource_tracker" in text else f"other: {text[:40]}"




async def _sampler(master: int, every: float, done: asyncio.Event, samples: list[Sample], t_start: float) -> None:
    """Read every server process from /proc every ``every`` s until ``done``."""
    while True:
        t = time.monotonic() - t_start
        for pid in process_tree(master):
            s = read_process(pid, t)
            if s is not None:
                samples.append(s)
        if await _until(done, every):
            return


# ------------------------------------------------------------------ the report

@dataclass
class PhaseWindow:
    """When a phase ran (seconds from the soak's start) and the requests each worker answered
    after its warm-up (``window_requests``: pid -> count, from /metrics)."""

    phase: Phase
    t0: float
    t1: float
    requests: int
    window_requests: dict


@dataclass
class Memory:
    """One process in one phase: the line fit of RSS against time after the phase's warm-up
    (KB/min), growths over that window (KB: last - first sample; fit: slope x span)."""

    phase: str
    pid: int
    role: str
    samples: int
    rss_first_kb: int
    rss_last_kb: int
    rss_max_kb: int
    slope_kb_min: float
    growth_kb: int
    anon_slope_kb_min: float
    anon_growth_kb: int
    anon_fit_growth_kb: float
    span_min: float
    fds_first: int
    fds_max: int
    fds_last: int
    mdb_maps_max: int
    mdb_maps_last: int
    window_requests: int | None


def memory_of(samples: list[Sample], run: PhaseWindow, roles: dict[int, str]) -> list[Memory]:
    """:class:`Memory` per pid over ``run``'s window (its samples after the warm-up; all of the
    phase's when fewer than 3 are that late)."""
    out = []
    inside = [s for s in samples if run.t0 <= s.t <= run.t1 + 1e-6]
    for pid in sorted({s.pid for s in inside}):
        ss = [s for s in inside if s.pid == pid]
        late = [s for s in ss if s.t >= run.t0 + run.phase.warmup]
        late = late if len(late) >= 3 else ss
        t = np.array([s.t for s in late]) / 60.0
        span = float(np.ptp(t))

        def fit(y):
            return float(np.polyfit(t, y, 1)[0]) if len(late) >= 2 and span > 0 else 0.0
        rss = np.array([s.rss_kb for s in late], dtype=float)
        anon = np.array([s.anon_kb for s in late], dtype=float)
        anon_slope = fit(anon)
        out.append(Memory(run.phase.name, pid, roles.get(pid, "other"), len(late), int(rss[0]), int(rss[-1]),
                          max(s.rss_kb for s in ss), fit(rss), int(rss[-1] - rss[0]), anon_slope,
                          int(anon[-1] - anon[0]), anon_slope * span, span, ss[0].fds, max(s.fds for s in ss),
                          ss[-1].fds, max(s.mdb_maps for s in ss), ss[-1].mdb_maps, run.window_requests.get(pid)))
    return out


@dataclass
class Report:
    """What :func:`run_soak` measured (see the module's docstring)."""

    config: Config
    databases: tuple[Database, Database]
    wall: float
    stats: Stats
    swaps: list[Swap]
    workers: set[int]
    workers_at_end: set[int]
    runs: list[PhaseWindow]
    memory: list[Memory]
    samples: list[Sample]
    load_start: tuple
    load_end: tuple
    load_max: float
    server_log: str
    bad_names: list[str] = field(default_factory=list)

    @property
    def unexpected_5xx(self) -> int:
        return sum(n for (status, _), n in self.stats.statuses.items() if status >= 500)

    @property
    def bad_missing(self) -> list[str]:
        """Faults of the catalogue never answered as expected (or never sent)."""
        return [b for b in self.bad_names if self.stats.bad_seen[b] == 0]


async def _soak(cfg: Config, server: Server, mix: Mix, dbs, workers: set[int]):
    stats, swaps, samples, runs = Stats(), [], [], []
    t_start = time.monotonic()
    known = {d.version for d in dbs}
    rng = random.Random(cfg.seed)
    loads = [os.getloadavg()[0]]
    done = asyncio.Event()

    async def load_watch():
        while not await _until(done, 5.0):
            loads.append(os.getloadavg()[0])

    background = [asyncio.ensure_future(c) for c in (
        _swapper(server.port, cfg, dbs, workers, done, swaps, t_start),
        _sampler(server.proc.pid, cfg.sample_every, done, samples, t_start), load_watch())]
    try:
        for phase in cfg.phases:
            t0, n0 = time.monotonic(), stats.requests
            stop_at = t0 + phase.seconds
            counts: list[dict] = []

            async def after_warmup(at=t0 + phase.warmup):
                await asyncio.sleep(max(0.0, at - time.monotonic()))
                counts.append(await worker_requests(server.port, workers))
            etags: dict = {}  # shared by the connections: an entry's tag is known after one fetch
            await asyncio.gather(after_warmup(), *(
                _connection(server.port, mix, phase, cfg, stats, stop_at, known, random.Random(rng.random()), etags)
                for _ in range(cfg.connections)))
            end = await worker_requests(server.port, workers)
            window = {p: end.get(p, 0) - counts[0].get(p, 0) for p in workers} if counts else {}
            runs.append(PhaseWindow(phase, t0 - t_start, time.monotonic() - t_start, stats.requests - n0, window))
    finally:
        done.set()
        await asyncio.gather(*background)
    await asyncio.sleep(0.5)  # the server closes the client's last connections
    wall = time.monotonic() - t_start
    for pid in process_tree(server.proc.pid):  # a last reading after the load
        s = read_process(pid, wall)
        if s is not None:
            samples.append(s)
    runs[-1].t1 = wall
    return stats, swaps, samples, runs, wall, max(loads)


def run_soak(cfg: Config, base: Path) -> Report:
    """Prepare the databases under ``base``, serve them with 2 workers, run the phases, stop the server."""
    root = base / "dbroot"
    dbs = prepare_databases(root, cfg.limit, cfg.second)
    load_start = os.getloadavg()
    with Server(root / dbs[0].name, root, workers=2, token=TOKEN, env=cfg.server_env) as server:
        grid = int(httpx.get(server.url + "/v1/info").json()["grid"])
        mix = Mix(grid, tuple(sorted(set(dbs[0].entry_ids) & set(dbs[1].entry_ids))))
        workers = asyncio.run(worker_pids(server.port, 2))
        stats, swaps, samples, runs, wall, load_max = asyncio.run(_soak(cfg, server, mix, dbs, workers))
        workers_end = asyncio.run(worker_pids(server.port, 2, bound=20.0))
        roles = {p: process_role(p) for p in {s.pid for s in samples}}
        roles.update({server.proc.pid: "master", **{p: "worker" for p in workers | workers_end}})
        log = server.output()
    memory = [m for run in runs for m in memory_of(samples, run, roles)]
    return Report(cfg, dbs, wall, stats, swaps, workers, workers_end, runs, memory, samples, load_start,
                  os.getloadavg(), load_max, log, [b.name for b in mix.bad])


def _pct(lat: list[float], q: float) -> float:
    return 1e3 * float(np.percentile(np.asarray(lat), q)) if lat else float("nan")


def _la(x) -> str:
    return "/".join(f"{v:.2f}" for v in x)


def format_report(rep: Report) -> str:
    """The report as text (tables)."""
    s, cfg = rep.stats, rep.config
    a, b = rep.databases
    out = [f"soak: {rep.wall:.0f} s, {s.requests} requests ({s.requests / rep.wall:.0f}/s), {cfg.connections} "
           f"connections (reopened every {cfg.reconnect_every} requests), swaps every {cfg.swap_every:g} s; "
           f"databases {a.name} ({len(a.entry_ids)} entries, {a.version[:19]}) and {b.name} ({len(b.entry_ids)} "
           f"entries, {b.version[:19]}); load average at start {_la(rep.load_start)}, at end {_la(rep.load_end)}, "
           f"1-min max {rep.load_max:.2f}"]
    if cfg.server_env:
        out.append(f"  server environment: {cfg.server_env}")
    for run in rep.runs:
        p = run.phase
        out.append(f"  phase {p.name}: {run.t0:.0f}-{run.t1:.0f} s, {run.requests} requests, rate cap "
                   f"{p.rate:g}/s (0: none), warm-up {p.warmup:g} s, weights "
                   + ", ".join(f"{k} {w:g}" for k, w in p.weights.items() if w))
    out += ["", f"{'kind':<20} {'requests':>9} {'p50 ms':>8} {'p99 ms':>8}"]
    for kind in WEIGHTS:
        lat = s.latency.get(kind, [])
        if lat:
            out.append(f"{kind:<20} {len(lat):>9} {_pct(lat, 50):>8.2f} {_pct(lat, 99):>8.2f}")
    out += ["", "answers by status and error code:"]
    out += [f"  {st} {code or '-':<28} {n:>9}" for (st, code), n in sorted(s.statuses.items())]
    out += ["", f"unexpected 5xx: {rep.unexpected_5xx}; unexpected answers: {sum(s.unexpected.values())}"]
    out += [f"  {kind} {st} {why}: {n}" for (kind, st, why), n in sorted(s.unexpected.items())]
    out += [f"bad requests answered as expected: {sum(s.bad_seen.values())} of "
            f"{sum(s.bad_seen.values()) + sum(s.bad_wrong.values())} ({len(rep.bad_names)} faults); never "
            f"answered as expected: {rep.bad_missing or 'none'}"]
    out += [f"  {name}: got {st} {code}: {n}" for (name, st, code), n in sorted(s.bad_wrong.items())]
    out += [f"connection errors: {dict(s.connection_errors) or 'none'}; reconnects on Connection: close: "
            f"{s.reconnects}", f"physics fetches: {dict(s.etag)}; match answers by version: "
            + ", ".join(f"{v[:19]} {n}" for v, n in s.versions.items())]
    out += ["", f"swaps ({len(rep.swaps)}): workers {sorted(rep.workers)}, at the end {sorted(rep.workers_at_end)}"]
    for w in rep.swaps:
        sw = f"{w.switch_seconds:.2f} s" if w.switch_seconds is not None else "NOT BOTH"
        out.append(f"  t={w.at:6.1f} s -> {w.target}: {w.status}, load {w.load_seconds:.2f} s, both workers "
                   f"{sw}, 409 retries {w.conflicts}")
    out += ["", f"memory (/proc every {cfg.sample_every:g} s; line fit per phase after its warm-up; KB):",
            f"{'phase':<8} {'pid':>7} {'role':<16} {'n':>4} {'RSS first':>9} {'last':>7} {'max':>7} "
            f"{'KB/min':>8} {'growth':>7} {'anon KB/min':>11} {'anon growth':>11} {'requests':>8} "
            f"{'fds first/max/last':>18} {'data.mdb maps max/last':>22}"]
    for m in rep.memory:
        req = "" if m.window_requests is None else str(m.window_requests)
        out.append(f"{m.phase:<8} {m.pid:>7} {m.role:<16} {m.samples:>4} {m.rss_first_kb:>9} {m.rss_last_kb:>7} "
                   f"{m.rss_max_kb:>7} {m.slope_kb_min:>8.1f} {m.growth_kb:>7} {m.anon_slope_kb_min:>11.1f} "
                   f"{m.anon_growth_kb:>11} {req:>8} {f'{m.fds_first}/{m.fds_max}/{m.fds_last}':>18} "
                   f"{f'{m.mdb_maps_max}/{m.mdb_maps_last}':>22}")
    step = 60.0 if rep.wall >= 240 else 10.0
    out += ["", f"worker RSS / anonymous RSS (MB) every {step:g} s:"]
    for pid in sorted(rep.workers | rep.workers_at_end):
        ss = [x for x in rep.samples if x.pid == pid]
        marks = [min(ss, key=lambda x, t=t: abs(x.t - t)) for t in np.arange(0.0, rep.wall + 1e-9, step)] if ss else []
        out.append(f"  {pid}: " + " ".join(f"{x.t:.0f}s {x.rss_kb / 1024:.0f}/{x.anon_kb / 1024:.0f}" for x in marks))
    out += ["", f"server log: {rep.server_log.count('Traceback')} tracebacks, {rep.server_log.count('ERROR')} "
                f"ERROR lines"]
    return "\n".join(out)


def _exit_on_sigterm(signum, frame):
    raise SystemExit(128 + signum)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    d, dp = Config(), Config().phases[0]
    ap.add_argument("--seconds", type=float, default=dp.seconds)
    ap.add_argument("--max-requests", type=int, default=dp.max_requests)
    ap.add_argument("--connections", type=int, default=d.connections)
    ap.add_argument("--rate", type=float, default=dp.rate, help="requests/s over all connections (0: unbounded)")
    ap.add_argument("--swap-every", type=float, default=d.swap_every, help="seconds between admin loads")
    ap.add_argument("--sample-every", type=float, default=d.sample_every, help="seconds between /proc readings")
    ap.add_argument("--warmup", type=float, default=dp.warmup, help="seconds left out of the memory line fit")
    ap.add_argument("--limit", type=int, default=d.limit, help="shapes of the second database (built here)")
    ap.add_argument("--second", type=Path, default=None, help="a database to use as the second one instead")
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--arena-max", type=int, default=None, metavar="N",
                    help="serve with MALLOC_ARENA_MAX=N (glibc's arenas; default: glibc's own, 8 per core)")
    ap.add_argument("--weight", action="append", default=[], metavar="KIND=W",
                    help=f"weight of a kind in the mix (default {', '.join(f'{k}={w}' for k, w in WEIGHTS.items())})")
    args = ap.parse_args(argv)
    weights = dict(WEIGHTS)
    for item in args.weight:
        kind, _, w = item.partition("=")
        if kind not in WEIGHTS or not w.replace(".", "", 1).isdigit():
            ap.error(f"--weight {item!r}: give KIND=W with KIND one of {', '.join(WEIGHTS)}")
        weights[kind] = float(w)
    phase = Phase("mixed", args.seconds, weights, args.rate, args.max_requests, args.warmup)
    cfg = Config((phase,), args.connections, d.reconnect_every, args.swap_every, args.sample_every, args.limit,
                 args.second, args.seed, {"MALLOC_ARENA_MAX": str(args.arena_max)} if args.arena_max else {})
    signal.signal(signal.SIGTERM, _exit_on_sigterm)  # a killed run still stops its servers
    with tempfile.TemporaryDirectory(prefix="shapedb-soak-") as tmp:
        rep = run_soak(cfg, Path(tmp))
    print(format_report(rep))
    if rep.server_log.count("Traceback"):
        print("\nserver log (last 8000 characters):\n" + rep.server_log)
    ok = (not rep.unexpected_5xx and not rep.stats.unexpected and not rep.stats.connection_errors
          and not rep.stats.bad_wrong and all(w.switch_seconds is not None for w in rep.swaps))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
