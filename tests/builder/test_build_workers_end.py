"""A build's pool workers end with the build, however it ends: after ``kill -9`` of the build
process alone (not its process group) no worker keeps running. Reference: the process table."""

import os
import signal
import subprocess
import sys
import time

import pytest

from tests.builder.processes import children, wait_children, wait_ended

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl(PR_SET_PDEATHSIG) is Linux's")

WORKERS = 2
SCRIPT = ("import sys; from builder.runner import build; "
          "build('tiny', sys.argv[1], workers={workers}, limit=40, progress=False)")


def test_workers_end_when_the_build_is_killed(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT.format(workers=WORKERS), str(tmp_path / "db")],
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert len(wait_children(proc.pid, WORKERS, 120)) >= WORKERS, "the pool's workers did not start"
        time.sleep(1.0)  # the workers are past their initializer, in a task
        assert proc.poll() is None, "the build finished before it could be killed"
        spawned = children(proc.pid)  # the workers (and multiprocessing's resource tracker)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert wait_ended(spawned, 15) == []
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # whatever of the group outlived a failed test
        except ProcessLookupError:
            pass
        proc.wait()
