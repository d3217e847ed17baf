"""Cost per payload read of the integrity check (docs/database.md, "Integrity at read").

For every payload of a database: reading the blob alone (``verify=False``,
a memoryview of the LMDB map), and the checked read the service does (the
meta record decoded in the same transaction, then zlib.crc32 or hashlib
sha256 of the blob). Prints microseconds per read and the ratio to the read
alone, and a start-up ``verify`` of every payload extrapolated to 1M entries.

    .venv/bin/python bench/bench_integrity.py data/tiny [--repeats 20]
"""

from __future__ import annotations

import argparse
import hashlib
import statistics
import time
import zlib

from store import DatabaseReader, layout


def per_read(reader, ids, check, repeats: int) -> float:
    """Median over ``repeats`` passes of microseconds per read of ``check(txn, id, view)``."""
    times = []
    dbs = reader._dbs
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in ids:
            with reader.env.begin(buffers=True) as txn:
                check(txn, i, txn.get(layout.encode_id(i), db=dbs[layout.DB_PAYLOADS]))
        times.append((time.perf_counter() - t0) / len(ids) * 1e6)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("db")
    ap.add_argument("--repeats", type=int, default=20)
    a = ap.parse_args()
    r = DatabaseReader(a.db)
    ids = [i for i, _ in r.iter_descriptors()]
    sizes = sorted(len(r.payload_bytes(i, verify=False)) for i in ids)
    meta_db = r._dbs[layout.DB_META]

    def meta(txn, i):
        return layout.unpack(txn.get(layout.encode_id(i), db=meta_db))

    cases = {
        "read alone": lambda txn, i, v: len(v),
        "meta + crc32": lambda txn, i, v: meta(txn, i) and zlib.crc32(v),
        "meta + sha256": lambda txn, i, v: meta(txn, i) and hashlib.sha256(v).hexdigest(),
        "reader checked read": lambda txn, i, v: r._checked(txn, i, v),
    }
    print(f"{a.db}: {len(ids)} payloads, {sizes[0]} / {sizes[len(sizes) // 2]} / {sizes[-1]} bytes "
          f"(min / median / max), {a.repeats} passes")
    base = None
    for name, fn in cases.items():
        us = per_read(r, ids, fn, a.repeats)
        base = base or us
        print(f"  {name:22s} {us:8.1f} us/read  x{us / base:6.1f}")
    t0 = time.perf_counter()
    problems = r.verify()
    dt = time.perf_counter() - t0
    print(f"  full verify: {dt:.3f} s for {len(ids)} entries ({len(problems)} problems): "
          f"{dt / len(ids) * 1e6:.0f} us/entry, {dt / len(ids) * 1e6:.0f} s at 1M entries of this size")
    r.close()


if __name__ == "__main__":
    main()
