"""Process-table helpers of the tests that kill builds and servers (no tests here), read from /proc (Linux)."""

from __future__ import annotations

import os
import time


def _stat(pid: int) -> list[str] | None:
    """Fields of ``/proc/<pid>/stat`` after the command name (state first), or None if there is no such process."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            text = fh.read()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return text[text.rindex(")") + 2:].split()


def running(pid: int) -> bool:
    """Whether ``pid`` is a process that has not ended (a zombie waiting for its reaper has ended)."""
    fields = _stat(pid)
    return fields is not None and fields[0] not in ("Z", "X")


def children(pid: int) -> list[int]:
    """Running processes whose parent is ``pid`` (list of int)."""
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            fields = _stat(int(name))
            if fields is not None and int(fields[1]) == pid and fields[0] not in ("Z", "X"):
                out.append(int(name))
    return out


def wait_ended(pids, bound: float) -> list[int]:
    """Wait up to ``bound`` seconds for every pid to end; those still running (list of int)."""
    deadline = time.monotonic() + bound
    left = [p for p in pids if running(p)]
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = [p for p in left if running(p)]
    return left


def wait_children(pid: int, n: int, bound: float) -> list[int]:
    """Wait up to ``bound`` seconds for ``pid`` to have at least ``n`` running children; them (list of int)."""
    deadline = time.monotonic() + bound
    found = children(pid)
    while len(found) < n and time.monotonic() < deadline and running(pid):
        time.sleep(0.1)
        found = children(pid)
    return found
