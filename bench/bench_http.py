"""HTTP requests/s per core and p50/p99 of descriptor queries, beside a minimal Starlette app.

Starts ``shapedb serve --db DB --workers N`` and the one-route app of
bench/minimal_app.py under the same uvicorn settings (factory mode, the
default loop and HTTP implementations, the same worker count, log level
``warning``, graceful-shutdown timeout 10 s), both on 127.0.0.1, for each
``--workers`` value. It drives each with the same closed loop: ``C`` keep-alive
connections (``--connections``, default 16 and 64) from a small asyncio
HTTP/1.1 client (raw sockets, much cheaper per request than httpx), each
sending one request, reading the answer, and repeating. The phases:

- ``minimal GET``: ``GET /`` of the minimal app (a 14-byte msgpack body);
- ``minimal POST``: ``POST /`` with the query's body, read and dropped;
- ``match``: ``POST /v1/match`` with a precomputed msgpack descriptor
  (``include_physics=false`` by default; ``--physics`` adds the payload blob);
- ``batch N``: ``POST /v1/match/batch`` with the descriptor N times
  (``--batch``, default 16; 0 leaves it out): requests/s and descriptors/s;
- ``empty`` (``--empty`` only): ``GET /v1/_empty`` of the service
  (``SHAPEDB_BENCH_ROUTES=1``), its own middleware without work.

Each phase runs ``--rounds`` times for ``--seconds`` (a round runs every
phase back to back, so a slow spell of this shared machine weighs on all of
them), after a one-second warm-up. Per phase it prints requests/s (median
over rounds), requests per second per core (requests divided by the CPU
seconds of the server's processes, master and workers, read from /proc: the
figure that does not depend on how many cores the machine lends the server),
p50 and p99 latency (over every request of the rounds), the server's CPU per
request, the client's CPU share (near 100 %: the client, not the server, is
the limit) and the error count; and the load average (``os.getloadavg``) at
the start, during and at the end. With one worker the servers are pinned to
the last CPU and this client to the others (``--no-pin``: not); with two,
nothing is pinned and the client shares the cores with the workers.

Bounded: ``--seconds`` and ``--max-requests`` per phase and round. Not a test.

    .venv/bin/python bench/bench_http.py --db data/tiny
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import importlib.metadata
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import msgpack
import numpy as np

REPO = Path(__file__).resolve().parents[1]

UVICORN_LOG_LEVEL = "warning"
"""The uvicorn log level of both servers (``shapedb serve --log-level``)."""

GRACEFUL_SHUTDOWN = 10
"""``timeout_graceful_shutdown`` of both servers (what ``shapedb serve`` passes to uvicorn)."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def process_tree(pid: int) -> list[int]:
    """``pid`` and its live child processes (the uvicorn workers), from /proc."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # the process has gone
        if int(entry.name) == pid or int(fields[1]) == pid:  # fields[1]: the parent pid
            out.append(int(entry.name))
    return sorted(out)


def server_cpu_seconds(pid: int) -> float:
    """User + system CPU time of ``pid`` and its live child processes (the uvicorn workers), from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for p in process_tree(pid):
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / tick  # utime, stime
    return total


