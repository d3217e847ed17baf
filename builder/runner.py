"""Run a build: tasks -> workers (process pool or Dask) -> the single writer.

The parent process generates the tasks (cheap), keeps a bounded number in
flight, and commits each result as it arrives, in completion order (ids are
the task positions, so the order of commits does not matter). Workers run
:func:`builder.pipeline.run_task`, a pure function of picklable inputs.
"""

from __future__ import annotations

import concurrent.futures
import ctypes
import multiprocessing
import os
import signal
import sys
import time
from contextlib import contextmanager

from builder.manifest import build_key, families_summary, initial_manifest
from builder.pipeline import BuildOptions, run_task
from builder.report import build_report
from builder.shapes import PRESETS, ShapeSpecError, task_count, task_list, user_mesh_files
from store import DatabaseWriter, layout
from store.progress import new_progress, read_progress, write_progress

THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
              "NUMEXPR_NUM_THREADS")
"""Variables that limit BLAS/OpenMP threads to one per worker process."""

IN_FLIGHT_PER_WORKER = 2
"""Tasks queued per worker: enough to keep it busy, few enough to bound memory."""

PR_SET_PDEATHSIG = 1
"""prctl(2) option: the signal a Linux process gets when the thread that started it ends."""


def _end_with_the_build(build_pid):
    """Initializer of a pool worker: on Linux it gets SIGKILL when the build process ends, however
    it ends (a SIGKILL of the build included); a worker whose build is already gone exits.

    Workers are started by the build's main thread (``ProcessPoolExecutor.submit`` with the spawn
    context), which lives as long as the build.
    """
    if sys.platform.startswith("linux"):
        try:
            prctl = ctypes.CDLL(None, use_errno=True).prctl
        except (OSError, AttributeError):
            prctl = None
        if prctl is not None:
            prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
            prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != build_pid:
        os._exit(1)


@contextmanager
def _single_threaded_children():
    """Set THREAD_ENV to 1 while worker processes are spawned (they inherit it); restore after."""
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update({k: "1" for k in THREAD_ENV})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _progress(total, enabled):
    from tqdm import tqdm

    return tqdm(total=total, file=sys.stderr, unit="shape", disable=not enabled, smoothing=0.05,
                dynamic_ncols=True)


def _pending(preset, from_meshes, limit, done):
    for task in task_list(preset, from_meshes, limit):
        if task.id not in done:
            yield task


def _run_pool(tasks, options, workers, sink):
    ctx = multiprocessing.get_context("spawn")
    with _single_threaded_children(), concurrent.futures.ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=_end_with_the_build, initargs=(os.getpid(),)) as pool:
        in_flight = set()
        try:
            for task in tasks:
                in_flight.add(pool.submit(run_task, task, options))
                if len(in_flight) >= IN_FLIGHT_PER_WORKER * workers:
                    finished, in_flight = concurrent.futures.wait(in_flight, return_when="FIRST_COMPLETED")
                    for fut in finished:
                        sink(fut.result())
            for fut in concurrent.futures.as_completed(in_flight):
                sink(fut.result())
        except BaseException:
            for fut in in_flight:  # a refused write stops the build: queued tasks never start
                fut.cancel()
            raise


def _run_dask(tasks, options, address, sink):
    import distributed

    with distributed.Client(address) as client:
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        limit = IN_FLIGHT_PER_WORKER * workers
        queue = distributed.as_completed()
        n = 0
        for task in tasks:
            queue.add(client.submit(run_task, task, options, pure=False, key=f"shapedb-task-{task.id}"))
            n += 1
            if n >= limit:
                sink(next(queue).result())
                n -= 1
        for fut in queue:
            sink(fut.result())
    return workers


class _ProgressFile:
    """The progress record of a build (store/progress.py), rewritten as tasks finish; a no-op without a path."""

    def __init__(self, path, preset, out, total):
        self.path = path
        self.record = new_progress("building", preset, out, total, pid=os.getpid())
        before = read_progress(path) if path is not None else None
        if before is not None and before["state"] == "starting" and before["path"] == self.record["path"]:
            self.record["started"] = before["started"]  # the launcher's record (shapedb serve --build)

    def update(self, state=None, done=None, failed=None, error=None):
        if self.path is None:
            return
        for key, value in (("state", state), ("done", done), ("failed", failed), ("error", error)):
            if value is not None:
                self.record[key] = value
        write_progress(self.path, self.record)


