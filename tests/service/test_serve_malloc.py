"""``shapedb serve`` caps glibc's malloc arenas of its workers (MALLOC_ARENA_MAX, docs/performance.md,
"Soak") unless the environment sets its own."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from support import Server, make_root

from service.cli import MALLOC_ARENAS


def worker_environ(master_pid: int) -> list[dict[str, str]]:
    """The environment of every child of ``master_pid`` that runs a uvicorn worker."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            if ppid != master_pid:
                continue
            if b"spawn_main" not in (entry / "cmdline").read_bytes():  # not the resource tracker
                continue
            raw = (entry / "environ").read_bytes()
        except (OSError, ValueError):
            continue
        env = dict(kv.split("=", 1) for kv in raw.decode(errors="replace").split("\0") if "=" in kv)
        if "SHAPEDB_DB" in env:
            out.append(env)
    return out


@pytest.mark.parametrize("given", [None, "4"])
def test_workers_get_the_arena_cap(tmp_path, given, monkeypatch):
    if given is None:
        monkeypatch.delenv("MALLOC_ARENA_MAX", raising=False)
    else:
        monkeypatch.setenv("MALLOC_ARENA_MAX", given)
    root, db = make_root(tmp_path)
    with Server(db, root, workers=2) as s:
        envs = worker_environ(s.proc.pid)
        assert len(envs) == 2
        want = str(MALLOC_ARENAS) if given is None else given
        assert [e.get("MALLOC_ARENA_MAX") for e in envs] == [want, want]
        assert os.environ.get("MALLOC_ARENA_MAX") == given
