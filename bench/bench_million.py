"""The service at a million entries: load time, RAM per entry, search latency, hot swap.

Database: ``bench/synth_million.py`` (noisy replicas of ``tiny``'s descriptor
records, small shared payloads). Queries: ``tiny``'s own shapes (their
payload surfaces) posed at random (rotation, scale 0.1..10, translation) and
described with the SDK (its compiled describe when installed), one
descriptor per variant of the database.

Figures, each with a baseline measured in the same run:

- load: ``service.state.LoadedDatabase`` (reader, the column arrays of
  ``store.columns.read_arrays``, the indexes, the compiled match path), which
  reads the stored columns when the database has them, against one bare pass
  of ``DatabaseReader.iter_descriptors`` (the store's msgpack decode of every
  record, the floor of any load that reads the records) and against the
  conversion of the records into the same arrays
  (``store.columns.arrays_from_records``, the load's path without columns);
- RAM: each variant's index bytes per entry (``nbytes``, array by array),
  and the process's RSS delta (anonymous and file-backed: the LMDB map's
  pages are file-backed and reclaimable), against the descriptor records'
  bytes on disk per entry;
- search: p50 / p99 per query of each variant's exact search (and paper mode
  for the voxel kinds) over all queries, against the numpy brute force
  (``service.index.BruteForceVoxel`` / ``BruteForceMoment`` over the same
  arrays, read by ``store.columns.read_arrays``) on the first
  ``--brute`` queries, whose hits must equal the index's (k = 1, the match route's default);
- hot swap, in process: ``DatabaseState.swap`` of the loaded database over a
  loaded ``tiny`` (the load itself is the figure above); through a live
  ``shapedb serve`` (unless ``--no-http``): ``POST /v1/admin/databases/load``
  (``wait=false``) under ``--db-root``, polled at
  ``/v1/admin/databases/status`` until done, with descriptor queries sent
  the whole time (their latency and status during the swap); the admin route
  verifies the database first (``DatabaseReader.verify``), so its time is
  verify + load, against the in-process load.

Usage::

    .venv/bin/python bench/bench_million.py --root data/million [--db db] [--start tiny]
        [--queries 200] [--brute 6] [--no-http]

``--root`` holds the database ``--db`` and the small database ``--start``
the server starts on (both directories under the root: admin loads resolve
under it, and the pointer file it writes stays there).
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import threading
import time

import httpx
import msgpack
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.bench_http import Served  # noqa: E402
from service.index import BruteForceMoment, BruteForceVoxel  # noqa: E402
from service.indexes import index_of  # noqa: E402
from service.state import DatabaseState, LoadedDatabase  # noqa: E402
from shapedb.geometry import describe  # noqa: E402
from shapedb.wire import decode_array, descriptor_to_wire  # noqa: E402
from store import DatabaseReader, layout  # noqa: E402
from store.columns import arrays_from_records, read_arrays  # noqa: E402

TOKEN = "bench-million-admin-token-0123456789"
#: Neighbours per search: the match route's default.
K = 1
#: Arrays an index holds, by attribute (service/index/voxel.py, moment.py), for the per-array breakdown.
ARRAYS = ("_words", "_cents", "_row_off", "_ids", "_entry_counts", "_genus", "_m", "_x", "_bucket_counts",
          "_bucket_starts", "_bucket_sizes")


def proc_status(pid: int | str = "self") -> dict[str, int]:
    """VmRSS, RssAnon, RssFile, VmHWM of a process, bytes."""
    out = {}
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            key, _, rest = line.partition(":")
            if key in ("VmRSS", "RssAnon", "RssFile", "VmHWM"):
                out[key] = int(rest.split()[0]) * 1024
    return out


def loadavg() -> str:
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def ms(x: float) -> str:
    return f"{1e3 * x:.3f} ms"


def posed_shapes(start: str, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` meshes: the payload surfaces of the database ``start`` posed at random (cycled)."""
    rng = np.random.default_rng(seed)
    reader = DatabaseReader(start)
    try:
        surfaces = []
        for entry_id, _ in reader.iter_descriptors():
            s = reader.payload(entry_id)["surface"]
            surfaces.append((decode_array(s["vertices"], "v", "<f8", (None, 3)),
                             decode_array(s["faces"], "f", "<i4", (None, 3)).astype(np.int64)))
    finally:
        reader.close()
    out = []
    for i in range(n):
        v, f = surfaces[i % len(surfaces)]
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        q = q * np.sign(np.diag(r))
        if np.linalg.det(q) < 0:
            q[:, 0] = -q[:, 0]
        scale = 10.0 ** rng.uniform(-1, 1)
        out.append((v @ (scale * q).T + rng.normal(0, 5, 3), f))
    return out


