"""``shapedb verify``: soundness of a database, safe against garbled files.

LMDB maps data.mdb into memory and trusts its pages: a truncated file makes
a read past its end fault (SIGBUS), and garbled pages can crash the reader.
So the check (a) compares the file size with the last page the LMDB meta
page records, then (b) runs ``DatabaseReader.verify()`` in a spawned child
process and reports a child killed by a signal as a corrupt file.
"""

from __future__ import annotations

import multiprocessing
import os
import signal

import lmdb

from store.errors import CorruptDatabaseError, DatabaseError
from store.reader import DatabaseReader


def truncation_problem(path):
    """A message if data.mdb is shorter than its pages, else None (str or None)."""
    data = os.path.join(path, "data.mdb")
    if not os.path.isfile(data):
        return f"{path} is not a shapedb database (no data.mdb)"
    size = os.path.getsize(data)
    try:
        env = lmdb.open(path, readonly=True, lock=False, max_dbs=0, subdir=True, create=False)
    except lmdb.Error as exc:
        return f"data.mdb cannot be opened by LMDB (corrupt or truncated, {size} bytes): {exc}"
    try:
        last, psize = env.info()["last_pgno"], env.stat()["psize"]
    finally:
        env.close()
    need = (last + 1) * psize
    if size < need:
        return f"data.mdb is truncated: {size} bytes on disk, its last page needs {need}"
    return None


def verify_in_process(path):
    """Problems (list of str) found by the reader; empty when sound. May crash on garbled pages."""
    problem = truncation_problem(path)
    if problem:
        return [problem]
    try:
        reader = DatabaseReader(path, require_complete=False, readahead=True)  # one pass over the file
    except CorruptDatabaseError as exc:
        return [f"the database is corrupt: {exc}"]
    except DatabaseError as exc:
        return [str(exc)]
    try:
        return reader.verify()
    except (lmdb.Error, DatabaseError) as exc:
        return [f"data.mdb is corrupt: {type(exc).__name__}: {exc}"]
    finally:
        reader.close()


def _child(path, conn):
    conn.send(verify_in_process(path))
    conn.close()


def verify_database(path, precheck=True):
    """Problems (list of str) of a database, checked in a child process; empty when sound.

    ``precheck``: look for a truncated file here first (it opens an LMDB environment on the
    path: a process that holds one on it already passes False; the child checks it too).
    """
    path = os.path.abspath(path)
    problem = truncation_problem(path) if precheck else None
    if problem:
        return [problem]
    ctx = multiprocessing.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(path, child), daemon=True)
    proc.start()
    child.close()
    try:
        result = parent.recv()
    except EOFError:
        result = None
    proc.join()
    if result is None:
        code = proc.exitcode
        how = f"signal {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit code {code}"
        return [f"data.mdb is corrupt: reading it crashed the LMDB reader ({how})"]
    return result
