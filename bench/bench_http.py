"""HTTP throughput and latency of descriptor queries vs an empty endpoint of the same app.

Starts ``shapedb serve`` (uvicorn) on 127.0.0.1 with the bench-only routes
``/v1/_empty`` enabled (``SHAPEDB_BENCH_ROUTES=1``: same app, same
middleware, no work): ``GET /v1/_empty``, an empty endpoint, and
``POST /v1/_empty`` with the query's body, read and dropped (the cost of
carrying the query, which a descriptor query cannot avoid). Both are in
their own router (service/routers/bench.py), which the setting includes
ahead of /v1/match: routing is linear, its cost grows with a route's
position, and the baseline must not be routed at more cost than the query.
It drives the three with the same closed-loop
load: ``--concurrency`` keep-alive connections from a small asyncio HTTP/1.1
client (raw sockets, much cheaper per request than httpx, so that the client
is not what is measured), after a one-second warm-up each, in ``--rounds``
rounds that run the three phases back to back for ``--seconds`` each (a slow
spell of the machine then weighs on all three; each ratio is taken within a
round and its median over rounds reported, with its range).
The query is a precomputed msgpack descriptor (``include_physics=false`` by
default: the search path; ``--physics`` adds the payload blob).

``--batch N`` adds a phase posting the query N times in one
``/v1/match/batch`` request. ``--python-path`` serves with ``SHAPEDB_FAST_PATH=false`` (every match
through the Python path, for comparison).

Prints requests/s, p50 and p99 latency of each (medians over rounds), and
the ratios of match to both baselines (the headline ratio is the one against
``GET /v1/_empty``). Bounded: ``--seconds`` and ``--max-requests`` per phase and
round. Not a test.

    .venv/bin/python bench/bench_http.py --db data/tiny
"""

from __future__ import annotations

import argparse
import asyncio
import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import msgpack
import numpy as np

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def server_cpu_seconds(pid: int) -> float:
    """User + system CPU time of ``pid`` and its live child processes (the uvicorn workers), from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # the process has gone
        if int(entry.name) == pid or int(fields[1]) == pid:  # fields[1]: the parent pid
            total += (int(fields[11]) + int(fields[12])) / tick  # utime, stime
    return total


def request_bytes(method: str, path: str, body: bytes = b"", ctype: str = "application/msgpack") -> bytes:
    head = f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept: application/msgpack\r\n"
    if body:
        head += f"Content-Type: {ctype}\r\nContent-Length: {len(body)}\r\n"
    return head.encode() + b"\r\n" + body


async def read_response(reader: asyncio.StreamReader) -> int:
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.split(b"\r\n")
    status = int(lines[0].split()[1])
    length = 0
    for line in lines[1:]:
        if line[:15].lower() == b"content-length:":
            length = int(line[15:])
    if length:
        await reader.readexactly(length)
    return status


async def drive(port: int, raw: bytes, seconds: float, concurrency: int, max_requests: int):
    """Closed loop: each connection sends one request, waits for the answer, repeats."""
    lat: list[float] = []
    errors = 0
    stop_at = time.perf_counter() + seconds

    async def conn():
        nonlocal errors
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        try:
            while time.perf_counter() < stop_at and len(lat) < max_requests:
                t0 = time.perf_counter()
                writer.write(raw)
                status = await read_response(reader)
                lat.append(time.perf_counter() - t0)
                if status != 200:
                    errors += 1
        finally:
            writer.close()

    t0 = time.perf_counter()
    await asyncio.gather(*(conn() for _ in range(concurrency)))
    wall = time.perf_counter() - t0
    a = np.array(lat)
    return {"requests": len(lat), "rps": len(lat) / wall, "p50_ms": 1e3 * float(np.percentile(a, 50)),
            "p99_ms": 1e3 * float(np.percentile(a, 99)), "errors": errors}


def query(grid: int, physics: bool, kind: str) -> dict:
    """The benchmark's query: the descriptor of a 2 x 1.1 x 0.6 box (4 admissible frames)."""
    import trimesh

    from shapedb.geometry import describe
    from shapedb.wire import descriptor_to_wire

    m = trimesh.creation.box((2.0, 1.1, 0.6))
    d = describe(np.asarray(m.vertices), np.asarray(m.faces), grid=grid, kind=kind)
    return {"descriptor": descriptor_to_wire(d, True), "include_physics": physics}