def percentiles(times: list[float]) -> tuple[float, float]:
    return float(np.percentile(times, 50)), float(np.percentile(times, 99))


def drop_cache(path: str) -> None:
    """Drop the pages of the database's data.mdb from the page cache (``POSIX_FADV_DONTNEED``; that file only)."""
    fd = os.open(os.path.join(path, "data.mdb"), os.O_RDONLY)
    try:
        os.fsync(fd)
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)


def search_figures(db: LoadedDatabase, queries: dict, args) -> dict:
    """p50 / p99 per variant (exact, and paper for the voxel kinds) over all queries."""
    out = {}
    for v, vi in db.indexes.items():
        descs = queries[v]
        modes = ["exact"] if vi.kind == "moment" else ["exact", "paper"]
        for mode in modes:
            times, hits, stats = [], [], []
            for rep in range(2):  # the first pass warms the caches; the second is timed
                for d in descs:
                    t0 = time.perf_counter()
                    if vi.kind == "moment":
                        res = vi.index.search(np.asarray(d.moments)[None, :], k=K, genus=d.genus)
                    else:
                        imp = vi.kind == "improved_voxel"
                        res = vi.index.search([(f.bits, f.centroids if imp else None) for f in d.frames], k=K,
                                              mode=mode, genus=d.genus)
                    dt = time.perf_counter() - t0
                    if rep:
                        times.append(dt)
                        hits.append(list(res))
                        stats.append((res.stats.entries_scanned, res.stats.centroid_terms))
            out[(v, mode)] = (times, hits, stats)
    return out


def brute_figures(reader: DatabaseReader, queries: dict, searched: dict, n_brute: int) -> dict:
    """Per variant: brute-force seconds per query on the first ``n_brute`` queries, and whether its
    hits (entry rows mapped to ids) equal the exact index's."""
    t0, c0 = time.perf_counter(), time.process_time()
    row_ids, arrays, source = read_arrays(reader)
    print(f"  of the load: read_arrays {time.perf_counter() - t0:.1f} s (CPU {time.process_time() - c0:.1f} s), "
          f"from the {source.source}")
    out = {}
    for v in list(arrays):
        a = arrays.pop(v)
        t0 = time.perf_counter()
        index_of(a)
        print(f"  of the load: the {v} index from its arrays {time.perf_counter() - t0:.2f} s")
        gc.collect()
        if a.moments is not None:
            brute = BruteForceMoment(a.moments, a.genus)
        else:
            brute = BruteForceVoxel(a.bits, a.grid, a.centroids, a.offsets, a.genus)
        del a
        imp = v.startswith("improved")
        times, same = [], 0
        for i, d in enumerate(queries[v][:n_brute]):
            t0 = time.perf_counter()
            if v.startswith("moment"):
                res = brute.search(np.asarray(d.moments)[None, :], k=K, genus=d.genus)
            else:
                res = brute.search([(f.bits, f.centroids if imp else None) for f in d.frames], k=K, genus=d.genus)
            times.append(time.perf_counter() - t0)
            got = [(int(row_ids[h.entry_id]), h.distance, h.frame_index) for h in res]
            idx_hits = searched[(v, "exact")][1][i]
            same += got == [(int(h.entry_id), h.distance, h.frame_index) for h in idx_hits]
        out[v] = (times, same)
        del brute
        gc.collect()
    return out