def build(preset, out, workers=None, dask_address=None, from_meshes=None, name=None, options=None, limit=None,
          progress=True, log=None, progress_file=None):
    """Build (or resume) a database.

    Parameters
    ----------
    preset : str, a key of builder.shapes.PRESETS
    out : str, the database directory
    workers : int or None, processes of the pool (default: CPU count); ignored with Dask
    dask_address : str or None, a Dask scheduler address; the tasks run there instead
    from_meshes : str or None, a directory of user meshes appended to the tasks
    name : str or None, the database name (default: the preset)
    options : BuildOptions or None
    limit : int or None, keep only the first ``limit`` preset shapes (tests, benchmarks)
    progress : bool, show a tqdm bar on stderr
    log : callable(str) or None, where to print one-line status messages
    progress_file : str or None, a file to keep the progress record in (store/progress.py): state
        ``building`` with the tasks done (entries + failures) of ``total`` after every task, ``built``
        once the manifest is complete, ``failed`` with the error if the build raises

    Returns
    -------
    dict, the final manifest

    Raises
    ------
    ShapeSpecError (unknown preset, bad --from-meshes), BuildMismatchError (resume refused)
    """
    if preset not in PRESETS:
        raise ShapeSpecError(f"unknown preset {preset!r}; known: {sorted(PRESETS)}")
    options = options or BuildOptions()
    workers = int(workers or os.cpu_count() or 1)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    n_user = len(user_mesh_files(from_meshes)) if from_meshes is not None else 0
    n_tasks = task_count(preset, from_meshes, limit)
    key = build_key(preset, options, from_meshes, limit)
    manifest = initial_manifest(name or preset, preset, options, key, n_tasks,
                                families_summary(preset, limit, n_user))
    record = _ProgressFile(progress_file, preset, out, n_tasks)
    try:
        writer = DatabaseWriter(out, manifest)
    except Exception as exc:
        record.update(state="failed", error=f"{type(exc).__name__}: {exc}")
        raise
    try:
        if writer.was_complete:
            if not writer.columns_current():
                seconds = writer.write_columns()
                if log:
                    log(f"{writer.path} is already complete; wrote its descriptor columns ({seconds:.1f} s)")
            elif log:
                log(f"{writer.path} is already complete; nothing to do")
            entries, failures = writer.counts()
            record.update(state="built", done=entries + failures, failed=failures)
            return writer.manifest
        done = writer.done_ids()
        if log and done:
            log(f"resuming {writer.path}: {len(done)} of {n_tasks} tasks already done")
        t0 = time.perf_counter()
        bar = _progress(n_tasks - len(done), progress)
        failed = [0]
        counts = [len(done), writer.counts()[1]]  # tasks done, failures (resumed ones included)
        record.update(done=counts[0], failed=counts[1])

        def sink(result):
            writer.write(result)
            counts[0] += 1
            if not result.ok:
                failed[0] += 1
                counts[1] += 1
            bar.update(1)
            bar.set_postfix(failed=failed[0], refresh=False)
            record.update(done=counts[0], failed=counts[1])

        tasks = _pending(preset, from_meshes, limit, done)
        if dask_address:
            used, backend = _run_dask(tasks, options, dask_address, sink), "dask"
        else:
            _run_pool(tasks, options, workers, sink)
            used, backend = workers, "process"
        bar.close()
        report = build_report(writer.iter_records(layout.DB_META), writer.iter_records(layout.DB_FAILURES),
                              time.perf_counter() - t0, writer.data_bytes(), used, backend, len(done))
        final = writer.finish(report)
        record.update(state="built", done=final["entries"] + final["failures"], failed=final["failures"])
        return final
    except BaseException as exc:
        record.update(state="failed", error=f"{type(exc).__name__}: {exc}")
        raise
    finally:
        writer.close()
