"""``kill -9`` a build at random moments, resume it after each, and compare with an uninterrupted build.

What must be equal (fTetWild is not bit-reproducible, so the tets, modes and
collision pieces of an entry differ between two builds of the same shape):

* the set of entry ids and the set of failure ids;
* each entry's descriptor record, byte for byte (it is computed from the
  input surface, never from the tets);
* each entry's name and family in its meta record.

The payloads, the meta's physical figures and timings, and the manifest's
checksum and report are not compared. The resumed database must also pass
``shapedb verify`` (store.verify).

Each kill comes a random 0 to ``--max-wait`` seconds after the build has
committed at least one more task than before, so every run makes progress and
the kills land at any moment: during a task, between commits, or in one.

Usage: .venv/bin/python bench/bench_build_kills.py [--preset tiny] [--limit 30] [--kills 20] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import lmdb  # noqa: E402

from store import layout  # noqa: E402

SHAPEDB = [sys.executable, "-m", "shapedb.cli"]
RUN_BOUND = 900.0
"""Seconds one build run may take before the script gives up (a hung build)."""


def build_command(preset, out, limit, workers):
    """The ``shapedb build`` command line (list of str)."""
    return SHAPEDB + ["build", "--preset", preset, "--out", out, "--limit", str(limit), "--workers", str(workers),
                      "--no-progress"]


def _sub_dbs(txn, env, names):
    out = {}
    for name in names:
        try:
            out[name] = env.open_db(name, txn=txn, create=False)
        except lmdb.NotFoundError:
            out[name] = None
    return out


def committed(path):
    """Tasks committed (entries + failures, int) in a database being written; 0 before it exists."""
    if not os.path.isfile(os.path.join(path, "data.mdb")):
        return 0
    try:
        env = lmdb.open(path, readonly=True, lock=True, max_dbs=layout.MAX_DBS, subdir=True, create=False)
    except lmdb.Error:
        return 0
    try:
        with env.begin() as txn:
            dbs = _sub_dbs(txn, env, (layout.DB_META, layout.DB_FAILURES))
            return sum(txn.stat(db)["entries"] for db in dbs.values() if db is not None)
    finally:
        env.close()


def comparable(path):
    """What two builds of the same command must agree on (dict): ``entries`` and ``failures`` (sets of
    ids), ``descriptors`` ({id: raw record bytes}), ``names`` ({id: (name, family)})."""
    env = lmdb.open(path, readonly=True, lock=False, max_dbs=layout.MAX_DBS, subdir=True, create=False)
    try:
        with env.begin() as txn:
            dbs = _sub_dbs(txn, env, (layout.DB_META, layout.DB_DESCRIPTORS, layout.DB_FAILURES))
            descriptors = {layout.decode_id(k): bytes(v) for k, v in txn.cursor(db=dbs[layout.DB_DESCRIPTORS])}
            names = {}
            for k, v in txn.cursor(db=dbs[layout.DB_META]):
                meta = layout.unpack(bytes(v))
                names[layout.decode_id(k)] = (meta.get("name"), meta.get("family"))
            failures = {layout.decode_id(k) for k in txn.cursor(db=dbs[layout.DB_FAILURES]).iternext(values=False)}
    finally:
        env.close()
    return {"entries": set(names), "failures": failures, "descriptors": descriptors, "names": names}


def differences(a, b):
    """What differs between two ``comparable`` results (list of str; empty when equal)."""
    out = []
    for key in ("entries", "failures"):
        if a[key] != b[key]:
            out.append(f"{key}: {sorted(a[key] ^ b[key])} in one only")
    for key in ("descriptors", "names"):
        diff = sorted(i for i in a[key].keys() & b[key].keys() if a[key][i] != b[key][i])
        if diff:
            out.append(f"{key} differ for ids {diff}")
    return out


def kill_and_resume(command, out, total, kills, max_wait, rng):
    """Run ``command`` (writing ``out``, ``total`` tasks) and ``kill -9`` its process group up to ``kills``
    times, then rerun it to completion. Returns (kills landed, committed tasks before each kill, final exit code).
    """
    landed, before = 0, []
    while landed < kills:
        start = committed(out)
        if start >= total:
            break
        proc = subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + RUN_BOUND
        while committed(out) <= start and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(rng.uniform(0.0, max_wait))
        if proc.poll() is not None:
            break  # it finished (or failed) before the kill
        before.append(committed(out))
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        landed += 1
    final = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout=RUN_BOUND)
    return landed, before, final.returncode


def main(argv=None):
    from store.verify import verify_database

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--limit", type=int, default=30)
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-wait", type=float, default=1.0, help="seconds; the kill comes up to this long "
                    "after the next commit")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory(prefix="shapedb-kills-") as tmp:
        ref, out = os.path.join(tmp, "reference"), os.path.join(tmp, "killed")
        t0 = time.perf_counter()
        subprocess.run(build_command(args.preset, ref, args.limit, args.workers), check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        t_ref = time.perf_counter() - t0
        t0 = time.perf_counter()
        landed, before, code = kill_and_resume(build_command(args.preset, out, args.limit, args.workers), out,
                                               args.limit, args.kills, args.max_wait, rng)
        t_kill = time.perf_counter() - t0
        problems = verify_database(out)
        a, b = comparable(ref), comparable(out)
        diff = differences(a, b)
    print(f"preset {args.preset}, --limit {args.limit}, {args.workers} workers, seed {args.seed}")
    print(f"uninterrupted build: {t_ref:.1f} s; {len(a['entries'])} entries, {len(a['failures'])} failures")
    print(f"{landed} kill -9 landed (committed tasks at each: {before}); the resumed build exited {code}; "
          f"{t_kill:.1f} s in all")
    print(f"verify: {'sound' if not problems else problems}")
    same = sum(1 for i in a["descriptors"] if b["descriptors"].get(i) == a["descriptors"][i])
    print(f"entry ids equal: {a['entries'] == b['entries']}, failure ids equal: {a['failures'] == b['failures']}, "
          f"descriptor records byte-identical: {same} of {len(a['descriptors'])}")
    print("differences: " + ("none" if not diff else "; ".join(diff)))
    return 0 if not diff and not problems and code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
