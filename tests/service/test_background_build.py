"""``shapedb serve --build`` (service/autobuild.py) against a real server: the starter database is
served at once, the build's progress shows in /readyz and /v1/info, the built database is swapped
in through the pointer file once it is complete and verified, a failed build leaves the starter
served, and stopping the server stops the build.

References: the built database's own manifest (read with the store's reader) and the build's
process table entry, not what the server printed.
"""

from __future__ import annotations

import json
import os
import time

import pytest

from service.settings import BUILD_RECORD_NAME
from store import DatabaseReader
from tests.service.support import Server, copy_db, make_root

SWAP_BOUND = 240.0
"""Seconds for a 2-task background build, its verification and the swap (a loaded 2-core machine)."""


def build_args(root, *extra):
    return ("--build", "tiny", "--starter", str(root / "starter"), "--build-workers", "2", *extra)


def poll(http, until, bound=SWAP_BOUND):
    """GET /readyz until ``until(body)``; every body seen (list of dict)."""
    seen = []
    deadline = time.monotonic() + bound
    while time.monotonic() < deadline:
        body = http.get("/readyz").json()
        seen.append(body)
        if until(body):
            return seen
        time.sleep(0.2)
    raise AssertionError(f"not reached within {bound} s; last /readyz: {seen[-1] if seen else None}")


@pytest.fixture()
def root(tmp_path):
    base, tiny = make_root(tmp_path)
    os.rename(tiny, base / "starter")
    return base


def test_starter_served_then_built_database_swapped_in(root):
    full = root / "full"
    with Server(full, root, token=None, args=build_args(root, "--build-limit", "2")) as s, s.client() as http:
        first = http.get("/readyz").json()
        assert first["status"] == "ready" and first["path"] == "starter"
        assert first["build"]["state"] in ("starting", "building") and first["build"]["path"] == "full"
        assert first["build"]["preset"] == "tiny"
        assert http.get("/v1/entries/0").status_code == 200  # the starter answers while the build runs
        seen = poll(http, lambda b: b["path"] == "full")
        last = seen[-1]
        reader = DatabaseReader(full)
        manifest = reader.manifest
        reader.close()
        assert last["database"] == {"name": manifest["name"], "version": manifest["checksum"]}
        assert last["entries"] == manifest["entries"] == 2
        assert last["build"]["state"] == "done" and last["build"]["error"] is None
        assert last["build"]["done"] == last["build"]["total"] == manifest["entries"] + manifest["failures"]
        # progress only moves forward, through the documented states, and never past its total
        order = ["starting", "building", "built", "verifying", "done"]
        states = [b["build"]["state"] for b in seen]
        assert [order.index(x) for x in states] == sorted(order.index(x) for x in states)
        dones = [b["build"]["done"] for b in seen if b["build"]["state"] == "building"]
        assert dones == sorted(dones) and all(d <= 2 for d in dones)
        assert all(b["build"]["total"] == 2 for b in seen if b["build"]["state"] != "starting")
        info = http.get("/v1/info").json()
        assert info["path"] == "full" and info["build"]["state"] == "done"
        assert info["database"]["version"] == manifest["checksum"]


def test_failed_build_leaves_the_starter_served(root):
    bad = root / "bad"
    bad.mkdir()
    (bad / "data.mdb").write_bytes(b"not an LMDB file " * 512)
    with Server(bad, root, token=None, args=build_args(root)) as s, s.client() as http:
        last = poll(http, lambda b: b["build"]["state"] == "failed")[-1]
        assert last["path"] == "starter"
        assert "MDB_INVALID" in last["build"]["error"]  # the builder's own reason: not an LMDB file
        assert http.get("/v1/entries/0").status_code == 200
        info = http.get("/v1/info").json()
        assert info["path"] == "starter" and info["build"]["state"] == "failed"


def test_complete_database_is_served_without_a_build(root):
    copy_db(root / "starter", root / "full")
    (root / BUILD_RECORD_NAME).write_text(json.dumps({"state": "building", "done": 1, "total": 9}))  # stale
    with Server(root / "full", root, token=None, args=build_args(root)) as s, s.client() as http:
        body = http.get("/readyz").json()
        assert body["path"] == "full" and body["build"] is None
        assert http.get("/v1/info").json()["build"] is None
    assert not (root / BUILD_RECORD_NAME).exists()


def test_stopping_the_server_stops_the_build(root):
    s = Server(root / "full", root, token=None, args=build_args(root, "--build-limit", "40"))
    try:
        with s.client() as http:
            pid = poll(http, lambda b: b["build"]["state"] == "building")[-1]["build"]["pid"]
        os.kill(pid, 0)  # the build runs
    finally:
        s.stop()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.2)
    else:
        raise AssertionError(f"the build (pid {pid}) still runs after the server stopped")
    record = json.loads((root / BUILD_RECORD_NAME).read_text())
    assert record["state"] == "failed" and "stopped" in record["error"]
