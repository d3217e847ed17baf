"""Cost of the file check before every read (docs/api.md, "The files under a running server").

``store.DatabaseReader`` runs one ``fstat`` of its own descriptor of data.mdb
(size and mtime against the open's) before every read transaction, so that a
file truncated or rewritten in place is refused (503) instead of read
(SIGBUS). For every payload of a database, in the same run and interleaved
pass by pass (median of the passes):

- the bare read (a read transaction, one ``get``, the blob's length) without
  and with the check;
- the service's read (``with_payload``: the meta record decoded and the
  checksum compared, then the blob copied) without and with the check (the
  check turned off on the instance for the baseline);
- the check alone, and once per watcher tick: ``check_files`` (fstat, stat of
  the path) and ``clear_stale_readers`` (LMDB's ``reader_check``).

Prints microseconds per call (the minimum over the passes, the least disturbed
by other jobs on the machine, and the median) and the ratios with / without.

    .venv/bin/python bench/bench_file_watch.py data/tiny [--passes 30]
"""

from __future__ import annotations

import argparse
import statistics
import time

from store import DatabaseReader, layout


def per_call(fn, args, reps: int = 1) -> float:
    """Microseconds per call of ``fn(a)`` over ``args`` (``reps`` times each)."""
    t0 = time.perf_counter()
    for _ in range(reps):
        for a in args:
            fn(a)
    return (time.perf_counter() - t0) / (len(args) * reps) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("--passes", type=int, default=30)
    a = ap.parse_args()
    r = DatabaseReader(a.db)
    ids = [i for i, _ in r.iter_descriptors()]
    keys = [layout.encode_id(i) for i in ids]
    payloads = r._dbs[layout.DB_PAYLOADS]
    checked = r._mapped_check

    def bare(key):
        with r.env.begin(buffers=True) as txn:
            return len(txn.get(key, db=payloads))

    def bare_checked(key):
        with r._begin(buffers=True) as txn:
            return len(txn.get(key, db=payloads))

    def service(i):
        return r.with_payload(i, bytes)

    def check_off():
        r._mapped_check = lambda: None

    def check_on():
        r._mapped_check = checked

    cases = {  # name: (set-up, function, arguments)
        "bare read": (check_on, bare, keys),
        "bare read + check": (check_on, bare_checked, keys),
        "service read, check off": (check_off, service, ids),
        "service read + check": (check_on, service, ids),
        "the check alone": (check_on, lambda _: checked(), ids),
    }
    times = {name: [] for name in cases}
    for _ in range(a.passes):
        for name, (setup, fn, args) in cases.items():
            setup()
            times[name].append(per_call(fn, args, reps=5))
    check_on()
    tick = {"check_files": statistics.median(per_call(lambda _: r.check_files(), range(1000)) for _ in range(5)),
            "clear_stale_readers": statistics.median(per_call(lambda _: r.clear_stale_readers(), range(1000))
                                                     for _ in range(5))}
    low = {name: min(t) for name, t in times.items()}
    med = {name: statistics.median(t) for name, t in times.items()}
    sizes = sorted(len(r.payload_bytes(i, verify=False)) for i in ids)
    print(f"{a.db}: {len(ids)} payloads of {sizes[0]} / {sizes[len(sizes) // 2]} / {sizes[-1]} bytes "
          f"(min / median / max); {a.passes} interleaved passes: minimum, median")
    for name in cases:
        print(f"  {name:26s} {low[name]:8.2f} {med[name]:8.2f} us/read")
    for label, num, den in (("bare read + check / bare read", "bare read + check", "bare read"),
                            ("service read + check / check off", "service read + check", "service read, check off")):
        print(f"  ratio {label:34s} x{low[num] / low[den]:.3f} (minimum), x{med[num] / med[den]:.3f} (median)")
    for name, us in tick.items():
        print(f"  per watcher tick: {name:20s} {us:8.2f} us")
    r.close()


if __name__ == "__main__":
    main()
