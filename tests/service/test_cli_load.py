"""``shapedb load DIR --url A --url B ...``: the rolling load against three live servers.

Each server has its own root (the pointer file is per root) with copies of the tiny
database (served at start), ``second`` (tiny without one entry: another version),
``partly`` (a copy of ``second`` on the first and third server, a corrupt copy of tiny on
the second: the second server refuses it) and ``mixed`` (``second`` on the first server,
tiny elsewhere: sound, but another version than the first server loaded) and ``copy``
(a copy of tiny: the same manifest checksum in another directory). Every test starts from
tiny on every server.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import httpx
import pytest
from support import REPO, TOKEN, Server, copy_db, corrupt_db, derive_db, free_port, tiny_db

AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def dbs(tmp_path_factory):
    """The source databases: tiny, second (tiny without its first entry) and a corrupt copy of tiny."""
    base = tmp_path_factory.mktemp("cli-load-src")
    from store import DatabaseReader

    r = DatabaseReader(str(tiny_db()))
    first = next(i for i, _ in r.iter_descriptors())
    tiny_version = r.manifest["checksum"]
    r.close()
    manifest = derive_db(tiny_db(), base / "second", drop_ids=[first], name="second")
    corrupt_db(tiny_db(), base / "corrupt")
    assert manifest["checksum"] != tiny_version
    return {"tiny": tiny_db(), "second": base / "second", "corrupt": base / "corrupt",
            "tiny_version": tiny_version, "second_version": manifest["checksum"]}


@pytest.fixture(scope="module")
def servers(tmp_path_factory, dbs):
    base = tmp_path_factory.mktemp("cli-load")
    started = []
    try:
        for k in range(3):
            root = base / f"r{k + 1}"
            root.mkdir()
            copy_db(dbs["tiny"], root / "tiny")
            copy_db(dbs["second"], root / "second")
            copy_db(dbs["corrupt"] if k == 1 else dbs["second"], root / "partly")
            copy_db(dbs["second"] if k == 0 else dbs["tiny"], root / "mixed")
            copy_db(dbs["tiny"], root / "copy")
            started.append(Server(root / "tiny", root))
        yield started
    finally:
        for s in started:
            s.stop()


def serving(server) -> dict:
    """``/v1/info`` of ``server``: its database, swaps and when it loaded it."""
    return httpx.get(server.url + "/v1/info", timeout=30).json()


@pytest.fixture(autouse=True)
def on_tiny(servers, dbs):
    """Every server back on tiny (an admin load of each, directly) before each test."""
    for s in servers:
        deadline = time.monotonic() + 30
        while True:
            r = httpx.post(s.url + "/v1/admin/databases/load", json={"path": "tiny", "wait": True}, headers=AUTH,
                           timeout=120)
            if r.status_code != 409 or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        assert r.status_code == 200, r.text
        assert serving(s)["database"]["version"] == dbs["tiny_version"]


def shapedb_load(*args: str, token: str = TOKEN) -> tuple[int, dict | None, str]:
    """(exit status, the JSON summary on stdout, stderr) of ``shapedb load ARGS --token TOKEN``."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.pop("SHAPEDB_ADMIN_TOKEN", None)
    done = subprocess.run([sys.executable, "-m", "shapedb.cli", "load", *args, "--token", token], env=env,
                          capture_output=True, text=True, timeout=300)
    summary = json.loads(done.stdout) if done.stdout.strip() else None
    return done.returncode, summary, done.stderr


def urls(servers) -> list[str]:
    out = []
    for s in servers:
        out += ["--url", s.url]
    return out


def test_roll_loads_every_replica_one_after_the_other(servers, dbs):
    code, summary, err = shapedb_load("second", *urls(servers))
    assert code == 0, err
    assert summary["state"] == "done" and summary["error"] is None
    assert summary["database"] == {"name": "second", "version": dbs["second_version"]}
    assert [r["url"] for r in summary["replicas"]] == [s.url for s in servers]
    assert all(r["state"] == "new" and r["before"]["version"] == dbs["tiny_version"] for r in summary["replicas"])
    infos = [serving(s) for s in servers]
    assert all(i["database"]["version"] == dbs["second_version"] and i["path"] == "second" for i in infos)
    # One at a time: each server swapped after the one before it, in --url order, and its
    # "loading" line comes after the previous server's "serving" line.
    loaded = [i["loaded_at"] for i in infos]
    assert loaded == sorted(loaded)
    lines = err.splitlines()
    order = [next(n for n, line in enumerate(lines) if f"] {s.url}: {what}" in line)
             for s in servers for what in ("loading", "serving")]
    assert order == sorted(order), err


