"""The files under a running server (docs/api.md, "The files under a running server").

One real ``shapedb serve --workers 2`` for the module. Each fault test first
loads a fresh copy of the tiny database (admin load), breaks its files the
way an operator or a disk would, checks what every worker answers, then loads
a good copy and checks that every worker recovers. References: the worker
pids (``shapedb_worker_info`` of /metrics) and the process table (a crash
changes a pid; the master's process must live on), the typed error body of
every answer (no 500, no dropped connection), the version and bytes the
served database had before the fault, and LMDB's own reader table
(``Environment.readers()``: the pid of every process holding a slot).

Bounds (not timings of the code, upper limits for the test to give up):
``SETTLE_BOUND`` seconds for both workers to show the expected state (one
poll interval, 0.5 s, or a worker restart by uvicorn on a loaded machine).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time

import httpx
import lmdb
import msgpack
import pytest
from support import MSGPACK, TOKEN, Server, copy_db, derive_db, make_root, tiny_db

from service.errors import error_status
from service.state import LoadedDatabase
from shapedb.geometry import describe
from shapedb.wire import descriptor_to_wire
from store import DatabaseReader, layout
from tests.builder.processes import running
from tests.conftest import reference_shapes

AUTH = {"Authorization": f"Bearer {TOKEN}"}
SETTLE_BOUND = 60.0
WORKERS = 2
TYPED_503 = {"database_unavailable", "readers_full", "not_ready"}
CATCH_TRIES = 300

FILLER = r"""
import sys, lmdb
env = lmdb.open(sys.argv[1], readonly=True, lock=True, max_dbs=8, max_readers=int(sys.argv[2]), subdir=True,
                create=False)
txns = []
def fill():
    while True:
        try:
            txns.append(env.begin())
        except lmdb.ReadersFullError:
            return
