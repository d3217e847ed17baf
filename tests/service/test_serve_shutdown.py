"""How ``shapedb serve`` ends, on a real server: SIGTERM and SIGINT shut it down gracefully with
exit status 0, with or without ``--build`` (a running background build is stopped first); a
SIGKILL of the server ends the background build and the build's workers too.

References: the server's exit status, the process table (/proc) and the progress record.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time

import pytest

from service.settings import BUILD_RECORD_NAME
from tests.builder.processes import children, running, wait_children, wait_ended
from tests.service.support import Server, make_root

EXIT_BOUND = 40.0
"""Seconds for a graceful shutdown (uvicorn's 10 s grace, the build's stop) on a loaded 2-core machine."""

BUILD_BOUND = 240.0
"""Seconds for the background build to start its tasks (a loaded 2-core machine)."""

WORKERS = 2


@pytest.fixture()
def root(tmp_path):
    base, tiny = make_root(tmp_path)
    os.rename(tiny, base / "starter")
    return base


def building(s: Server) -> int:
    """Wait for the background build's record to say ``building``; the build's pid."""
    deadline = time.monotonic() + BUILD_BOUND
    with s.client() as http:
        while time.monotonic() < deadline:
            build = http.get("/readyz").json()["build"]
            if build is not None and build["state"] == "building":
                return build["pid"]
            time.sleep(0.2)
    raise AssertionError(f"the build did not start within {BUILD_BOUND} s:\n{s.output()}")


def build_server(root) -> Server:
    return Server(root / "full", root, token=None,
                  args=("--build", "tiny", "--starter", str(root / "starter"), "--build-workers", str(WORKERS),
                        "--build-limit", "40"))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_serve_exits_0_on_a_signal(root, sig):
    with Server(root / "starter", root, token=None) as s:
        os.kill(s.proc.pid, sig)
        assert s.proc.wait(EXIT_BOUND) == 0, s.output()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_serve_build_exits_0_and_stops_the_build(root, sig):
    with build_server(root) as s:
        pid = building(s)
        os.kill(s.proc.pid, sig)  # the server alone, as `kill` or make would
        assert s.proc.wait(EXIT_BOUND) == 0, s.output()
    assert wait_ended([pid], 15) == []
    record = json.loads((root / BUILD_RECORD_NAME).read_text())
    assert record["state"] == "failed" and "stopped" in record["error"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl(PR_SET_PDEATHSIG) is Linux's")
def test_sigkill_of_serve_ends_the_build_and_its_workers(root):
    s = build_server(root)
    pid = None
    try:
        pid = building(s)
        assert len(wait_children(pid, WORKERS, 60)) >= WORKERS, "the build's workers did not start"
        spawned = [pid, *children(pid)]
        os.kill(s.proc.pid, signal.SIGKILL)
        s.proc.wait(10)
        assert wait_ended(spawned, 20) == [], "the build outlived the server"
    finally:
        s.stop()
        if pid is not None and running(pid):
            os.killpg(pid, signal.SIGKILL)  # the build's own group, after a failed test