def loaded_libraries(pid: int, names: tuple[str, ...] = ("uvloop", "httptools")) -> set[str]:
    """Which of ``names`` have a shared object mapped in process ``pid`` (/proc/PID/maps)."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return set()
    return {n for n in names if f"/{n}/" in maps}


def request_bytes(method: str, path: str, body: bytes = b"", ctype: str = "application/msgpack",
                  accept: str = "application/msgpack", headers: dict[str, str] | None = None) -> bytes:
    """One HTTP/1.1 request as bytes (keep-alive unless ``headers`` says ``Connection: close``)."""
    head = f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept: {accept}\r\n"
    for k, v in (headers or {}).items():
        head += f"{k}: {v}\r\n"
    if body or method in ("POST", "PUT"):
        head += f"Content-Type: {ctype}\r\nContent-Length: {len(body)}\r\n"
    return head.encode() + b"\r\n" + body


async def read_response(reader: asyncio.StreamReader) -> tuple[int, dict[bytes, bytes], bytes]:
    """(status, headers with lower-case names, body) of one HTTP/1.1 response with a Content-Length
    (or none: no body, as a 304). Raises ValueError on a chunked response (the service never sends one)."""
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.split(b"\r\n")
    status = int(lines[0].split()[1])
    headers = {}
    for line in lines[1:]:
        name, sep, value = line.partition(b":")
        if sep:
            headers[name.strip().lower()] = value.strip()
    if b"transfer-encoding" in headers:
        raise ValueError(f"unexpected Transfer-Encoding {headers[b'transfer-encoding']!r}")
    length = int(headers.get(b"content-length", b"0"))
    body = await reader.readexactly(length) if length else b""
    return status, headers, body


@dataclass
class PhaseRun:
    """One phase of one round: ``latencies`` in seconds (list of float), CPU in seconds."""

    requests: int
    wall: float
    server_cpu: float
    client_cpu: float
    errors: int
    latencies: list[float] = field(repr=False)

    @property
    def rps(self) -> float:
        return self.requests / self.wall


async def drive(port: int, raw: bytes, seconds: float, concurrency: int, max_requests: int) -> PhaseRun:
    """Closed loop: each of ``concurrency`` connections sends ``raw``, reads the answer, repeats
    (until ``seconds`` have passed or ``max_requests`` were answered). A non-200 answer is an error."""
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
                status, _, _ = await read_response(reader)
                lat.append(time.perf_counter() - t0)
                if status != 200:
                    errors += 1
        finally:
            writer.close()

    c0 = time.process_time()
    t0 = time.perf_counter()
    await asyncio.gather(*(conn() for _ in range(concurrency)))
    wall = time.perf_counter() - t0
    return PhaseRun(len(lat), wall, 0.0, time.process_time() - c0, errors, lat)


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


class Served:
    """A server in its own session on 127.0.0.1 (``cmd`` gets ``--port``), ready when ``ready_path`` answers 200."""

    def __init__(self, name: str, cmd: list[str], env: dict, ready_path: str, pin_cpu: int | None):
        self.name = name
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        preexec = (lambda: os.sched_setaffinity(0, {pin_cpu})) if pin_cpu is not None else None
        self.proc = subprocess.Popen([*cmd, "--port", str(self.port)], env=env, cwd=REPO, start_new_session=True,
                                     preexec_fn=preexec)
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(self.url + ready_path, timeout=2).status_code == 200:
                    return
            if self.proc.poll() is not None:
                raise SystemExit(f"{name} exited with {self.proc.returncode}")
            time.sleep(0.2)
        self.stop()
        raise SystemExit(f"{name} not ready within 300 s")

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)  # its own session: the master and its workers
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)


def uvicorn_args(workers: int) -> list[str]:
    """The uvicorn options both servers share: what ``shapedb serve`` passes to ``uvicorn.run``
    (factory mode; loop and HTTP implementation left at ``auto``)."""
    return ["--host", "127.0.0.1", "--workers", str(workers), "--log-level", UVICORN_LOG_LEVEL,
            "--timeout-graceful-shutdown", str(GRACEFUL_SHUTDOWN)]


def start_servers(db: str, workers: int, args, pin_cpu: int | None) -> tuple[Served, Served]:
    """``shapedb serve`` and the minimal app (bench/minimal_app.py), both with ``workers`` workers."""
    env = dict(os.environ, SHAPEDB_LOG_LEVEL="WARNING",
               SHAPEDB_FAST_PATH="false" if args.python_path else "true",
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    if args.empty:
        env["SHAPEDB_BENCH_ROUTES"] = "1"
    env.pop("SHAPEDB_DB_ROOT", None)
    env.pop("SHAPEDB_ADMIN_TOKEN", None)
    service = Served("shapedb serve", [sys.executable, "-m", "shapedb.cli", "serve", "--db", db, "--host",
                                       "127.0.0.1", "--workers", str(workers), "--log-level", UVICORN_LOG_LEVEL],
                     env, "/readyz", pin_cpu)
    try:
        minimal = Served("minimal app", [sys.executable, "-m", "uvicorn", "--factory", "bench.minimal_app:create_app",
                                         *uvicorn_args(workers)], env, "/", pin_cpu)
    except BaseException:
        service.stop()
        raise
    return service, minimal


def percentile_ms(lat: list[float], q: float) -> float:
    return 1e3 * float(np.percentile(np.asarray(lat), q))


def loadavg_text(la: tuple[float, float, float]) -> str:
    return "/".join(f"{x:.2f}" for x in la)


def run_stage(db: str, workers: int, args, results: dict, loads: list[float]) -> None:
    """Every phase at every connection count with ``workers`` workers; PhaseRuns appended to
    ``results[(workers, connections, phase)]``, the 1-minute load average of each phase to ``loads``."""
    cpus = sorted(os.sched_getaffinity(0))
    pin = args.pin and workers == 1 and len(cpus) >= 2
    os.sched_setaffinity(0, cpus[:-1] if pin else cpus)  # one core each: the two never compete
    try:
        service, minimal = start_servers(db, workers, args, cpus[-1] if pin else None)
        try:
            _measure(service, minimal, workers, args, results, loads, pin)
        finally:
            service.stop()
            minimal.stop()
    finally:
        os.sched_setaffinity(0, cpus)


def _measure(service: Served, minimal: Served, workers: int, args, results: dict, loads: list[float],
             pin: bool) -> None:
    info = httpx.get(service.url + "/v1/info").json()
    body = query_body(info["grid"], args.physics, args.kind)
    check = httpx.post(service.url + "/v1/match", content=body, headers={"Content-Type": "application/msgpack"})
    if check.status_code != 200:
        raise SystemExit(f"the query is refused: {check.status_code} {check.text[:300]}")
    phases: dict[str, tuple[Served, bytes]] = {
        "minimal GET": (minimal, request_bytes("GET", "/")),
        "minimal POST": (minimal, request_bytes("POST", "/", body)),
        "match": (service, request_bytes("POST", "/v1/match", body))}
    if args.batch:
        phases[f"batch {args.batch}"] = (service, request_bytes("POST", "/v1/match/batch", msgpack.packb(
            {"queries": [query(info["grid"], args.physics, args.kind)] * args.batch}, use_bin_type=True)))
    if args.empty:
        phases["empty"] = (service, request_bytes("GET", "/v1/_empty"))
    libs = {s.name: sorted(set.union(*(loaded_libraries(p) for p in process_tree(s.proc.pid))))
            for s in (service, minimal)}
    placing = (f"servers pinned to CPU {min(os.sched_getaffinity(service.proc.pid))}, client to the others"
               if pin else "nothing pinned")
    mapped = "; ".join(f"{k}: {', '.join(v) or 'neither'}" for k, v in libs.items())
    print(f"\nworkers {workers}: database {info['database']['name']} ({info['entries']} entries), "
          f"query body {len(body)} B, kind {args.kind}, physics {'on' if args.physics else 'off'}, "
          f"{'Python' if args.python_path else 'compiled'} match path; {placing}; "
          f"mapped in the server processes: {mapped}", flush=True)
    for conns in args.connections:  # warm-up
        for srv, raw in phases.values():
            asyncio.run(drive(srv.port, raw, 1.0, conns, args.max_requests))
    for r in range(args.rounds):
        for conns in args.connections:
            for name, (srv, raw) in phases.items():
                loads.append(os.getloadavg()[0])
                cpu0 = server_cpu_seconds(srv.proc.pid)
                run = asyncio.run(drive(srv.port, raw, args.seconds, conns, args.max_requests))
                run.server_cpu = server_cpu_seconds(srv.proc.pid) - cpu0
                results.setdefault((workers, conns, name), []).append(run)
        print(f"  round {r + 1}/{args.rounds} done, load average {loadavg_text(os.getloadavg())}", flush=True)


def print_table(results: dict, batch: int) -> None:
    """One row per (workers, connections, phase): medians over rounds, latencies over all requests."""
    head = (f"{'workers':>7} {'conns':>5}  {'phase':<13} {'req/s':>8} {'req/s/core':>10} {'p50 ms':>7} "
            f"{'p99 ms':>7} {'server CPU':>10} {'client CPU':>10} {'errors':>6}  descriptors/s (per core)")
    print("\n" + head + "\n" + "-" * len(head))
    for (workers, conns, name), runs in results.items():
        rps = float(np.median([r.rps for r in runs]))
        n = sum(r.requests for r in runs)
        per_core = n / max(sum(r.server_cpu for r in runs), 1e-9)
        lat = [x for r in runs for x in r.latencies]
        cpu_us = 1e6 * sum(r.server_cpu for r in runs) / max(n, 1)
        client = 100 * sum(r.client_cpu for r in runs) / sum(r.wall for r in runs)
        extra = f"  {batch * rps:,.0f} ({batch * per_core:,.0f})" if name.startswith("batch") else ""
        print(f"{workers:>7} {conns:>5}  {name:<13} {rps:>8,.0f} {per_core:>10,.0f} {percentile_ms(lat, 50):>7.2f} "
              f"{percentile_ms(lat, 99):>7.2f} {cpu_us:>7.0f} µs {client:>9.0f}% "
              f"{sum(r.errors for r in runs):>6}{extra}")


def _exit_on_sigterm(signum, frame):
    raise SystemExit(128 + signum)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", default=None, help="database directory (default: the tests' tiny database)")
    ap.add_argument("--seconds", type=float, default=3.0, help="per phase and round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--connections", type=int, nargs="+", default=[16, 64], help="keep-alive connections")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="uvicorn workers of both servers")
    ap.add_argument("--max-requests", type=int, default=500_000, help="per phase and round")
    ap.add_argument("--physics", action="store_true", help="include the physics blob in match responses")
    ap.add_argument("--no-pin", dest="pin", action="store_false",
                    help="do not pin the servers (1 worker) to the last CPU and this client to the others")
    ap.add_argument("--batch", type=int, default=16, metavar="N",
                    help="descriptors per POST /v1/match/batch (0: no batch phase)")
    ap.add_argument("--empty", action="store_true",
                    help="add GET /v1/_empty of the service (SHAPEDB_BENCH_ROUTES=1)")
    ap.add_argument("--python-path", action="store_true",
                    help="serve with SHAPEDB_FAST_PATH=false: every match through the Python path")
    ap.add_argument("--kind", default="improved_voxel", choices=["moment", "voxel", "improved_voxel"],
                    help="descriptor kind of the query (moment: a cheap search)")
    args = ap.parse_args(argv)
    if args.db is None:
        sys.path.insert(0, str(REPO))
        from tests.tinydb import tiny_db_path

        args.db = tiny_db_path()
    signal.signal(signal.SIGTERM, _exit_on_sigterm)  # a killed run still stops its servers
    start_load = os.getloadavg()
    versions = ", ".join(f"{p} {importlib.metadata.version(p)}"
                         for p in ("uvicorn", "uvloop", "httptools", "starlette", "fastapi"))
    print(f"bench_http: {args.db}; cpus {os.cpu_count()}; {versions}; both servers: uvicorn factory mode, "
          f"loop and http auto, log level {UVICORN_LOG_LEVEL}, graceful shutdown {GRACEFUL_SHUTDOWN} s, "
          f"workers {' and '.join(map(str, args.workers))}; {args.rounds} rounds of {args.seconds:g} s per "
          f"phase; load average at start {loadavg_text(start_load)}", flush=True)
    results: dict = {}
    loads: list[float] = []
    for workers in args.workers:
        run_stage(args.db, workers, args, results, loads)
    print_table(results, args.batch)
    end = os.getloadavg()
    print(f"\nreq/s/core: requests per CPU second of the server's processes (master and workers, /proc); "
          f"server CPU: per request; client CPU: this load generator's share of one core.\n"
          f"load average (1 min): {min(loads):.2f}-{max(loads):.2f} over the phases; "
          f"at start {loadavg_text(start_load)}, at end {loadavg_text(end)} (1/5/15 min)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
