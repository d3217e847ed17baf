"""Replicas behind a reverse proxy: a closed-loop load through it, and rolling database loads meanwhile.

Starts ``--replicas`` N ``shapedb serve`` processes (``--workers 1`` each, on
free ports of 127.0.0.1), each with its own database root in a temporary
directory holding its own copies of the two databases (staged by
docker/stage-db.sh and started by docker/replica-start.sh, as in
docker/compose.replicas.yaml: a root's pointer file belongs to one server),
and the proxy (``--proxy nginx`` or ``haproxy``) with the configuration
rendered from docker/nginx.conf.in or docker/haproxy.cfg.in by
docker/render-proxy.py, ports filled in; nginx runs in the foreground with its
own prefix, pid file and logs in the temporary directory, not the system
service. The databases: A, the tests' tiny database (``tests/tinydb.py``), and
B, ``--second DIR`` or else the first ``--second-limit`` shapes of the tiny
preset built into the temporary directory (``shapedb build --preset tiny
--limit N --name tiny-N``; another manifest checksum: a copy of A would have
A's).

The load: ``--concurrency`` keep-alive connections from a small asyncio
HTTP/1.1 client, each sending one request, reading the answer and repeating:
a precomputed msgpack descriptor query without physics (half of the
requests), the same with the physics inline (a quarter) and
``GET /v1/entries/{id}/physics`` of an entry both databases hold (a
quarter), msgpack answers. ``--rounds`` rounds, after a one-second warm-up,
each running three phases of ``--seconds`` back to back (a slow spell of
this shared machine then weighs on all three; each ratio is taken within a
round, its median over rounds reported with its range):

- ``direct``: straight to replica 1, no proxy (the baseline of the proxy's
  cost);
- ``proxy``: through the proxy, nothing else happening (the baseline of the
  rolls);
- ``rolls``: through the proxy while ``shapedb load X --url R1 --url R2 ...``
  (the real command, a subprocess) runs ``--rolls`` times, evenly spaced in
  the phase, to B, A, B, ... over the whole run.

Then one more phase (``--no-kill``: not): ``kill``, through the proxy, the
last replica killed (SIGKILL) a third into it; it is then started again on its
port and root (docker/replica-start.sh: it serves the database it was rolled
to).

Prints per phase (over every round) the requests, requests/s, p50 and p99 latency, the failures
by type (a status other than 200 with its error code, a connection error, a
timeout), the database versions the match answers named; the time of each
rolling load (the command's wall time, and per replica its load and
confirmation); the ratios proxy/direct and rolls/proxy; the load average at
the start and the end. Bounded: ``--seconds`` and ``--max-requests`` per
phase and round; every process it starts is stopped at the end. Not a test
(tests/service/test_replicas.py runs a short version with checks).

    .venv/bin/python bench/bench_replicas.py [--replicas 2] [--proxy nginx|haproxy] [--rounds 3] [--seconds 6]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import shutil
import signal
import socket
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
DOCKER = REPO / "docker"
TOKEN = "bench-replicas-admin-token-0123"
START_TIMEOUT = 120.0
#: Seconds a request may take before it counts as a ``timeout`` failure.
REQUEST_TIMEOUT = 30.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, proc: subprocess.Popen, what: str, timeout: float = START_TIMEOUT) -> None:
    """Until ``GET url`` answers 200; raises RuntimeError if ``proc`` exits or ``timeout`` passes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"{what} exited with {proc.returncode}")
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(url, timeout=2.0).status_code == 200:
                return
        time.sleep(0.1)
    raise RuntimeError(f"{what} not ready within {timeout:.0f} s ({url})")


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGTERM) -> None:
    """Signal ``proc``'s process group (its own session), then SIGKILL it after 20 s."""
    if proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, sig)
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)


