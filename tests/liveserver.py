"""A real ``shapedb serve`` (uvicorn) in a subprocess on 127.0.0.1, for tests that talk HTTP."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
START_TIMEOUT = 120.0
TOKEN = "test-admin-token-0123456789"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``shapedb serve`` in a subprocess on 127.0.0.1 and a random free port (``args``: more
    ``shapedb serve`` arguments, e.g. ``("--build", "tiny")``)."""

    def __init__(self, db: Path | None, db_root: Path, workers: int = 1, token: str | None = TOKEN,
                 env: dict | None = None, wait_ready: bool = True, args: tuple = ()):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        e = dict(os.environ)
        e.update({"SHAPEDB_DB_ROOT": str(db_root), "SHAPEDB_LOG_LEVEL": "WARNING",
                  "PYTHONPATH": os.pathsep.join([str(REPO), e.get("PYTHONPATH", "")])})
        if token:
            e["SHAPEDB_ADMIN_TOKEN"] = token
        if db is None:
            e.pop("SHAPEDB_DB", None)
            cmd = [sys.executable, "-m", "uvicorn", "--factory", "service.app:app_from_env",
                   "--host", "127.0.0.1", "--port", str(self.port), "--log-level", "warning"]
        else:
            cmd = [sys.executable, "-m", "shapedb.cli", "serve", "--db", str(db), "--host", "127.0.0.1",
                   "--port", str(self.port), "--workers", str(workers), "--log-level", "warning", *args]
        e.update(env or {})
        self.log = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(cmd, env=e, cwd=str(REPO), stdout=self.log, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        self._wait("/readyz" if (wait_ready and db is not None) else "/healthz")

    def _wait(self, path):
        deadline = time.monotonic() + START_TIMEOUT
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}:\n{self.output()}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(self.url + path, timeout=2.0).status_code == 200:
                    return
            time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"server not ready within {START_TIMEOUT} s:\n{self.output()}")

    def output(self) -> str:
        self.log.seek(0)
        return self.log.read().decode(errors="replace")[-8000:]

    def client(self, **kw) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=60.0, **kw)

    def stop(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)  # our own session: uvicorn and its workers
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
