"""Replicas behind a real reverse proxy: the configurations, the staging scripts, and a
rolling load under a closed-loop load through the proxy with no failed request.

Real processes (bench/bench_replicas.py's ``Fleet``): two ``shapedb serve`` replicas
(``--workers 1``, each with its own root, started by docker/replica-start.sh) behind nginx
or HAProxy (the configuration rendered from docker/*.in by docker/render-proxy.py, run in
the foreground in a temporary prefix). Without nginx or HAProxy these tests skip, saying
so, except in CI (``CI=true``), where they fail: ``bash tests/install-test-tools.sh nginx haproxy``
installs both.

Bounds, not timings: ``LOAD_SECONDS`` of load per proxy, the roll started after
``ROLL_AT`` seconds; the test asserts no failed request and both replicas on the new
database, never a latency.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import httpx
import pytest
import yaml
from support import copy_db, corrupt_db, derive_db, tiny_db

from bench.bench_replicas import (
    DOCKER,
    TOKEN,
    Fleet,
    Replica,
    common_entry_ids,
    load_with_kill,
    load_with_rolls,
    manifest_of,
    proxy_binary,
    workload,
)

LOAD_SECONDS = 10.0
ROLL_AT = 3.0
CONCURRENCY = 8


def need(kind: str) -> str:
    """The proxy's binary; skip (fail in CI) when it is not installed."""
    found = proxy_binary(kind)
    if found is None:
        msg = f"{kind} is not installed (bash tests/install-test-tools.sh nginx haproxy installs them)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg + "; CI=true: it must run")
        pytest.skip(msg)
    return found