fill()
print(len(txns), flush=True)
sys.stdin.read()
"""
"""A process that holds every free slot of a database's reader table in read transactions
(argv: directory, max_readers if it is the first to open it); prints how many it took."""


def start_filler(path, max_readers: int = 8) -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen([sys.executable, "-c", FILLER, str(path), str(max_readers)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if not line.strip().isdigit():
        proc.kill()
        raise AssertionError(f"the filler did not start: {line!r}")
    return proc, int(line)


def kill9(proc: subprocess.Popen) -> None:
    proc.kill()
    proc.wait(10)


def table_pids(path) -> set[int]:
    """Pids holding a slot of the reader table of ``path`` (LMDB's own listing; takes no slot)."""
    env = lmdb.open(str(path), readonly=True, lock=True, max_dbs=layout.MAX_DBS, subdir=True, create=False)
    try:
        return {int(line.split()[0]) for line in env.readers().splitlines()[1:] if line.strip()}
    finally:
        env.close()


def query_body(db_dir) -> bytes:
    """A msgpack descriptor query with physics (the compiled path answers it)."""
    r = DatabaseReader(str(db_dir))
    grid = int(r.manifest["grid"])
    r.close()
    v, f = next(iter(reference_shapes().values()))
    desc = descriptor_to_wire(describe(v, f, kind="improved_voxel", grid=grid, occupancy="surface"), True)
    return msgpack.packb({"descriptor": desc}, use_bin_type=True)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    base, db = make_root(tmp_path_factory.mktemp("files"))
    r = DatabaseReader(str(db))
    ids = [i for i, _ in r.iter_descriptors()]
    entry = ids[0]
    ref = {"version": r.manifest["checksum"], "entry": entry, "physics": r.payload_bytes(entry)}
    r.close()
    ref["query"] = query_body(db)
    derive_db(db, base / "second", drop_ids=[ids[-1]], name="second")  # another version holding ``entry``
    copy_db(db, base / "good")
    r = DatabaseReader(str(base / "second"))
    ref["second_version"] = r.manifest["checksum"]
    r.close()
    return base, ref


@pytest.fixture(scope="module")
def server(root):
    base, _ = root
    with Server(base / "tiny", base, workers=WORKERS) as s:
        yield s


# ------------------------------------------------------------------ probing

def answer(r: httpx.Response) -> tuple[int, str | None]:
    """(status, error code or None) of a response, after checking that an error is typed."""
    if r.status_code < 400:
        return r.status_code, None
    body = msgpack.unpackb(r.content) if r.headers["content-type"].startswith(MSGPACK) else r.json()
    err = body["error"]
    assert isinstance(err["code"], str) and isinstance(err["message"], str), body
    assert r.status_code == 503 and err["code"] in TYPED_503, (r.status_code, body)
    return r.status_code, err["code"]


def visit(server, ref) -> dict:
    """Every route that reads the database, on one new connection (so one worker)."""
    with server.client() as http:
        pid = int(re.search(r'shapedb_worker_info\{pid="(\d+)"\}', http.get("/metrics").text).group(1))
        out = {"pid": pid, "healthz": answer(http.get("/healthz"))}
        r = http.get("/readyz")
        out["readyz"] = answer(r)
        out["ready"] = r.json() if r.status_code == 200 else r.json()["error"]
        r = http.get("/v1/info")
        out["info"] = answer(r)
        out["info_body"] = r.json() if r.status_code == 200 else None
        out["meta"] = answer(http.get(f"/v1/entries/{ref['entry']}"))
        r = http.get(f"/v1/entries/{ref['entry']}/physics")
        out["physics"] = answer(r)
        out["physics_bytes"] = r.content if r.status_code == 200 else None
        mp = {"Content-Type": MSGPACK, "Accept": MSGPACK}
        out["match"] = answer(http.post("/v1/match", content=ref["query"], headers=mp))
        batch = msgpack.packb({"queries": [msgpack.unpackb(ref["query"])] * 2}, use_bin_type=True)
        r = http.post("/v1/match/batch", content=batch, headers=mp)
        out["batch"] = answer(r)
        if r.status_code == 200:  # a slot's error must be typed too
            slots = [s.get("error", {}).get("code") for s in msgpack.unpackb(r.content)["results"]]
            out["batch_slots"] = slots
    return out


def settle(server, ref, ok, bound: float = SETTLE_BOUND) -> dict[int, dict]:
    """New connections until each of the two workers' latest visit satisfies ``ok(visit)``;
    ``{pid: visit}``. Every visit on the way is checked (typed answers only)."""
    latest: dict[int, dict] = {}
    deadline = time.monotonic() + bound
    while time.monotonic() < deadline:
        v = visit(server, ref)
        latest[v["pid"]] = v
        alive = {p: x for p, x in latest.items() if running(p)}
        if len(alive) >= WORKERS and all(ok(x) for x in alive.values()):
            assert server.proc.poll() is None, server.output()
            return alive
        time.sleep(0.05)
    raise AssertionError(f"the workers did not settle: { {p: strip(v) for p, v in latest.items()} }\n{server.output()}")


def strip(v: dict) -> dict:
    return {k: x for k, x in v.items() if k not in ("physics_bytes", "info_body")}


def admin_load(server, path) -> httpx.Response:
    with server.client() as http:
        return http.post("/v1/admin/databases/load", json={"path": str(path), "wait": True}, headers=AUTH)


def serving(path_name: str, version: str | None = None):
    def ok(v):
        info = v["info_body"]
        return (v["readyz"] == (200, None) and v["ready"]["status"] == "ready" and info is not None
                and info["path"] == path_name and (version is None or info["database"]["version"] == version))
    return ok


def reads_all(v: dict, status: int, code: str | None) -> bool:
    return all(v[k] == (status, code) for k in ("meta", "physics", "match", "batch"))


@pytest.fixture()
def served(server, root, request):
    """A fresh copy of the tiny database, served by both workers; its name (under the root)."""
    base, ref = root
    name = request.node.name.replace("[", "-").rstrip("]")
    copy_db(tiny_db(), base / name)
    r = admin_load(server, name)
    assert r.status_code == 200, r.text
    settle(server, ref, serving(name))
    yield name
    for d in (base / name, base / f"{name}.old"):
        if d.exists():
            os.chmod(d, 0o755)


def recover(server, root) -> None:
    """An admin load of a good copy: both workers serve it, every route answers 200."""
    base, ref = root
    r = admin_load(server, "good")
    assert r.status_code == 200, r.text
    got = settle(server, ref, lambda v: serving("good")(v) and reads_all(v, 200, None))
    assert all(v["physics_bytes"] == ref["physics"] for v in got.values())


def worker_pids(server, ref) -> set[int]:
    return set(settle(server, ref, lambda v: True))


# ------------------------------------------------------------------ faults

def test_directory_deleted(server, root, served):
    """rm -rf: the open files stay intact and are still served; /readyz and /v1/info say so."""
    base, ref = root
    before = worker_pids(server, ref)
    shutil.rmtree(base / served)
    got = settle(server, ref, lambda v: v["ready"].get("files", {}).get("state") == "deleted")
    for v in got.values():
        assert v["ready"]["status"] == "degraded" and v["info_body"]["files"]["state"] == "deleted"
        assert reads_all(v, 200, None) and v["physics_bytes"] == ref["physics"]
        assert v["info_body"]["database"]["version"] == ref["version"]
    assert set(got) == before
    recover(server, root)


@pytest.mark.parametrize("size", ["zero", "half"])
def test_data_truncated_in_place(server, root, served, size):
    """Truncated: no SIGBUS, every read a typed 503, the workers alive; reloading the same directory once
    its file is restored in place (same lock.mdb: the lost environment is drained first) works too."""
    base, ref = root
    before = worker_pids(server, ref)
    data = base / served / "data.mdb"
    good = data.read_bytes()
    os.truncate(data, 0 if size == "zero" else len(good) // 2)
    got = settle(server, ref, lambda v: reads_all(v, 503, "database_unavailable"))
    for v in got.values():
        assert v["readyz"] == (503, "database_unavailable") and "truncated" in v["ready"]["message"]
        assert v["info"] == (503, "database_unavailable") and v["healthz"] == (200, None)
    assert set(got) == before, "a worker died"
    if size == "half":
        with open(data, "r+b") as fh:  # the same inode, its bytes back
            fh.write(good)
        r = admin_load(server, served)
        assert r.status_code == 200, r.text
        got = settle(server, ref, lambda v: serving(served, ref["version"])(v) and reads_all(v, 200, None))
        assert set(got) == before
    recover(server, root)


def test_directory_replaced_by_rename(server, root, served):
    """mv DIR DIR.old; mv OTHER DIR: the old files are still served (degraded: replaced); an admin load
    of the same path serves the new database."""
    base, ref = root
    copy_db(base / "second", base / f"{served}.new")
    os.rename(base / served, base / f"{served}.old")
    os.rename(base / f"{served}.new", base / served)
    got = settle(server, ref, lambda v: v["ready"].get("files", {}).get("state") == "replaced")
    for v in got.values():
        assert v["ready"]["status"] == "degraded" and reads_all(v, 200, None)
        assert v["info_body"]["database"]["version"] == ref["version"] and v["physics_bytes"] == ref["physics"]
    r = admin_load(server, served)
    assert r.status_code == 200, r.text
    settle(server, ref, serving(served, ref["second_version"]))
    recover(server, root)


def test_data_overwritten_with_garbage_in_place(server, root, served):
    """The same inode rewritten with random bytes (size kept): its pages cannot be trusted, typed 503."""
    base, ref = root
    data = base / served / "data.mdb"
    n = data.stat().st_size
    with open(data, "r+b") as fh:
        fh.write(os.urandom(n))
    got = settle(server, ref, lambda v: reads_all(v, 503, "database_unavailable"))
    assert all("written while served" in v["ready"]["message"] for v in got.values())
    recover(server, root)


def test_data_replaced_by_garbage_file(server, root, served):
    """os.replace(garbage, data.mdb): the old inode is served (degraded: replaced); loading the path
    is refused with the reason (422), and a good copy recovers."""
    base, ref = root
    data = base / served / "data.mdb"
    tmp = base / served / "garbage.tmp"
    tmp.write_bytes(os.urandom(data.stat().st_size))
    os.replace(tmp, data)
    got = settle(server, ref, lambda v: v["ready"].get("files", {}).get("state") == "replaced")
    assert all(reads_all(v, 200, None) and v["physics_bytes"] == ref["physics"] for v in got.values())
    r = admin_load(server, served)
    assert r.status_code == 422 and r.json()["error"]["code"] == "database_refused", r.text
    recover(server, root)


def test_chmod_000(server, root, served):
    """chmod 000 on data.mdb and its directory: the open descriptors keep serving; root ignores the mode
    bits (a new open works), another user can no longer reach the path (degraded: inaccessible)."""
    base, ref = root
    os.chmod(base / served / "data.mdb", 0)
    os.chmod(base / served, 0)
    as_root = os.geteuid() == 0
    want = "ok" if as_root else "inaccessible"
    got = settle(server, ref, lambda v: v["ready"].get("files", {}).get("state") == want)
    assert all(reads_all(v, 200, None) for v in got.values())
    r = admin_load(server, "good")
    assert r.status_code == 200, r.text
    r = admin_load(server, served)
    assert r.status_code == (200 if as_root else 422), r.text
    recover(server, root)


def test_worker_killed_by_sigbus_restarts_refusing_the_truncated_file(server, root, served):
    """The residual window: a truncation between the check and the copy kills the worker (SIGBUS). uvicorn
    restarts it; it comes up refusing the truncated file with a typed 503 and answers /healthz; the
    master lives on; an admin load of a good copy recovers both workers."""
    base, ref = root
    before = worker_pids(server, ref)
    data = base / served / "data.mdb"
    os.truncate(data, data.stat().st_size // 2)
    victim = min(before)
    os.kill(victim, signal.SIGBUS)  # what the kernel sends on a read past the end of the file
    got = settle(server, ref, lambda v: v["pid"] != victim and v["readyz"] == (503, "database_unavailable"))
    assert victim not in got and server.proc.poll() is None
    new = (set(got) - before).pop()
    for v in got.values():  # /v1/match names no reason without a database (service/routers/match.py)
        assert all(v[k][0] == 503 for k in ("meta", "physics", "match", "batch")), strip(v)
    assert "was refused" in got[new]["ready"]["message"] and "truncated" in got[new]["ready"]["message"]
    assert got[new]["healthz"] == (200, None)
    recover(server, root)


def test_full_reader_table_is_a_typed_503_and_a_killed_holders_slots_are_reclaimed(server, root, served):
    """A live process holds every slot of the reader table: every read answers 503 ``readers_full``
    (the workers hold a slot only while they read), /readyz stays 200. Once that process is killed
    with SIGKILL, the workers clear its slots (their watcher, or the next read's retry) and answer
    200; each slot is cleared once (``readers.stale_cleared`` of /v1/info)."""
    base, ref = root
    path = base / served
    filler, taken = start_filler(path)
    try:
        got = settle(server, ref, lambda v: reads_all(v, 503, "readers_full"))
        assert all(v["readyz"] == (200, None) for v in got.values())
        assert taken == got.popitem()[1]["info_body"]["readers"]["slots"]
    finally:
        kill9(filler)
    settle(server, ref, lambda v: reads_all(v, 200, None))
    assert filler.pid not in table_pids(path)
    got = settle(server, ref, lambda v: True)  # /v1/info read after the sweep (a visit reads it first)
    assert sum(v["info_body"]["readers"]["stale_cleared"] for v in got.values()) == taken
    recover(server, root)


def test_a_worker_killed_during_a_read_leaves_no_stale_slot(server, root, served):
    """kill -9 of a worker inside a read transaction (caught there: both workers stopped with SIGSTOP
    while batches of physics reads run, and one that LMDB's table lists is killed) leaves its slot in
    the reader table; the survivor's watcher (or the replacement's open) clears it, and the
    replacement serves."""
    base, ref = root
    path = base / served
    before = worker_pids(server, ref)
    batch = msgpack.packb({"queries": [msgpack.unpackb(ref["query"])] * 16}, use_bin_type=True)
    stop = threading.Event()

    def hammer():
        while not stop.is_set():
            with contextlib.suppress(httpx.HTTPError), server.client() as http:
                http.post("/v1/match/batch", content=batch, headers={"Content-Type": MSGPACK, "Accept": MSGPACK})

    threads = [threading.Thread(target=hammer) for _ in range(3)]
    for t in threads:
        t.start()
    victim = None
    try:
        for _ in range(CATCH_TRIES):
            for pid in before:
                os.kill(pid, signal.SIGSTOP)
            holding = before & table_pids(path)
            victim = min(holding) if holding else None
            if victim is not None:
                os.kill(victim, signal.SIGKILL)
            for pid in before - {victim}:
                os.kill(pid, signal.SIGCONT)
            if victim is not None:
                break
            time.sleep(0.02)
    finally:
        stop.set()
        for t in threads:
            t.join(30)
    # Stopped, it could not release the slot the table listed: it died holding it.
    assert victim is not None, f"no worker was stopped inside a read transaction in {CATCH_TRIES} tries"
    deadline = time.monotonic() + SETTLE_BOUND
    while victim in table_pids(path) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert victim not in table_pids(path), "the dead worker's slot was not cleared"
    got = settle(server, ref, lambda v: v["pid"] != victim and serving(served)(v) and reads_all(v, 200, None))
    assert victim not in got and server.proc.poll() is None
    cleared = {pid: v["info_body"]["readers"]["stale_cleared"] for pid, v in got.items()}
    assert sum(cleared.values()) >= 1, (f"slot of {victim} cleared, but no worker counts it: {cleared}, "
                                        f"workers before {sorted(before)}\n{server.output()[-4000:]}")
    recover(server, root)


# ------------------------------------------------------------------ in process

def test_reader_refuses_a_truncated_file_at_open(tmp_path):
    db = copy_db(tiny_db(), tmp_path / "t")
    n = (db / "data.mdb").stat().st_size
    os.truncate(db / "data.mdb", n // 2)
    with pytest.raises(Exception) as info:
        DatabaseReader(str(db))
    assert info.value.code == "database_corrupt" and "truncated" in str(info.value)


def test_a_full_reader_table_is_a_typed_503_and_dead_slots_are_reclaimed(tmp_path):
    """In process: a read finding every slot held by a live process is refused with 503 ``readers_full``
    after one sweep; once that process is killed, the next read clears its slots and succeeds."""
    path = copy_db(tiny_db(), tmp_path / "r")
    db = LoadedDatabase(path, max_readers=4)  # the first to open it: the table has 4 slots
    filler = None
    try:
        entry = int(next(iter(db.indexes.values())).row_ids[0])
        filler, taken = start_filler(path)
        assert taken == db.reader.reader_slots == 4  # a read transaction's slot is freed when it ends
        with pytest.raises(lmdb.ReadersFullError) as info:
            db.payload_bytes(entry)
        assert error_status(info.value)[:2] == (503, "readers_full")
        kill9(filler)
        assert db.payload_bytes(entry) == DatabaseReader.payload_bytes.__get__(db.reader)(entry)
        assert db.reader.stale_readers_cleared == taken
    finally:
        if filler is not None and filler.poll() is None:
            kill9(filler)
        db.retire()