def test_single_url_is_a_roll_of_one(servers, dbs):
    code, summary, err = shapedb_load("second", "--url", servers[0].url)
    assert code == 0, err
    assert [r["state"] for r in summary["replicas"]] == ["new"]
    assert serving(servers[0])["database"]["version"] == dbs["second_version"]
    assert serving(servers[1])["database"]["version"] == dbs["tiny_version"]


def test_a_copy_of_the_served_database_is_loaded_and_said_to_be_the_same_version(servers, dbs):
    code, summary, err = shapedb_load("copy", *urls(servers[:2]))
    assert code == 0, err
    assert err.count("(the same version as before)") == 2
    assert [(i["path"], i["database"]["version"]) for i in map(serving, servers[:2])] == \
        [("copy", dbs["tiny_version"])] * 2


def test_a_refusal_stops_the_roll_and_leaves_the_rest_on_the_old_database(servers, dbs):
    swaps = [serving(s)["swaps"] for s in servers]
    code, summary, err = shapedb_load("partly", *urls(servers))
    assert code == 1, err
    assert summary["state"] == "stopped"
    assert summary["error"]["code"] == "refused" and summary["error"]["url"] == servers[1].url
    assert summary["error"]["status"] == 422 and summary["error"]["reason"] == "database_refused"
    assert "database_corrupt" in summary["error"]["message"]
    assert [r["state"] for r in summary["replicas"]] == ["new", "old", "old"]
    assert f"stopped at {servers[1].url}: refused: POST /v1/admin/databases/load answered 422 database_refused" in err
    assert f"on the new database second ({dbs['second_version']}): {servers[0].url}" in err
    assert (f"still on their old database: {servers[1].url} (tiny ({dbs['tiny_version']})), "
            f"{servers[2].url} (tiny ({dbs['tiny_version']}))") in err
    after = [serving(s) for s in servers]
    assert after[0]["database"]["version"] == dbs["second_version"] and after[0]["path"] == "partly"
    for info, before in zip(after[1:], swaps[1:]):
        assert info["database"]["version"] == dbs["tiny_version"] and info["path"] == "tiny"
        assert info["swaps"] == before  # the refused one kept its database, the third was never asked
    status = httpx.get(servers[1].url + "/v1/admin/databases/status", headers=AUTH, timeout=30).json()
    assert status["load"]["state"] == "failed" and status["load"]["error"]["code"] == "database_corrupt"


def test_another_version_on_a_later_replica_stops_the_roll(servers, dbs):
    code, summary, err = shapedb_load("mixed", *urls(servers))
    assert code == 1, err
    assert summary["error"]["code"] == "version_mismatch" and summary["error"]["url"] == servers[1].url
    assert [r["state"] for r in summary["replicas"]] == ["new", "other", "old"]
    assert [serving(s)["path"] for s in servers] == ["mixed", "mixed", "tiny"]


@pytest.mark.parametrize("case", ["unreachable", "wrong_token", "forbidden_path", "missing_dir"])
def test_nothing_or_only_what_answered_yes_is_loaded(servers, dbs, case):
    swaps = [serving(s)["swaps"] for s in servers]
    if case == "unreachable":  # checked before anything is loaded
        code, summary, err = shapedb_load("second", *urls(servers[:2]), "--url", f"http://127.0.0.1:{free_port()}")
        assert code == 2 and summary["error"]["code"] == "unreachable", err
        assert "nothing was loaded" in err
    elif case == "wrong_token":
        code, summary, err = shapedb_load("second", *urls(servers), token="x" * len(TOKEN))
        assert code == 1 and summary["error"]["reason"] == "forbidden" and summary["error"]["status"] == 403, err
        assert summary["error"]["url"] == servers[0].url and "nothing was loaded" in err
    elif case == "forbidden_path":
        code, summary, err = shapedb_load("../r2/second", *urls(servers))
        assert code == 1 and summary["error"]["reason"] == "path_forbidden", err
        assert "still on their old database" in err
    else:
        code, summary, err = shapedb_load("absent", *urls(servers))
        assert code == 1 and summary["error"]["reason"] == "database_refused", err
    assert all(r["state"] == "old" for r in summary["replicas"])
    for s, before in zip(servers, swaps):
        info = serving(s)
        assert info["database"]["version"] == dbs["tiny_version"] and info["swaps"] == before


def test_usage_errors(servers):
    code, summary, err = shapedb_load("second", "--url", servers[0].url, "--url", servers[0].url + "/")
    assert code == 2 and summary is None and "named twice" in err
