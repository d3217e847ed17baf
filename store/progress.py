"""The progress record of a build: a small JSON file beside the databases.

``shapedb build --progress-file FILE`` rewrites it as tasks finish; ``shapedb
serve --build`` (service/autobuild.py) writes it before the build starts and
after it ends; ``/readyz`` and ``/v1/info`` report it (docs/api.md,
"Background build"). Every write replaces the file atomically (a temporary
file, then ``os.replace``), so a reader sees one whole record or the previous one.

A record is a JSON object::

    {"state": one of STATES, "preset": str, "path": str (the database directory, absolute),
     "done": int (tasks finished: entries + failures), "failed": int, "total": int or null,
     "started": float, "updated": float (Unix seconds), "error": str or null, "pid": int or null}
"""

from __future__ import annotations

import json
import os
import threading
import time

STATES = ("starting", "building", "built", "verifying", "done", "failed")
"""The states, in order: ``starting`` (the build process is launched), ``building`` (tasks run;
``done`` of ``total``), ``built`` (the manifest is complete), ``verifying`` (``shapedb verify``
runs), ``done`` (verified; the service is pointed at it), ``failed`` (``error`` says why)."""

FIELDS = ("state", "preset", "path", "done", "failed", "total", "started", "updated", "error", "pid")
"""The keys of a record, as :func:`read_progress` returns them."""

_TYPES = {"preset": (str,), "path": (str,), "done": (int,), "failed": (int,), "total": (int,),
          "started": (int, float), "updated": (int, float), "error": (str,), "pid": (int,)}
"""The JSON types of the fields other than ``state`` (each may also be null)."""


def _typed(obj: dict) -> bool:
    return all(obj.get(k) is None or (isinstance(obj[k], t) and not isinstance(obj[k], bool))
               for k, t in _TYPES.items())


def new_progress(state: str, preset: str, path, total: int | None = None, done: int = 0, failed: int = 0,
                 pid: int | None = None) -> dict:
    """A record at its start (``started`` and ``updated`` now, no error).

    Raises
    ------
    ValueError for a state not in STATES.
    """
    if state not in STATES:
        raise ValueError(f"progress state must be one of {STATES}, got {state!r}")
    now = time.time()
    return {"state": state, "preset": str(preset), "path": os.path.realpath(path), "done": int(done),
            "failed": int(failed), "total": None if total is None else int(total), "started": now,
            "updated": now, "error": None, "pid": pid}


def write_progress(path, record: dict) -> None:
    """Replace the record at ``path`` with ``record`` (``updated`` set to now), atomically.

    Raises
    ------
    ValueError if ``record`` lacks a field of FIELDS or has a state not in STATES;
    OSError if the file cannot be written.
    """
    missing = [k for k in FIELDS if k not in record]
    if missing:
        raise ValueError(f"a progress record needs the fields {missing}")
    if record["state"] not in STATES:
        raise ValueError(f"progress state must be one of {STATES}, got {record['state']!r}")
    body = json.dumps({**{k: record[k] for k in FIELDS}, "updated": time.time()}).encode()
    path = os.fspath(path)
    tmp = f"{path}.tmp-{os.getpid()}-{threading.get_ident()}"
    with open(tmp, "wb") as fh:
        fh.write(body)
    os.replace(tmp, path)


def read_progress(path) -> dict | None:
    """The record at ``path`` (dict with the keys of FIELDS, a missing one None), or None when
    there is none or it is not a record (absent, unreadable, not JSON, unknown state, a field of
    another type)."""
    try:
        with open(path, "rb") as fh:
            obj = json.loads(fh.read())
    except (OSError, ValueError):
        return None
    if not isinstance(obj, dict) or obj.get("state") not in STATES or not _typed(obj):
        return None
    return {k: obj.get(k) for k in FIELDS}


def remove_progress(path) -> None:
    """Delete the record at ``path`` if there is one."""
    try:
        os.remove(path)
    except FileNotFoundError:
        pass