def query_body(grid: int, physics: bool, kind: str) -> bytes:
    return msgpack.packb(query(grid, physics, kind), use_bin_type=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", default=None, help="database directory (default: the tests' tiny database)")
    ap.add_argument("--seconds", type=float, default=2.0, help="per phase and round")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--concurrency", type=int, default=16)
    ap.add_argument("--max-requests", type=int, default=500_000)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--physics", action="store_true", help="include the physics blob in match responses")
    ap.add_argument("--no-pin", dest="pin", action="store_false",
                    help="do not pin the server (1 worker) to the last CPU and this load generator to the others")
    ap.add_argument("--batch", type=int, default=0, metavar="N",
                    help="add a phase: the query N times in one POST /v1/match/batch")
    ap.add_argument("--python-path", action="store_true",
                    help="serve with SHAPEDB_FAST_PATH=false: every match through the Python path")
    ap.add_argument("--kind", default="improved_voxel", choices=["moment", "voxel", "improved_voxel"],
                    help="descriptor kind of the query (moment: a cheap search, isolates the HTTP layer)")
    args = ap.parse_args(argv)
    if args.db is None:
        sys.path.insert(0, str(REPO))
        from tests.tinydb import tiny_db_path

        args.db = tiny_db_path()

    port = free_port()
    env = dict(os.environ, SHAPEDB_BENCH_ROUTES="1", SHAPEDB_LOG_LEVEL="WARNING")
    env["SHAPEDB_FAST_PATH"] = "false" if args.python_path else "true"
    env.pop("SHAPEDB_DB_ROOT", None)
    env.pop("SHAPEDB_ADMIN_TOKEN", None)
    cpus = sorted(os.sched_getaffinity(0))
    pin = args.pin and args.workers == 1 and len(cpus) >= 2
    if pin:  # one core each: no migrations, and the two never compete for a core
        os.sched_setaffinity(0, cpus[:-1])
    proc = subprocess.Popen([sys.executable, "-m", "shapedb.cli", "serve", "--db", args.db, "--port", str(port),
                             "--workers", str(args.workers), "--log-level", "warning"], env=env, cwd=REPO,
                            preexec_fn=(lambda: os.sched_setaffinity(0, cpus[-1:])) if pin else None)
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            try:
                if httpx.get(url + "/readyz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if proc.poll() is not None:
                raise SystemExit(f"server exited with {proc.returncode}")
            time.sleep(0.2)
        info = httpx.get(url + "/v1/info").json()
        body = query_body(info["grid"], args.physics, args.kind)
        check = httpx.post(url + "/v1/match", content=body, headers={"Content-Type": "application/msgpack"})
        assert check.status_code == 200, check.text
        phases = {"empty": request_bytes("GET", "/v1/_empty"),
                  "body": request_bytes("POST", "/v1/_empty", body),
                  "match": request_bytes("POST", "/v1/match", body)}
        if args.batch:  # the same query args.batch times in one POST /v1/match/batch
            phases["batch"] = request_bytes("POST", "/v1/match/batch", msgpack.packb(
                {"queries": [query(info["grid"], args.physics, args.kind)] * args.batch}, use_bin_type=True))
        print(f"database {info['database']['name']} ({info['entries']} entries), workers {args.workers}, "
              f"concurrency {args.concurrency}, {args.rounds} rounds of {args.seconds:.0f} s per phase, "
              f"cpus {os.cpu_count()}"
              f"{' (server pinned to one, load generator to the rest)' if pin else ''}, "
              f"kind {args.kind}, physics {'on' if args.physics else 'off'}, query body {len(body)} B, "
              f"{'Python' if args.python_path else 'compiled'} match path")
        for raw in phases.values():  # warm-up
            asyncio.run(drive(port, raw, 1.0, args.concurrency, args.max_requests))
        # Rounds, each running the three phases back to back: a slow spell of
        # this shared machine then weighs on all three, and the ratio is taken
        # within each round (its median reported), not across minutes.
        rounds = {name: [] for name in phases}
        for _ in range(args.rounds):
            for name, raw in phases.items():
                cpu0 = server_cpu_seconds(proc.pid)
                r = asyncio.run(drive(port, raw, args.seconds, args.concurrency, args.max_requests))
                r["cpu_us"] = 1e6 * (server_cpu_seconds(proc.pid) - cpu0) / max(r["requests"], 1)
                rounds[name].append(r)
        for name, rs in rounds.items():
            med = lambda key: float(np.median([r[key] for r in rs]))  # noqa: E731
            print(f"{name:>6}: {med('rps'):8.0f} req/s  p50 {med('p50_ms'):6.2f} ms  p99 {med('p99_ms'):6.2f} ms  "
                  f"server CPU {med('cpu_us'):5.0f} µs/request  (medians of {len(rs)} rounds; "
                  f"{sum(r['requests'] for r in rs)} requests, {sum(r['errors'] for r in rs)} errors)")

        def ratio(a, b, key="rps"):
            per_round = [ra[key] / rb[key] for ra, rb in zip(rounds[a], rounds[b])]
            return float(np.median(per_round)), min(per_round), max(per_round)

        for label, (a, b, key) in {"match/empty throughput": ("match", "empty", "rps"),
                                   "match/body throughput (same body, dropped)": ("match", "body", "rps"),
                                   "server CPU empty/match": ("empty", "match", "cpu_us"),
                                   "server CPU body/match": ("body", "match", "cpu_us")}.items():
            med, lo, hi = ratio(a, b, key)
            target = " (target >= 0.80)" if label.startswith("match/empty") else ""
            print(f" ratio {label} = {med:.2f}{target}, rounds {lo:.2f}..{hi:.2f}")
        if args.batch:
            med, lo, hi = ratio("batch", "match")
            print(f" batch of {args.batch}: {args.batch * med:.2f} queries per single-query request time "
                  f"(rounds {args.batch * lo:.2f}..{args.batch * hi:.2f})")
    finally:
        proc.terminate()
        proc.wait(30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