def http_swap(root: str, start: str, target: str, query_body: bytes, timeout: float) -> dict:
    """Hot swap through a live ``shapedb serve``: the admin load of ``target``, with queries sent meanwhile."""
    env = dict(os.environ, SHAPEDB_ADMIN_TOKEN=TOKEN, SHAPEDB_DB_ROOT=os.path.abspath(root),
               SHAPEDB_LOG_LEVEL="WARNING",
               PYTHONPATH=os.pathsep.join([os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                           os.environ.get("PYTHONPATH", "")]))
    server = Served("shapedb serve", [sys.executable, "-m", "shapedb.cli", "serve", "--db", start, "--host",
                                      "127.0.0.1", "--workers", "1", "--log-level", "warning"], env, "/readyz", None)
    auth = {"Authorization": f"Bearer {TOKEN}"}
    lat: list[tuple[float, float, int, str]] = []  # (sent at, seconds, status, database name)
    stop = threading.Event()

    def fire():
        with httpx.Client(base_url=server.url, timeout=120) as http:
            while not stop.is_set():
                t0 = time.perf_counter()
                r = http.post("/v1/match", content=query_body, headers={"Content-Type": "application/msgpack",
                                                                         "Accept": "application/msgpack"})
                name = ""
                if r.status_code == 200:
                    name = msgpack.unpackb(r.content).get("database", {}).get("name", "")
                lat.append((t0, time.perf_counter() - t0, r.status_code, name))
                time.sleep(0.02)

    try:
        with httpx.Client(base_url=server.url, timeout=60) as http:
            pid = server.proc.pid
            rss_before = proc_status(pid)
            before = http.get("/v1/info").json()
            th = threading.Thread(target=fire, daemon=True)
            th.start()
            time.sleep(1.0)
            t0 = time.perf_counter()
            r = http.post("/v1/admin/databases/load", json={"path": target, "wait": False}, headers=auth)
            if r.status_code != 202:
                raise SystemExit(f"admin load answered {r.status_code}: {r.text}")
            st = {}
            while time.perf_counter() - t0 < timeout:
                st = http.get("/v1/admin/databases/status", headers=auth).json()
                if st["load"]["state"] != "loading":
                    break
                time.sleep(0.1)
            t_swap = time.perf_counter() - t0
            time.sleep(1.0)
            stop.set()
            th.join(130)
            after = http.get("/v1/info").json()
            rss_after = proc_status(pid)
    finally:
        stop.set()
        server.stop()
    during = [x for x in lat if t0 <= x[0] <= t0 + t_swap]
    return {"seconds": t_swap, "status": st, "before": before, "after": after, "during": during, "all": lat,
            "rss_before": rss_before, "rss_after": rss_after}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", default="data/million")
    ap.add_argument("--db", default="db", help="the large database, under --root")
    ap.add_argument("--start", default="tiny", help="the small database the server starts on, under --root")
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--brute", type=int, default=6, help="queries answered by the brute force too")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-http", action="store_true")
    ap.add_argument("--cold", action="store_true", help="drop data.mdb from the page cache before the first pass")
    ap.add_argument("--swap-timeout", type=float, default=1800.0)
    args = ap.parse_args(argv)
    path = os.path.join(args.root, args.db)
    start = os.path.join(args.root, args.start)
    print(f"machine: {os.cpu_count()} cores, load {loadavg()} (1/5/15 min)")

    # ------------------------------------------------------------ load
    reader = DatabaseReader(path)
    n_entries = reader.manifest["entries"]
    desc_disk = reader.db_bytes(layout.DB_DESCRIPTORS)
    if args.cold:
        drop_cache(path)
    passes = []
    for _ in range(2):  # the first pass reads the pages (cold with --cold), the second finds them cached
        t0, c0 = time.perf_counter(), time.process_time()
        n = sum(1 for _ in reader.iter_descriptors())
        passes.append((time.perf_counter() - t0, time.process_time() - c0))
    reader.close()
    print(f"{n} entries ({n_entries} in the manifest); descriptor records {desc_disk / n:.0f} bytes per entry on disk")
    print(f"baseline: iter_descriptors pass {'(page cache dropped) ' if args.cold else ''}{passes[0][0]:.1f} s "
          f"(CPU {passes[0][1]:.1f} s), again {passes[1][0]:.1f} s (CPU {passes[1][1]:.1f} s)")
    t_iter = passes[1][0]
    gc.collect()
    rss0 = proc_status()
    t0, c0 = time.perf_counter(), time.process_time()
    db = LoadedDatabase(path, max_readers=16)
    t_load, c_load = time.perf_counter() - t0, time.process_time() - c0
    gc.collect()
    rss1 = proc_status()
    print(f"load (LoadedDatabase, from the {db.index_source.source}"
          f"{'' if db.index_source.why is None else ': ' + db.index_source.why}): {t_load:.1f} s "
          f"(CPU {c_load:.1f} s) = {t_load / t_iter:.2f} x the second decode pass; load {loadavg()}")
    t0, c0 = time.perf_counter(), time.process_time()
    _, rec_arrays = arrays_from_records(db.path, db.manifest, n, db.reader.iter_descriptors())
    t_rec, c_rec = time.perf_counter() - t0, time.process_time() - c0
    del rec_arrays
    gc.collect()
    print(f"baseline: the records converted into the same arrays (arrays_from_records) {t_rec:.1f} s "
          f"(CPU {c_rec:.1f} s); the load is {t_load / t_rec:.2f} x that")

    # ------------------------------------------------------------- RAM
    total = db.descriptor_ram_bytes
    print(f"RAM of the indexes: {total / n:.0f} bytes per entry ({total / 1e9:.2f} GB), "
          f"{total / desc_disk:.2f} x the records on disk")
    for v, vi in db.indexes.items():
        parts = {a: getattr(vi.index, a).nbytes for a in ARRAYS if getattr(vi.index, a, None) is not None}
        top = ", ".join(f"{a[1:]} {b / n:.0f}" for a, b in sorted(parts.items(), key=lambda x: -x[1]) if b / n >= 1)
        print(f"  {v:24s} {vi.index.nbytes / n:7.0f} bytes/entry  ({top})")
    print(f"  row ids (shared)         {db.indexes[next(iter(db.indexes))].row_ids.nbytes / n:7.0f} bytes/entry")
    d_anon = rss1["RssAnon"] - rss0["RssAnon"]
    d_file = rss1["RssFile"] - rss0["RssFile"]
    print(f"process RSS delta: anonymous {d_anon / n:.0f} bytes/entry ({d_anon / total:.2f} x the index bytes), "
          f"file-backed {d_file / n:.0f} bytes/entry (the LMDB map's pages); peak RSS {rss1['VmHWM'] / 1e9:.2f} GB")

    # ---------------------------------------------------------- search
    t0 = time.perf_counter()
    shapes = posed_shapes(start, args.queries, args.seed)
    queries: dict[str, list] = {}
    for v in db.indexes:
        kind, _, occ = v.partition("/")
        queries[v] = [describe(vv, ff, kind=kind, grid=db.grid, occupancy=occ) for vv, ff in shapes]
    frames = [len(d.frames) for d in queries[next(v for v in db.indexes if not v.startswith("moment"))]]
    print(f"{args.queries} queries described in {time.perf_counter() - t0:.1f} s; frames per query: median "
          f"{np.median(frames):.0f}, max {max(frames)}")
    searched = search_figures(db, queries, args)
    brute = brute_figures(db.reader, queries, searched, args.brute)
    print(f"search, k = {K} (p50 / p99 over {args.queries} queries; brute force: median over {args.brute}); "
          f"load {loadavg()}")
    for (v, mode), (times, _, stats) in searched.items():
        p50, p99 = percentiles(times)
        line = f"  {v:24s} {mode:5s} p50 {ms(p50)}  p99 {ms(p99)}"
        if mode == "exact":
            bt, same = brute[v]
            bm = float(np.median(bt))
            line += f"  brute {ms(bm)}: {bm / p50:.0f} x the index's p50; equal hits {same}/{len(bt)}"
        st = np.asarray(stats)
        line += (f"\n    {'':24s} entries scanned median {np.median(st[:, 0]):.0f} "
                 f"(p99 {np.percentile(st[:, 0], 99):.0f})"
                 + (f", centroid terms median {np.median(st[:, 1]):.0f} (p99 {np.percentile(st[:, 1], 99):.0f})"
                    if v.startswith("improved") else ""))
        print(line)

    # -------------------------------------------------------- hot swap
    state = DatabaseState()
    small = LoadedDatabase(start, max_readers=16)
    state.swap(small)
    t0 = time.perf_counter()
    state.swap(db)
    t_sw = time.perf_counter() - t0
    print(f"hot swap in process: DatabaseState.swap {t_sw * 1e6:.0f} us after the load of {t_load:.2f} s "
          f"(LoadedDatabase; the swap itself is a pointer exchange)")
    state.close()
    del db, small, state
    gc.collect()
    if not args.no_http:
        qbody = msgpack.packb({"descriptor": descriptor_to_wire(queries["improved_voxel/surface"][0], True),
                               "include_physics": False, "k": 1}, use_bin_type=True)
        print(f"hot swap through shapedb serve (1 worker), load {loadavg()} ...")
        res = http_swap(args.root, start, args.db, qbody, args.swap_timeout)
        st = res["status"]
        ok = st["load"]["state"] == "done"
        during = res["during"]
        lat = [x[1] for x in during]
        codes = sorted({x[2] for x in during})
        served = sorted({x[3] for x in res["all"]})
        print(f"  admin load (verify + load + swap): {res['seconds']:.1f} s, state {st['load']['state']}"
              f"{'' if ok else ' ' + str(st['load'].get('error'))}; {res['seconds'] / t_load:.1f} x the in-process "
              f"load; entries {res['before'].get('entries')} -> {res['after'].get('entries')}")
        if lat:
            p50, p99 = percentiles(lat)
            print(f"  {len(lat)} queries during the swap: statuses {codes}, p50 {ms(p50)}, p99 {ms(p99)}, max "
                  f"{ms(max(lat))}; databases answering: {served}")
        rb, ra = res["rss_before"], res["rss_after"]
        print(f"  server RSS: {rb['VmRSS'] / 1e9:.2f} -> {ra['VmRSS'] / 1e9:.2f} GB (anonymous "
              f"{rb['RssAnon'] / 1e9:.2f} -> {ra['RssAnon'] / 1e9:.2f} GB: "
              f"{(ra['RssAnon'] - rb['RssAnon']) / n:.0f} bytes per entry)")
    print(f"load at the end {loadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
