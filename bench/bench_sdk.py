"""The Python SDK's lookup time with each describe backend: compiled C against numpy, in the same run.

Two measurements, each taken with both backends of ``shapedb.geometry.describe``
(``backend="c"``, the C client's describe compiled into the SDK, and
``backend="numpy"``, the reference), in alternating blocks (c then numpy,
then numpy then c, ...) so that a slow spell of the shared machine weighs on
both, while each call follows calls of its own backend as in an application:

1. ``Client.match`` over loopback: ``shapedb serve --db DB`` on 127.0.0.1
   (one worker), the SDK's default options (local descriptor, improved
   voxel, grid 10, physics included), for a posed 10,000-triangle torus.
   Median and p99 per backend, the describe alone on the same mesh, and the
   request alone (the match of the descriptor computed beforehand).
2. ``describe`` (default options) of the evaluation's queries: the query sets
   of ``bench/queries.py`` for a preset (``--queries`` per set, with the
   ``on_grid`` diagnostic set, as ``bench/evaluate.py`` draws them) and every
   fixture mesh of ``tests/fixtures/meshes`` unposed. Median of
   ``--describe-repeats`` consecutive calls per query and backend, in wall
   time and in CPU time (of the calling thread: robust to the other jobs of a
   shared machine); the max and median over queries per backend, and the
   slowest query.

Both backends must give the same answer: the same entry and distance for the
match, the same canonical occupancy for every query (checked, not timed).
Prints the machine's load (``os.getloadavg``, as ``uptime``) before and after.
Not a test.

    .venv/bin/python bench/bench_sdk.py [--db data/tiny] [--repeats 200] [--block 20] [--queries 20]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import httpx
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.bench_http import free_port  # noqa: E402
from bench.queries import REAL_MESH_DIR, db_families, query_sets, random_pose, real_mesh, real_mesh_names  # noqa: E402
from shapedb.geometry import describe, native  # noqa: E402

BACKENDS = ("c", "numpy")
TRIANGLES = 10_000


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f}, {five:.2f}, {fifteen:.2f} on {os.cpu_count()} cpus"


def torus(triangles: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A posed torus of exactly ``triangles`` faces (100 x 50 sections): vertices (n, 3) float64, faces (m, 3) int64."""
    import trimesh

    from bench.queries import apply_pose

    major = 100
    m = trimesh.creation.torus(1.0, 0.35, major_sections=major, minor_sections=triangles // (2 * major))
    v, f = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    assert len(f) == triangles, len(f)
    return apply_pose(v, random_pose(np.random.default_rng(seed))), f


def timed(fn, *args, **kw) -> tuple[float, object]:
    """Wall seconds of one call, and its result."""
    t = time.perf_counter()
    out = fn(*args, **kw)
    return time.perf_counter() - t, out


def timed_cpu(fn, *args, **kw) -> tuple[float, float, object]:
    """Wall and CPU seconds (this thread's: the time the machine's other jobs cannot take) of one call."""
    t, c = time.perf_counter(), time.thread_time()
    out = fn(*args, **kw)
    return time.perf_counter() - t, time.thread_time() - c, out


def stats_ms(seconds: list[float]) -> tuple[float, float]:
    """Median and p99 in ms."""
    a = 1e3 * np.asarray(seconds)
    return float(np.median(a)), float(np.percentile(a, 99))


def start_server(db: str) -> tuple[subprocess.Popen, str]:
    port = free_port()
    env = dict(os.environ, SHAPEDB_LOG_LEVEL="WARNING")
    env.pop("SHAPEDB_DB_ROOT", None)
    env.pop("SHAPEDB_ADMIN_TOKEN", None)
    proc = subprocess.Popen([sys.executable, "-m", "shapedb.cli", "serve", "--db", db, "--host", "127.0.0.1",
                             "--port", str(port), "--workers", "1", "--log-level", "warning"], env=env)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        try:
            if httpx.get(url + "/readyz", timeout=2).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            pass
        if proc.poll() is not None:
            raise SystemExit(f"server exited with {proc.returncode}")
        time.sleep(0.2)
    proc.terminate()
    raise SystemExit("server not ready within 300 s")


def bench_match(db: str, repeats: int, block: int, seed: int) -> None:
    from shapedb import Client

    v, f = torus(TRIANGLES, seed)
    proc, url = start_server(db)
    try:
        with Client(url) as client:
            info = client.info()
            print(f"\n1. Client.match over loopback: {url}, database {info['database']['name']} "
                  f"({info['entries']} entries), a posed torus of {len(f)} triangles, {repeats} calls per backend "
                  f"in blocks of {block}")
            answers = {}
            for b in BACKENDS:  # warm-up, and the answers to compare
                native.set_backend(b)
                for _ in range(5):
                    answers[b] = client.match(v, f)
            times = {b: [] for b in BACKENDS}
            desc = {b: [] for b in BACKENDS}
            request = []  # the same match with the descriptor computed beforehand: the request alone
            precomputed = describe(v, f)
            for i in range(0, repeats, block):
                for b in BACKENDS if (i // block) % 2 == 0 else BACKENDS[::-1]:
                    native.set_backend(b)
                    for _ in range(min(block, repeats - i)):
                        times[b].append(timed(client.match, v, f)[0])
                    for _ in range(min(block, repeats - i)):
                        desc[b].append(timed(describe, v, f)[0])
                    if b == "c":
                        for _ in range(min(block, repeats - i)):
                            request.append(timed(client.match, descriptor=precomputed)[0])
    finally:
        native.set_backend(None)
        proc.terminate()
        proc.wait(30)
    a, b = answers["c"], answers["numpy"]
    same = a.entry_id == b.entry_id and abs(a.distance - b.distance) <= 1e-9
    print(f"   same answer with both backends: {same} (entry {a.entry_id}, distance {a.distance:.6g})")
    for name, series in (("Client.match", times), ("describe alone", desc)):
        (cm, cp), (nm, npp) = stats_ms(series["c"]), stats_ms(series["numpy"])
        target = "  (target: median <= 3 ms with C)" if name == "Client.match" else ""
        print(f"   {name:>14}: c median {cm:7.2f} ms p99 {cp:7.2f} ms | numpy median {nm:7.2f} ms p99 {npp:7.2f} ms"
              f" | numpy / c: median {nm / cm:5.1f}x, p99 {npp / cp:5.1f}x{target}")
    rm, rp = stats_ms(request)
    print(f"   {'request alone':>14}: median {rm:7.2f} ms p99 {rp:7.2f} ms (Client.match(descriptor=...), the "
          "descriptor computed beforehand; in the c blocks)")
    if not same:
        raise SystemExit("the backends answered differently")


def evaluation_queries(preset: str, n: int, seed: int) -> tuple[list[tuple[str, np.ndarray, np.ndarray]], str]:
    """(qid, vertices (n, 3) float64, faces (m, 3) int64) of every query, and the count per set."""
    from builder.manifest import families_summary

    families, k = db_families({"name": preset, "families": families_summary(preset)})
    sets = query_sets(families, k, n, seed, diagnostic=n)
    out = [(q.qid, q.vertices, q.faces) for qs in sets.values() for q in qs]
    out += [(f"fixture-{name}", *real_mesh(os.path.join(REAL_MESH_DIR, name))) for name in real_mesh_names()]
    counts = ", ".join(f"{name} {len(qs)}" for name, qs in sets.items()) + f", fixtures {len(real_mesh_names())}"
    return out, counts


def bench_queries(preset: str, n: int, repeats: int, seed: int) -> None:
    t0 = time.perf_counter()
    queries, counts = evaluation_queries(preset, n, seed)
    tri = [len(f) for _, _, f in queries]
    print(f"\n2. describe of the evaluation's queries: {len(queries)} ({counts}; {preset} preset, seed {seed}; "
          f"{min(tri)}..{max(tri)} triangles; generated in {time.perf_counter() - t0:.0f} s), median of {repeats} "
          "calls each, wall and CPU time")
    med = {(b, clock): [] for b in BACKENDS for clock in ("wall", "cpu")}
    for i, (qid, v, f) in enumerate(queries):
        times = {key: [] for key in med}
        got = {}
        for b in BACKENDS if i % 2 == 0 else BACKENDS[::-1]:
            for _ in range(repeats):
                wall, cpu, got[b] = timed_cpu(describe, v, f, backend=b)
                times[b, "wall"].append(wall)
                times[b, "cpu"].append(cpu)
        if not np.array_equal(got["c"].frames[0].bits, got["numpy"].frames[0].bits):
            raise SystemExit(f"{qid}: the backends' occupancies differ")
        for key in med:
            med[key].append(float(np.median(times[key])))
    for b in BACKENDS:
        for clock in ("wall", "cpu"):
            a = 1e3 * np.asarray(med[b, clock])
            worst = int(np.argmax(a))
            target = "  (target: none over 20 ms)" if b == "c" else ""
            print(f"   {b:>5} {clock:>4}: max {a.max():7.2f} ms ({queries[worst][0]}, {tri[worst]} triangles), median "
                  f"{np.median(a):6.2f} ms, over 20 ms: {int((a > 20).sum())}{target}")
    for clock in ("wall", "cpu"):
        ratio = np.asarray(med["numpy", clock]) / np.asarray(med["c", clock])
        print(f"   numpy / c per query ({clock}): median {np.median(ratio):.1f}x, range {ratio.min():.1f}x.."
              f"{ratio.max():.1f}x; max numpy / max c {max(med['numpy', clock]) / max(med['c', clock]):.1f}x")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", default=None, help="database directory (default: the tests' tiny database)")
    ap.add_argument("--repeats", type=int, default=200, help="Client.match calls per backend")
    ap.add_argument("--block", type=int, default=20, help="consecutive calls of one backend")
    ap.add_argument("--preset", default="demo", help="preset whose families the in-family queries come from")
    ap.add_argument("--queries", type=int, default=20, help="queries per set (the evaluation's default)")
    ap.add_argument("--describe-repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if not native.compiled():
        raise SystemExit("shapedb was installed without its compiled describe: nothing to compare")
    if args.db is None:
        from tests.tinydb import tiny_db_path

        args.db = tiny_db_path()
    print(f"start: {load()}")
    bench_match(args.db, args.repeats, args.block, args.seed)
    bench_queries(args.preset, args.queries, args.describe_repeats, args.seed)
    print(f"\nend: {load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