def stage(src: Path, dst: Path) -> None:
    """Copy the database ``src`` to ``dst`` with docker/stage-db.sh (the compose layout's step)."""
    subprocess.run(["sh", str(DOCKER / "stage-db.sh"), str(src), str(dst)], check=True, stdout=subprocess.DEVNULL)


class Replica:
    """One ``shapedb serve`` (docker/replica-start.sh) on 127.0.0.1, its own root ``root``.

    ``databases``: ``{name: source directory}`` staged into the root; the first is served
    at the first start (a restart serves what the root's pointer file names)."""

    def __init__(self, root: Path, databases: dict[str, Path], log: Path, workers: int = 1):
        root.mkdir(parents=True, exist_ok=True)
        (self.first, self.first_src), *rest = databases.items()
        for name, src in rest:
            stage(src, root / name)
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.root, self.log, self.workers = root, log, workers
        self.proc: subprocess.Popen | None = None
        self.start()

    def start(self) -> None:
        """Start (or start again, on the same port) and wait until ``/readyz`` answers 200."""
        env = dict(os.environ, SHAPEDB_DB_ROOT=str(self.root), SHAPEDB_ADMIN_TOKEN=TOKEN,
                   SHAPEDB_LOG_LEVEL="WARNING",
                   PATH=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]),
                   PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
        with open(self.log, "ab") as out:
            self.proc = subprocess.Popen(
                ["sh", str(DOCKER / "replica-start.sh"), str(self.first_src), self.first, "--host", "127.0.0.1",
                 "--port", str(self.port), "--workers", str(self.workers), "--log-level", "warning"],
                env=env, cwd=str(REPO), stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            wait_http(self.url + "/readyz", self.proc, f"replica on port {self.port} (log {self.log})")
        except BaseException:
            self.stop()
            raise

    def readyz(self) -> dict:
        return httpx.get(self.url + "/readyz", timeout=10.0).json()

    def kill(self) -> None:
        """SIGKILL the replica's process group (a crash: no graceful shutdown)."""
        stop_process(self.proc, signal.SIGKILL)

    def stop(self) -> None:
        if self.proc is not None:
            stop_process(self.proc)


def proxy_binary(kind: str) -> str | None:
    """The path of ``nginx`` or ``haproxy`` (on PATH, or in /usr/sbin where Debian puts them), or None."""
    found = shutil.which(kind)
    if found is None and os.access(f"/usr/sbin/{kind}", os.X_OK):
        found = f"/usr/sbin/{kind}"
    return found


def proxy_version(kind: str) -> str:
    done = subprocess.run([proxy_binary(kind) or kind, "-v"], capture_output=True, text=True)
    return (done.stderr or done.stdout).splitlines()[0].strip()


class Proxy:
    """nginx or HAProxy on 127.0.0.1 in front of ``servers`` (``host:port``), its configuration
    rendered by docker/render-proxy.py into ``prefix``, run in the foreground."""

    def __init__(self, kind: str, servers: list[str], prefix: Path):
        binary = proxy_binary(kind)
        if binary is None:
            raise RuntimeError(f"{kind} is not installed (tests/install-test-tools.sh installs it)")
        prefix.mkdir(parents=True, exist_ok=True)
        prefix.chmod(0o755)  # nginx's workers (user nobody when started as root) use its temporary dirs
        self.kind = kind
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.prefix = prefix
        self.config = prefix / ("nginx.conf" if kind == "nginx" else "haproxy.cfg")
        self.log = prefix / "proxy.log"
        cmd = [sys.executable, str(DOCKER / "render-proxy.py"), kind, "--listen", f"127.0.0.1:{self.port}"]
        for s in servers:
            cmd += ["--server", s]
        if kind == "nginx":
            cmd += ["--prefix", str(prefix), "--error-log", str(self.log)]
        self.config.write_text(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        if kind == "nginx":
            run = [binary, "-e", str(self.log), "-p", str(prefix), "-c", str(self.config)]
        else:
            run = [binary, "-db", "-f", str(self.config)]
        check = subprocess.run(run[:-2] + ["-t" if kind == "nginx" else "-c"] + run[-2:], capture_output=True,
                               text=True)
        if check.returncode != 0:
            raise RuntimeError(f"{kind} refuses {self.config}:\n{check.stdout}{check.stderr}")
        with open(prefix / "proxy.out", "wb") as out:
            self.proc = subprocess.Popen(run, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            wait_http(self.url + "/readyz", self.proc, f"{kind} on port {self.port} (log {self.log})", 30.0)
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        # nginx: SIGQUIT is its graceful stop; HAProxy (-db): SIGUSR1 is its soft stop.
        stop_process(self.proc, signal.SIGQUIT if self.kind == "nginx" else signal.SIGUSR1)


class Fleet:
    """N replicas (own roots under ``base``, the same ``databases`` staged in each) and a proxy."""

    def __init__(self, base: Path, databases: dict[str, Path], replicas: int = 2, proxy: str = "nginx"):
        # nginx's workers (user nobody when it starts as root) spool large answers into the
        # prefix's temporary directories: they must be able to enter ``base``.
        base.chmod(0o755)
        self.replicas: list[Replica] = []
        self.proxy: Proxy | None = None
        try:
            for i in range(replicas):
                self.replicas.append(Replica(base / f"replica-{i + 1}", databases, base / f"replica-{i + 1}.log"))
            self.proxy = Proxy(proxy, [f"127.0.0.1:{r.port}" for r in self.replicas], base / "proxy")
        except BaseException:
            self.stop()
            raise

    @property
    def urls(self) -> list[str]:
        return [r.url for r in self.replicas]

    def stop(self) -> None:
        if self.proxy is not None:
            self.proxy.stop()
        for r in self.replicas:
            r.stop()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


# ---------------------------------------------------------------- the load

def box_query(grid: int, physics: bool) -> dict:
    """A precomputed descriptor query: the improved-voxel descriptor of a 2 x 1.1 x 0.6 box."""
    import trimesh

    from shapedb.geometry import describe
    from shapedb.wire import descriptor_to_wire

    m = trimesh.creation.box((2.0, 1.1, 0.6))
    d = describe(np.asarray(m.vertices), np.asarray(m.faces), grid=grid)
    return {"descriptor": descriptor_to_wire(d, True), "include_physics": physics}


def request_bytes(method: str, path: str, body: bytes = b"") -> bytes:
    head = f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept: application/msgpack\r\n"
    if body:
        head += f"Content-Type: application/msgpack\r\nContent-Length: {len(body)}\r\n"
    return head.encode() + b"\r\n" + body


def workload(grid: int, entry_ids: list[int]) -> list[tuple[str, bytes]]:
    """The requests one connection cycles through: ``(kind, raw HTTP/1.1 request)``; half are
    descriptor queries without physics, a quarter with physics, a quarter physics fetches of
    ``entry_ids`` (entries of every database served)."""
    plain = msgpack.packb(box_query(grid, False), use_bin_type=True)
    full = msgpack.packb(box_query(grid, True), use_bin_type=True)
    out = []
    for entry in entry_ids:
        out += [("match", request_bytes("POST", "/v1/match", plain)),
                ("match+physics", request_bytes("POST", "/v1/match", full)),
                ("match", request_bytes("POST", "/v1/match", plain)),
                ("physics", request_bytes("GET", f"/v1/entries/{entry}/physics"))]
    return out


async def read_answer(reader: asyncio.StreamReader) -> tuple[int, dict, bytes]:
    """(status, lower-cased headers, body) of one HTTP/1.1 response (Content-Length or chunked)."""
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split()[1])
    headers = {}
    for line in lines[1:]:
        if ":" in line:
            k, v = line.split(":", 1)
            headers[k.strip().lower()] = v.strip()
    if headers.get("transfer-encoding", "").lower() == "chunked":
        body = bytearray()
        while True:
            size = int((await reader.readuntil(b"\r\n")).split(b";")[0], 16)
            chunk = await reader.readexactly(size + 2)
            if size == 0:
                break
            body += chunk[:-2]
        return status, headers, bytes(body)
    return status, headers, await reader.readexactly(int(headers.get("content-length", "0")))


def failure_kind(status: int, body: bytes) -> str:
    """``status N code`` of an error answer (the typed error's code when the body has one)."""
    code = None
    with contextlib.suppress(Exception):
        code = msgpack.unpackb(body)["error"]["code"]
    if code is None:
        with contextlib.suppress(Exception):
            code = json.loads(body)["error"]["code"]
    return f"status {status} {code or '(no typed error)'}"


@dataclass
class LoadResult:
    """What a closed-loop load saw: latencies (s) per request kind, failures by type
    (``"kind: why"``), the database versions named by the match answers, reconnections the
    server asked for (``Connection: close``) and requests replayed (sent again, once, on a new
    connection after a reused one closed before any byte of an answer)."""

    seconds: float = 0.0
    latencies: dict = field(default_factory=dict)
    failures: dict = field(default_factory=dict)
    versions: dict = field(default_factory=dict)
    reconnects: int = 0
    replayed: int = 0

    @property
    def requests(self) -> int:
        return sum(len(v) for v in self.latencies.values()) + sum(self.failures.values())

    def add(self, other: LoadResult) -> None:
        """Add ``other``'s requests, failures, versions and time to this one."""
        self.seconds += other.seconds
        self.reconnects += other.reconnects
        self.replayed += other.replayed
        for name in ("latencies", "failures", "versions"):
            mine = getattr(self, name)
            for k, v in getattr(other, name).items():
                mine[k] = mine.get(k, 0 if isinstance(v, int) else []) + v

    @property
    def rps(self) -> float:
        return self.requests / self.seconds if self.seconds else float("nan")

    @property
    def failed(self) -> int:
        return sum(self.failures.values())

    def percentile(self, q: float) -> float:
        every = [x for v in self.latencies.values() for x in v]
        return 1e3 * float(np.percentile(every, q)) if every else float("nan")


async def closed_loop(port: int, requests: list[tuple[str, bytes]], seconds: float, concurrency: int,
                      max_requests: int, result: LoadResult) -> None:
    """``concurrency`` keep-alive connections to 127.0.0.1:``port``, each sending the next of
    ``requests`` (each connection starts at another offset), waiting for its answer, repeating,
    for ``seconds`` or ``max_requests`` in all. A failure (a status other than 200, a
    connection error, no answer within REQUEST_TIMEOUT) is counted by type and the connection
    opened again; a ``Connection: close`` answer reopens it too (not a failure). A reused
    connection closed before any byte of the answer is what HTTP/1.1 allows a client to
    replay (the request was not processed; the SDK's clients do): the request is sent once
    more on a new connection and counted in ``replayed``, a failure only if that fails too."""
    stop_at = time.perf_counter() + seconds

    def fail(what: str, why: str) -> None:
        key = f"{what}: {why}"
        result.failures[key] = result.failures.get(key, 0) + 1

    async def conn(offset: int) -> None:
        reader = writer = None
        i = offset
        replay = False
        while time.perf_counter() < stop_at and result.requests < max_requests:
            kind, raw = requests[i % len(requests)]
            i += 1
            reused = writer is not None
            try:
                if writer is None:
                    reader, writer = await asyncio.open_connection("127.0.0.1", port)
                t0 = time.perf_counter()
                writer.write(raw)
                status, headers, body = await asyncio.wait_for(read_answer(reader), REQUEST_TIMEOUT)
                dt = time.perf_counter() - t0
            except asyncio.TimeoutError:
                fail(kind, "timeout")
                status = None
            except asyncio.IncompleteReadError as exc:
                if reused and not exc.partial and not replay:
                    # Closed before the first byte of an answer on a reused connection: the
                    # request was not processed; HTTP clients send it again on a new one.
                    result.replayed += 1
                    replay = True
                    i -= 1
                else:
                    fail(kind, "connection closed" + (" (reused)" if reused else ""))
                status = None
            except (OSError, ValueError) as exc:
                fail(kind, f"connection {type(exc).__name__}")
                status = None
            if status is None:
                if writer is not None:
                    writer.close()
                reader = writer = None
                continue
            replay = False
            if status != 200:
                fail(kind, failure_kind(status, body))
            else:
                result.latencies.setdefault(kind, []).append(dt)
                if kind.startswith("match"):
                    db = msgpack.unpackb(body)["database"]
                    key = f"{db['name']} {db['version']}"
                    result.versions[key] = result.versions.get(key, 0) + 1
            if headers.get("connection", "").lower() == "close":
                writer.close()
                reader = writer = None
                result.reconnects += 1
        if writer is not None:
            writer.close()

    t0 = time.perf_counter()
    await asyncio.gather(*(conn(k) for k in range(concurrency)))
    result.seconds += time.perf_counter() - t0


def load_command(target: str, urls: list[str], token: str = TOKEN) -> list[str]:
    """The rolling load ``shapedb load TARGET --url U1 --url U2 ...`` (a subprocess)."""
    cmd = [sys.executable, "-m", "shapedb.cli", "load", target, "--token", token]
    for u in urls:
        cmd += ["--url", u]
    return cmd


async def roll(target: str, urls: list[str]) -> dict:
    """One rolling load (subprocess): ``{"target", "exit", "seconds", "summary", "stderr"}``."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    t0 = time.perf_counter()
    proc = await asyncio.create_subprocess_exec(*load_command(target, urls), env=env, cwd=str(REPO),
                                                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    out, err = await asyncio.wait_for(proc.communicate(), 900)
    summary = None
    with contextlib.suppress(ValueError):
        summary = json.loads(out)
    return {"target": target, "exit": proc.returncode, "seconds": time.perf_counter() - t0, "summary": summary,
            "stderr": err.decode(errors="replace")}


async def load_with_rolls(port: int, requests: list[tuple[str, bytes]], seconds: float, concurrency: int,
                          max_requests: int, targets: list[str], urls: list[str],
                          first_at: float | None = None) -> tuple[LoadResult, list[dict]]:
    """The closed loop through ``port`` for ``seconds``, with a rolling load to each of
    ``targets`` in turn: the k-th of n (from 0) starts at ``seconds * (k + 0.5) / (n + 0.5)``
    (``first_at``: at ``first_at + k * (seconds - first_at) / n``), or when the previous one
    ends if that is later."""
    result = LoadResult()
    rolls: list[dict] = []
    n = len(targets)

    async def roller() -> None:
        t0 = time.perf_counter()
        for k, target in enumerate(targets):
            start = (seconds * (k + 0.5) / (n + 0.5) if first_at is None
                     else first_at + k * (seconds - first_at) / n)
            await asyncio.sleep(max(0.0, start - (time.perf_counter() - t0)))
            rolls.append(await roll(target, urls))

    await asyncio.gather(closed_loop(port, requests, seconds, concurrency, max_requests, result), roller())
    return result, rolls


async def load_with_kill(port: int, requests: list[tuple[str, bytes]], seconds: float, concurrency: int,
                         max_requests: int, victim: Replica, at: float) -> LoadResult:
    """The closed loop through ``port`` for ``seconds``, ``victim`` killed (SIGKILL) after ``at``
    seconds: what the proxy's health checks and retries make of a replica that dies mid-load."""
    result = LoadResult()

    async def killer() -> None:
        await asyncio.sleep(at)
        await asyncio.get_running_loop().run_in_executor(None, victim.kill)

    await asyncio.gather(closed_loop(port, requests, seconds, concurrency, max_requests, result), killer())
    return result


def common_entry_ids(paths: list[Path], limit: int = 8) -> list[int]:
    """Up to ``limit`` entry ids that every database of ``paths`` holds."""
    from store import DatabaseReader

    common = None
    for p in paths:
        r = DatabaseReader(str(p))
        try:
            ids = {i for i, _ in r.iter_descriptors()}
        finally:
            r.close()
        common = ids if common is None else common & ids
    return sorted(common)[:limit]


def manifest_of(path: Path) -> dict:
    from store import DatabaseReader

    r = DatabaseReader(str(path))
    try:
        return dict(r.manifest)
    finally:
        r.close()


def describe_phase(name: str, r: LoadResult) -> str:
    failures = ", ".join(f"{k}: {v}" for k, v in sorted(r.failures.items())) or "none"
    versions = ", ".join(f"{k[:28]}…: {v}" for k, v in sorted(r.versions.items()))
    return (f"{name:>7}: {r.requests:7d} requests  {r.rps:7.0f} req/s  p50 {r.percentile(50):6.2f} ms  "
            f"p99 {r.percentile(99):6.2f} ms  failed {r.failed} ({failures}), replayed {r.replayed}; "
            f"answers named {versions}")


def describe_roll(k: int, r: dict) -> str:
    parts = []
    for rep in (r["summary"] or {}).get("replicas", []):
        if rep.get("state") == "new":
            parts.append(f"{rep['url'].rsplit(':', 1)[1]}: load {rep['load_seconds']:.2f} s + "
                         f"confirm {rep['confirm_seconds']:.2f} s")
    state = "done" if r["exit"] == 0 else f"exit {r['exit']}: {r['stderr'].strip().splitlines()[-1:]}"
    return f"  roll {k} -> {r['target']}: {r['seconds']:.2f} s, {state} ({'; '.join(parts)})"


def build_second(base: Path, limit: int) -> Path:
    """The first ``limit`` shapes of the tiny preset, built into ``base`` (``tiny-LIMIT``)."""
    out = base / f"tiny-{limit}-build"
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "shapedb.cli", "build", "--preset", "tiny", "--limit", str(limit),
                    "--name", f"tiny-{limit}", "--out", str(out), "--workers", "2", "--no-progress"],
                   check=True, cwd=str(REPO), stdout=subprocess.DEVNULL,
                   env=dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])))
    print(f"built the second database (tiny --limit {limit}) in {time.perf_counter() - t0:.1f} s", flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--replicas", type=int, default=2)
    ap.add_argument("--proxy", choices=["nginx", "haproxy"], default="nginx")
    ap.add_argument("--seconds", type=float, default=6.0, help="per phase and round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--rolls", type=int, default=1, help="rolling loads in each round's last phase")
    ap.add_argument("--concurrency", type=int, default=16)
    ap.add_argument("--max-requests", type=int, default=300_000, help="per phase")
    ap.add_argument("--second", type=Path, default=None, help="database B (default: a tiny --limit build)")
    ap.add_argument("--second-limit", type=int, default=6, help="shapes of the default database B")
    ap.add_argument("--no-kill", dest="kill", action="store_false",
                    help="leave out the last phase (the last replica killed under load, then restarted)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory (logs, configurations)")
    args = ap.parse_args(argv)
    if args.replicas < 1 or args.rolls < 0 or args.rounds < 1:
        ap.error("--replicas >= 1, --rounds >= 1 and --rolls >= 0")
    sys.path.insert(0, str(REPO))
    from tests.tinydb import tiny_db_path

    base = Path(tempfile.mkdtemp(prefix="bench-replicas-"))
    try:
        a = Path(tiny_db_path())
        b = args.second or build_second(base, args.second_limit)
        ma, mb = manifest_of(a), manifest_of(b)
        if ma["checksum"] == mb["checksum"]:
            raise SystemExit("the two databases have the same manifest checksum: a roll would change nothing")
        names = {"tiny": a, "second": b}
        ids = common_entry_ids([a, b])
        load0 = os.getloadavg()
        with Fleet(base, names, args.replicas, args.proxy) as fleet:
            grid = httpx.get(fleet.urls[0] + "/v1/info", timeout=10).json()["grid"]
            requests = workload(grid, ids)
            print(f"{args.replicas} replicas (shapedb serve --workers 1 each) behind {proxy_version(args.proxy)}; "
                  f"concurrency {args.concurrency}, {args.rounds} rounds of {args.seconds:g} s per phase; "
                  f"cpus {os.cpu_count()}; "
                  f"A = {ma['name']} ({ma['entries']} entries, {ma['checksum'][:20]}…), "
                  f"B = {mb['name']} ({mb['entries']} entries, {mb['checksum'][:20]}…); physics of entries {ids}")
            asyncio.run(closed_loop(fleet.replicas[0].port, requests, 1.0, args.concurrency, args.max_requests,
                                    LoadResult()))
            asyncio.run(closed_loop(fleet.proxy.port, requests, 1.0, args.concurrency, args.max_requests,
                                    LoadResult()))
            phases = {"direct": [], "proxy": [], "rolls": []}
            rolls: list[dict] = []
            for _ in range(args.rounds):
                for name, port in (("direct", fleet.replicas[0].port), ("proxy", fleet.proxy.port)):
                    r = LoadResult()
                    asyncio.run(closed_loop(port, requests, args.seconds, args.concurrency, args.max_requests, r))
                    phases[name].append(r)
                targets = ["second" if (len(rolls) + k) % 2 == 0 else "tiny" for k in range(args.rolls)]
                r, done = asyncio.run(load_with_rolls(fleet.proxy.port, requests, args.seconds, args.concurrency,
                                                      args.max_requests, targets, fleet.urls))
                phases["rolls"].append(r)
                rolls += done
            final = [r.readyz()["database"]["name"] for r in fleet.replicas]
            killed = None
            if args.kill and args.replicas > 1:
                victim = fleet.replicas[-1]
                killed = asyncio.run(load_with_kill(fleet.proxy.port, requests, args.seconds, args.concurrency,
                                                    args.max_requests, victim, args.seconds / 3))
                t0 = time.perf_counter()
                victim.start()
                restart = (time.perf_counter() - t0, victim.readyz()["database"]["name"])
        load1 = os.getloadavg()
        totals = {}
        for name, rs in phases.items():
            totals[name] = LoadResult()
            for r in rs:
                totals[name].add(r)
            print(describe_phase(name, totals[name]))
        for k, r in enumerate(rolls, 1):
            print(describe_roll(k, r))
        if killed is not None:
            print(describe_phase("kill", killed) + f" (replica {args.replicas} killed with SIGKILL after "
                  f"{args.seconds / 3:.1f} s; restarted in {restart[0]:.1f} s, serving {restart[1]})")
        for label, num, den in (("proxy/direct", "proxy", "direct"), ("rolls/proxy", "rolls", "proxy")):
            parts = []
            for what, f in (("throughput", lambda r: r.rps), ("p50", lambda r: r.percentile(50)),
                            ("p99", lambda r: r.percentile(99))):
                per_round = [f(x) / f(y) for x, y in zip(phases[num], phases[den])]
                parts.append(f"{what} {float(np.median(per_round)):.2f} ({min(per_round):.2f}..{max(per_round):.2f})")
            print(f" ratio {label}, median over rounds (range): {', '.join(parts)}")
        print(f" replicas serve {final} at the end; load average {load0[0]:.2f} at the start, "
              f"{load1[0]:.2f} at the end")
        bad = (totals["rolls"].failed + totals["proxy"].failed + sum(r["exit"] != 0 for r in rolls)
               + (killed.failed if killed is not None else 0))
        return 1 if bad else 0
    finally:
        if args.keep:
            print(f"kept {base}")
        else:
            shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