def render(*args: str) -> str:
    done = subprocess.run([sys.executable, str(DOCKER / "render-proxy.py"), *args], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.fixture
def scratch():
    """A temporary directory nginx's workers can enter (tempfile, 0755: not pytest's 0700 tree)."""
    d = Path(tempfile.mkdtemp(prefix="test-replicas-"))
    d.chmod(0o755)
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture(scope="module")
def dbs(tmp_path_factory):
    """tiny and ``second`` (tiny without its first entry: another manifest checksum)."""
    base = tmp_path_factory.mktemp("replicas-src")
    ids = common_entry_ids([tiny_db()], limit=10_000)
    manifest = derive_db(tiny_db(), base / "second", drop_ids=[ids[0]], name="second")
    return {"tiny": tiny_db(), "second": base / "second", "second_version": manifest["checksum"],
            "tiny_version": manifest_of(tiny_db())["checksum"]}


# ------------------------------------------------------------- configurations

def test_nginx_config_passes_nginx_t(scratch):
    binary = need("nginx")
    conf = scratch / "nginx.conf"
    conf.write_text(render("nginx", "--listen", "127.0.0.1:18080", "--server", "127.0.0.1:18001",
                           "--server", "127.0.0.1:18002", "--prefix", str(scratch)))
    done = subprocess.run([binary, "-t", "-e", str(scratch / "error.log"), "-p", str(scratch), "-c", str(conf)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    text = conf.read_text()
    assert "server 127.0.0.1:18001 max_fails=1" in text and "server 127.0.0.1:18002 max_fails=1" in text
    assert "@" not in "".join(line for line in text.splitlines() if not line.lstrip().startswith("#"))


def test_haproxy_configs_pass_haproxy_c(scratch):
    binary = need("haproxy")
    local = scratch / "haproxy.cfg"
    local.write_text(render("haproxy", "--listen", "127.0.0.1:18080", "--server", "127.0.0.1:18001"))
    for cfg in (local, DOCKER / "haproxy.compose.cfg"):  # the compose one's host names do not resolve here
        done = subprocess.run([binary, "-c", "-f", str(cfg)], capture_output=True, text=True)
        assert done.returncode == 0, done.stdout + done.stderr


def test_render_refuses_missing_values():
    done = subprocess.run([sys.executable, str(DOCKER / "render-proxy.py"), "nginx", "--listen", ":1",
                           "--server", "a:1"], capture_output=True, text=True)
    assert done.returncode == 2 and "--prefix" in done.stderr


def test_compose_layout_matches_its_proxy_config():
    """docker/compose.replicas.yaml: N replicas, each its own root volume and admin port, the
    builds volume read-only, the proxy after healthy replicas; docker/haproxy.compose.cfg is
    the template's rendering for exactly those replicas."""
    compose = yaml.safe_load((DOCKER / "compose.replicas.yaml").read_text())
    services = compose["services"]
    replicas = sorted(n for n in services if n.startswith("replica-"))
    assert len(replicas) >= 2 and "build-db" in services and "proxy" in services
    assert services["build-db"]["volumes"] == ["builds:/data"]
    roots, ports = set(), set()
    for name in replicas:
        svc = services[name]
        vols = svc["volumes"]
        assert "builds:/builds:ro" in vols
        root = next(v for v in vols if v.endswith(":/data"))
        roots.add(root.split(":")[0])
        ports.add(svc["ports"][0].split(":")[1])
        assert svc["environment"]["SHAPEDB_DB_ROOT"] == "/data"
        assert svc["depends_on"]["build-db"]["condition"] == "service_completed_successfully"
        script = svc["command"][1]
        assert any(v.endswith(":" + script + ":ro") for v in vols), script
        assert (DOCKER / Path(script).name).is_file()
        assert "/readyz" in " ".join(svc["healthcheck"]["test"])
    assert len(roots) == len(replicas) and len(ports) == len(replicas)  # nothing shared but the builds
    assert set(roots) <= set(compose["volumes"]) and "builds" in compose["volumes"]
    proxy = services["proxy"]
    assert {n: c["condition"] for n, c in proxy["depends_on"].items()} == dict.fromkeys(replicas, "service_healthy")
    mounted = next(v for v in proxy["volumes"] if "haproxy.compose.cfg" in v)
    assert mounted.split(":")[1] == proxy["command"][-1]
    listen = proxy["ports"][0].rsplit(":", 1)[1]
    args = ["haproxy", "--listen", f":{listen}", "--resolvers", "system"]
    for name in replicas:
        args += ["--server", f"{name}:8000"]
    assert (DOCKER / "haproxy.compose.cfg").read_text() == render(*args)


# ------------------------------------------------------------- staging scripts

def stage(src, dst) -> subprocess.CompletedProcess:
    return subprocess.run(["sh", str(DOCKER / "stage-db.sh"), str(src), str(dst)], capture_output=True, text=True)


def test_stage_db(tmp_path, dbs):
    dst = tmp_path / "root" / "tiny"
    dst.parent.mkdir()
    assert stage(dbs["tiny"], dst).returncode == 0
    assert (dst / "data.mdb").read_bytes() == (Path(dbs["tiny"]) / "data.mdb").read_bytes()
    again = stage(dbs["tiny"], dst)
    assert again.returncode == 0 and "already" in again.stdout
    other = stage(dbs["second"], dst)  # never over a database in place
    assert other.returncode == 1 and "not a copy" in other.stderr
    assert (dst / "data.mdb").read_bytes() == (Path(dbs["tiny"]) / "data.mdb").read_bytes()
    (tmp_path / "empty").mkdir()
    assert stage(tmp_path / "empty", tmp_path / "root" / "x").returncode == 2
    assert sorted(p.name for p in dst.parent.iterdir()) == ["tiny"]  # no staging leftovers


def test_replica_restart_keeps_the_rolled_out_database(tmp_path, dbs):
    """docker/replica-start.sh serves what the pointer file names after a restart, else NAME."""
    root = tmp_path / "root"
    names = {"tiny": dbs["tiny"], "second": dbs["second"]}
    r = Replica(root, names, tmp_path / "r.log")
    try:
        assert r.readyz()["database"]["version"] == dbs["tiny_version"]
        resp = httpx.post(r.url + "/v1/admin/databases/load", json={"path": "second", "wait": True},
                          headers={"Authorization": f"Bearer {TOKEN}"}, timeout=120)
        assert resp.status_code == 200, resp.text
    finally:
        r.stop()
    r = Replica(root, names, tmp_path / "r2.log")
    try:
        ready = r.readyz()
        assert ready["database"]["version"] == dbs["second_version"] and ready["path"] == "second"
    finally:
        r.stop()
    (root / "second" / "data.mdb").unlink()  # the pointer names a database that is gone: back to NAME
    r = Replica(root, {"tiny": dbs["tiny"]}, tmp_path / "r3.log")
    try:
        assert r.readyz()["path"] == "tiny"
    finally:
        r.stop()


# ------------------------------------------------------------- under load

@pytest.mark.parametrize("kind", ["nginx", "haproxy"])
def test_rolling_load_through_the_proxy_fails_no_request(kind, scratch, dbs):
    need(kind)
    names = {"tiny": dbs["tiny"], "second": dbs["second"]}
    with Fleet(scratch, names, replicas=2, proxy=kind) as fleet:
        grid = httpx.get(fleet.proxy.url + "/v1/info", timeout=30).json()["grid"]
        requests = workload(grid, common_entry_ids([dbs["tiny"], dbs["second"]], limit=4))
        result, rolls = asyncio.run(load_with_rolls(fleet.proxy.port, requests, LOAD_SECONDS, CONCURRENCY,
                                                    1_000_000, ["second"], fleet.urls, first_at=ROLL_AT))
        ready = [r.readyz() for r in fleet.replicas]
        admin = httpx.post(fleet.proxy.url + "/v1/admin/databases/load", json={"path": "tiny"}, timeout=30)
    assert len(rolls) == 1 and rolls[0]["exit"] == 0, rolls[0]["stderr"]
    assert [r["state"] for r in rolls[0]["summary"]["replicas"]] == ["new", "new"]
    assert result.failures == {} and result.replayed == 0, (result.failures, result.replayed)
    assert result.requests > 0 and result.latencies.get("physics")
    names_seen = {v.split()[0] for v in result.versions}
    assert names_seen == {"tiny", "second"}, result.versions  # answers before and after the roll
    assert [r["database"]["version"] for r in ready] == [dbs["second_version"]] * 2
    assert admin.status_code == 404 and admin.json()["error"]["code"] == "not_found"  # not through the proxy


def test_a_replica_killed_under_load_fails_no_request_through_nginx(scratch, dbs):
    """SIGKILL of one replica mid-load: nginx retries the requests the dead replica held, and
    the ones sent to it before it is left out, on the other (lookups and GETs are
    retry-safe: ``non_idempotent`` on the two lookup locations; without it, the lookups in
    flight answer 502), so no request fails; restarted, the replica serves the database it
    was rolled to (docker/replica-start.sh). A request replayed by the client (a reused
    connection closed before any byte of an answer, which HTTP/1.1 clients replay) is
    allowed: bench/bench_replicas.py saw one in one of its runs.

    HAProxy 2.6 is not held to this: it does not retry a POST whose server connection died
    with the request in flight (docs/deployment.md, "Figures": a 502, or the client's
    keep-alive connection closed for the client to replay)."""
    kind = "nginx"
    need(kind)
    with Fleet(scratch, {"tiny": dbs["tiny"], "second": dbs["second"]}, replicas=2, proxy=kind) as fleet:
        victim = fleet.replicas[1]
        resp = httpx.post(victim.url + "/v1/admin/databases/load", json={"path": "second", "wait": True},
                          headers={"Authorization": f"Bearer {TOKEN}"}, timeout=120)
        assert resp.status_code == 200, resp.text
        grid = httpx.get(fleet.proxy.url + "/v1/info", timeout=30).json()["grid"]
        requests = workload(grid, common_entry_ids([dbs["tiny"], dbs["second"]], limit=4))
        result = asyncio.run(load_with_kill(fleet.proxy.port, requests, 6.0, CONCURRENCY, 1_000_000, victim, 2.0))
        assert victim.proc.poll() is not None  # it was killed
        victim.start()
        assert victim.readyz()["database"]["version"] == dbs["second_version"]
    assert result.failures == {}, (result.failures, result.replayed)
    assert result.requests > 0 and {v.split()[0] for v in result.versions} == {"tiny", "second"}


def test_a_refused_roll_through_the_proxy_leaves_the_second_replica_on_the_old_database(scratch, dbs, tmp_path):
    need("nginx")
    corrupt_db(dbs["tiny"], tmp_path / "corrupt")
    with Fleet(scratch, {"tiny": dbs["tiny"], "next": dbs["second"]}, replicas=2, proxy="nginx") as fleet:
        bad = fleet.replicas[1].root / "next"
        shutil.rmtree(bad)
        copy_db(tmp_path / "corrupt", bad)
        grid = httpx.get(fleet.proxy.url + "/v1/info", timeout=30).json()["grid"]
        requests = workload(grid, common_entry_ids([dbs["tiny"], dbs["second"]], limit=4))
        result, rolls = asyncio.run(load_with_rolls(fleet.proxy.port, requests, 4.0, CONCURRENCY, 1_000_000,
                                                    ["next"], fleet.urls, first_at=1.0))
        ready = [r.readyz()["database"]["version"] for r in fleet.replicas]
    assert rolls[0]["exit"] == 1 and "still on their old database" in rolls[0]["stderr"]
    assert ready == [dbs["second_version"], dbs["tiny_version"]]
    assert result.failures == {}, result.failures
