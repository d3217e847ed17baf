"""Admin routes: auth, path confinement, hot swap under load, refusal of a corrupt database,
``shapedb load``, and switching of every worker with ``--workers 2``.

Bounds (not timings of the code, upper limits for the test to give up):
``SWITCH_BOUND`` seconds for every worker to report the new version.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import msgpack
import pytest
from support import REPO, TOKEN, Server, copy_db, corrupt_db, derive_db, make_root, tiny_db

from shapedb.geometry import describe
from shapedb.wire import descriptor_to_wire
from tests.conftest import reference_shapes

MSGPACK = "application/msgpack"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
SWITCH_BOUND = 60.0


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """A root with the tiny DB, a derived DB (one entry fewer: another version) and a corrupt copy."""
    root, db = make_root(tmp_path_factory.mktemp("admin"))
    from store import DatabaseReader

    r = DatabaseReader(str(db))
    ids = [i for i, _ in r.iter_descriptors()]
    r.close()
    manifest = derive_db(db, root / "second", drop_ids=[ids[0]], name="second")
    corrupt_db(db, root / "corrupt")
    (root / "empty").mkdir()
    return {"root": root, "tiny": db, "second": root / "second", "corrupt": root / "corrupt",
            "second_version": manifest["checksum"]}


@pytest.fixture(scope="module")
def server(root):
    with Server(root["tiny"], root["root"]) as s:
        yield s


def version(http):
    return http.get("/v1/info").json()["database"]["version"]


def load(http, path, wait=True, headers=AUTH):
    return http.post("/v1/admin/databases/load", json={"path": str(path), "wait": wait}, headers=headers)


def query_body():
    v, f = reference_shapes()["box"]
    return msgpack.packb({"descriptor": descriptor_to_wire(describe(v, f), True), "include_physics": True},
                         use_bin_type=True)


def test_admin_off_without_token(tmp_path):
    base, db = make_root(tmp_path)
    derive_db(db, base / "second", drop_ids=[])
    with Server(db, base, token=None) as s, s.client() as http:
        for headers in ({}, AUTH):
            r = load(http, "second", headers=headers)
            assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"
            assert http.get("/v1/admin/databases/status", headers=headers).status_code == 404


def test_admin_auth(server):
    with server.client() as http:
        r = load(http, "second", headers={})
        assert r.status_code == 401 and r.json()["error"]["code"] == "unauthorized"
        assert r.headers["www-authenticate"] == "Bearer"
        assert load(http, "second", headers={"Authorization": "Basic abc"}).status_code == 401
        r = load(http, "second", headers={"Authorization": "Bearer " + "x" * len(TOKEN)})
        assert r.status_code == 403 and r.json()["error"]["code"] == "forbidden"
        assert load(http, "second", headers={"Authorization": "Bearer " + TOKEN[:-1]}).status_code == 403
        assert http.get("/v1/admin/databases/status").status_code == 401
        assert http.get("/v1/admin/databases/status", headers=AUTH).status_code == 200


def test_admin_paths_stay_under_root(server, root, tmp_path):
    outside = copy_db(tiny_db(), tmp_path / "outside")
    os.symlink(outside, root["root"] / "link-out")
    with server.client() as http:
        before = version(http)
        for path in ("..", "../..", "/etc", str(outside), "link-out", "tiny/../../x", ".", str(root["root"])):
            r = load(http, path)
            assert r.status_code == 403 and r.json()["error"]["code"] == "path_forbidden", path
        for path in ("empty", "missing"):
            r = load(http, path)
            assert r.status_code == 422 and r.json()["error"]["code"] == "database_refused", path
        r = http.post("/v1/admin/databases/load", content=b"{", headers={**AUTH, "Content-Type": "application/json"})
        assert r.status_code == 400
        r = http.post("/v1/admin/databases/load", json={"path": 3}, headers=AUTH)
        assert r.status_code == 422
        assert version(http) == before


def test_corrupt_database_refused_old_keeps_serving(server, root):
    with server.client() as http:
        before = version(http)
        r = load(http, "corrupt")
        assert r.status_code == 422
        err = r.json()["error"]
        assert err["code"] == "database_refused" and "database_corrupt" in err["message"]
        assert "sha256" in err["message"] or "checksum" in err["message"]
        assert version(http) == before
        # background variant: 202, then the status says why
        r = load(http, "corrupt", wait=False)
        assert r.status_code == 202 and r.json()["status_url"] == "/v1/admin/databases/status"
        deadline = time.monotonic() + SWITCH_BOUND
        while time.monotonic() < deadline:
            st = http.get("/v1/admin/databases/status", headers=AUTH).json()
            if st["load"]["state"] != "loading":
                break
            time.sleep(0.1)
        assert st["load"]["state"] == "failed" and st["load"]["error"]["code"] == "database_corrupt"
        assert st["current"]["version"] == before
        assert http.post("/v1/match", content=query_body(),
                         headers={"Content-Type": MSGPACK}).status_code == 200


def test_hot_swap_under_concurrent_queries(server, root):
    body = query_body()
    stop = threading.Event()
    results = {"ok": 0, "failed": [], "versions": set()}
    lock = threading.Lock()

    def hammer():
        with server.client() as http:
            while not stop.is_set():
                try:
                    r = http.post("/v1/match", content=body, headers={"Content-Type": MSGPACK, "Accept": MSGPACK})
                    ok = r.status_code == 200
                    v = msgpack.unpackb(r.content)["database"]["version"] if ok else None
                except Exception as exc:  # noqa: BLE001 - any failure counts
                    ok, v = False, repr(exc)
                with lock:
                    if ok:
                        results["ok"] += 1
                        results["versions"].add(v)
                    else:
                        results["failed"].append((r.status_code, r.content[:200]) if v is None else v)

    threads = [threading.Thread(target=hammer, daemon=True) for _ in range(4)]
    with server.client() as http:
        first = version(http)
        for t in threads:
            t.start()
        try:  # a failed load must stop the threads too, or the session never ends
            time.sleep(0.5)
            for target, want in (("second", root["second_version"]), ("tiny", first),
                                 (str(root["second"]), root["second_version"])):
                r = load(http, target)
                assert r.status_code == 200, r.text
                assert r.json()["current"]["version"] == want
                assert version(http) == want
                time.sleep(0.5)
        finally:
            stop.set()
            for t in threads:
                t.join(30)
        assert results["failed"] == []
        assert results["ok"] > 0 and results["versions"] == {first, root["second_version"]}
        assert version(http) == root["second_version"]
        assert http.get("/metrics").text.count("shapedb_database_info{") == 1


def test_shapedb_load_cli(server, root):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cmd = [sys.executable, "-m", "shapedb.cli", "load", "tiny", "--url", server.url, "--token", TOKEN]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    with server.client() as http:
        assert http.get("/v1/info").json()["path"] == "tiny"
    bad = subprocess.run(cmd[:4] + ["corrupt"] + cmd[5:], env=env, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1 and "database_refused" in bad.stderr
    wrong = subprocess.run(cmd[:-1] + ["y" * 20], env=env, capture_output=True, text=True, timeout=120)
    assert wrong.returncode == 1 and "forbidden" in wrong.stderr


def test_two_workers_both_switch(root, tmp_path):
    """--workers 2: the admin route writes the pointer file, the other worker polls it and swaps."""
    base, db = make_root(tmp_path)  # a root of its own: the pointer file is per root
    copy_db(root["second"], base / "second")
    with Server(db, base, workers=2) as s:
        first = None
        seen = {}
        deadline = time.monotonic() + SWITCH_BOUND
        while len(seen) < 2 and time.monotonic() < deadline:
            with s.client() as http:  # a new connection each time: the kernel spreads them over workers
                info = http.get("/v1/info").json()
            seen[info["pid"]] = info["database"]["version"]
            first = info["database"]["version"]
        assert len(seen) == 2, "only one worker answered"
        with s.client() as http:
            r = load(http, "second")
            assert r.status_code == 200, r.text
        latest = {}
        deadline = time.monotonic() + SWITCH_BOUND
        while time.monotonic() < deadline:
            with s.client() as http:
                info = http.get("/v1/info").json()
            latest[info["pid"]] = info["database"]["version"]
            if set(latest) == set(seen) and set(latest.values()) == {root["second_version"]}:
                break
            time.sleep(0.05)
        assert set(latest) >= set(seen) and set(latest.values()) == {root["second_version"]}, (latest, first)


def test_old_environment_closes_after_its_last_lease(root, tmp_path):
    """In-process: a lease taken before a swap keeps the old LMDB env open until released."""
    from service.state import DatabaseState, LoadedDatabase

    a = LoadedDatabase(copy_db(tiny_db(), tmp_path / "a"), max_readers=8)
    b = LoadedDatabase(copy_db(root["second"], tmp_path / "b"), max_readers=8)
    state = DatabaseState()
    state.swap(a)
    with state.lease() as old:
        assert old is a
        state.swap(b)
        with state.lease() as new:
            assert new is b
        assert not a.closed and state.is_open(a.path)
        entry = next(iter(a.indexes.values())).row_ids[0]
        assert a.reader.payload_bytes(int(entry))  # still readable in flight
    assert a.closed and not state.is_open(a.path)
    state.close()
    assert b.closed
