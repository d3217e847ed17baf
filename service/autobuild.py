"""The background build of ``shapedb serve --build``: serve a small database at once, build the
full one beside it, swap it in once it is complete and verified.

``shapedb serve --db DIR --build PRESET --starter SMALL`` (what ``make run`` runs) serves the
complete database SMALL and runs ``shapedb build --preset PRESET --out DIR`` in a child process
at the lowest CPU priority (``nice -n 19``, in the server's own session, so that the kernel's
per-session scheduling groups do not cancel the niceness). When the build exits 0,
``shapedb verify DIR`` checks it (also niced); then the pointer file of ``db_root``
(service/loading.py) is pointed at DIR with its manifest checksum, and every worker's pointer
poller loads it and swaps it in, as after an admin load. A build or a verification that fails
leaves SMALL served; the progress record says why. The build and its verification end with
the server however it ends (on Linux, ``prctl(PR_SET_PDEATHSIG)``: a SIGKILL of the server
kills the build too, and the build's own workers end with the build, builder/runner.py).

The progress record (store/progress.py, ``db_root/.shapedb-build.json``) is written here
before the build starts and after it ends, and by the build itself as tasks finish;
:func:`build_progress` reads it for ``/readyz`` and ``/v1/info`` (docs/api.md, "Background
build"). The build's output goes to ``db_root/.shapedb-build.log``.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading

from service.settings import Settings
from service.state import write_pointer
from store import DatabaseReader
from store.errors import DatabaseError
from store.progress import new_progress, read_progress, write_progress

BUILD_NICE = 19
"""Niceness of the background build and its verification: the serving process comes first."""

LOG_NAME = ".shapedb-build.log"
"""The background build's output, in ``db_root``."""

STOP_SECONDS = 10.0
"""How long :meth:`BackgroundBuild.stop` waits for the build to exit after SIGTERM (then SIGKILL)."""

PR_SET_PDEATHSIG = 1
"""prctl(2) option: the signal a Linux process gets when the thread that started it ends."""


def _prctl():
    """libc's ``prctl`` (a ctypes function), or None off Linux."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    fn.restype = ctypes.c_int
    return fn


def child_ends_with_us(own_group: bool = False):
    """A ``preexec_fn`` for ``subprocess``: the child gets SIGKILL when this process ends, even by
    SIGKILL (Linux; elsewhere only ``own_group`` applies). ``nice`` and Python keep it across exec.

    The signal comes when the *thread* that starts the child ends: start the child from a thread
    that outlives it (one that waits for it). ``own_group`` also puts the child in a process group
    of its own (its workers inherit it), as ``process_group=0`` does. The child exits at once if
    this process is already gone when it sets the signal.
    """
    prctl, parent = _prctl(), os.getpid()  # looked up here: the child only calls it

    def preexec() -> None:
        if own_group:
            os.setpgid(0, 0)
        if prctl is not None:
            prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        if os.getppid() != parent:
            os._exit(1)

    return preexec


def cli_command(*args: str) -> list[str]:
    """The ``shapedb`` command line of this interpreter (list of str)."""
    return [sys.executable, "-m", "shapedb.cli", *args]


def database_complete(path) -> bool:
    """Whether ``path`` holds a database whose build has finished (its manifest says complete)."""
    try:
        DatabaseReader(path).close()
    except (DatabaseError, OSError):
        return False
    return True


def _last_line(path) -> str:
    """The last non-empty line of a text file ("" if none); tqdm's carriage returns split lines too."""
    try:
        with open(path, "rb") as fh:
            fh.seek(max(0, os.fstat(fh.fileno()).st_size - 8192))
            text = fh.read().decode(errors="replace")
    except OSError:
        return ""
    lines = [x.strip() for x in text.replace("\r", "\n").split("\n") if x.strip()]
    return lines[-1] if lines else ""


def build_progress(settings: Settings) -> dict | None:
    """The progress record of the background build (``path`` relative to ``db_root``), or None
    when there is none: the ``build`` field of ``/readyz`` and ``/v1/info``."""
    path = settings.build_record_path
    record = read_progress(path) if path is not None else None
    if record is None:
        return None
    if isinstance(record["path"], str):
        record["path"] = settings.display_path(record["path"])
    return record


class BackgroundBuild:
    """One background build of ``out`` from ``preset``, in a thread of the serving command.

    Parameters
    ----------
    preset : str, the builder's preset (``demo``)
    out : str, the database directory; under ``settings.db_root``
    settings : Settings, with ``db_root`` (the pointer file and the progress record live there)
    workers : int or None, the build's worker processes (default: the CPU count)
    limit : int or None, only the first ``limit`` shapes of the preset (tests)
    nice : int, niceness of the build and of its verification

    Raises
    ------
    ValueError if settings has no db_root or ``out`` is not under it.
    """

    def __init__(self, preset: str, out, settings: Settings, workers: int | None = None,
                 limit: int | None = None, nice: int = BUILD_NICE):
        if settings.db_root is None:
            raise ValueError("a background build needs db_root (its pointer file and progress record)")
        self.out = str(settings.under_root(out))
        self.preset = preset
        self.settings = settings
        self.record_path = settings.build_record_path
        self.log_path = settings.db_root / LOG_NAME
        self.workers = workers
        self.limit = limit
        self.nice = nice
        self._proc: subprocess.Popen | None = None
        self._stopping = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------ commands

    def _niced(self, args: list[str]) -> list[str]:
        return ["nice", "-n", str(self.nice), *args] if self.nice else args

    def build_command(self) -> list[str]:
        """The build's command line (list of str)."""
        args = ["build", "--preset", self.preset, "--out", self.out, "--no-progress",
                "--progress-file", str(self.record_path)]
        if self.workers is not None:
            args += ["--workers", str(self.workers)]
        if self.limit is not None:
            args += ["--limit", str(self.limit)]
        return self._niced(cli_command(*args))

    # ------------------------------------------------------------ the run

    def start(self) -> None:
        """Write the ``starting`` record and run the build, its verification and the swap in a thread."""
        write_progress(self.record_path, new_progress("starting", self.preset, self.out))
        self._thread = threading.Thread(target=self._run, name="shapedb-build", daemon=True)
        self._thread.start()

    def _record(self, state: str, error: str | None = None) -> None:
        record = read_progress(self.record_path) or new_progress(state, self.preset, self.out)
        record.update(state=state, error=error)
        write_progress(self.record_path, record)

    def _fail(self, error: str) -> None:
        self._record("failed", error)
        print(f"shapedb serve: the background build of {self.out} failed, still serving "
              f"{self.settings.db}: {error} (log: {self.log_path})", file=sys.stderr, flush=True)

    def _spawn(self, log) -> subprocess.Popen | None:
        """Start the build in its own process group, ending with this process (None if :meth:`stop`
        came first). Called from the build's thread, which waits for it."""
        with self._lock:
            if self._stopping.is_set():
                return None
            self._proc = subprocess.Popen(self.build_command(), stdin=subprocess.DEVNULL, stdout=log,
                                          stderr=subprocess.STDOUT, preexec_fn=child_ends_with_us(own_group=True))
            return self._proc

    def _verify(self) -> str | None:
        """None if ``shapedb verify`` finds the database sound, else its first problem."""
        check = subprocess.run(self._niced(cli_command("verify", self.out)), stdin=subprocess.DEVNULL,
                               capture_output=True, text=True, preexec_fn=child_ends_with_us())
        if check.returncode == 0:
            return None
        lines = check.stderr.strip().splitlines()
        return lines[0] if lines else f"shapedb verify exited with {check.returncode}"

    def _run(self) -> None:
        try:
            with open(self.log_path, "wb") as log:
                proc = self._spawn(log)
                code = proc.wait() if proc is not None else None
            if self._stopping.is_set():
                self._record("failed", "the server stopped before the build finished (a rerun resumes it)")
                return
            if code != 0:
                said = read_progress(self.record_path)  # the build's own error, when it could write it
                self._fail(said["error"] if said is not None and said["state"] == "failed" and said["error"]
                           else f"shapedb build exited with {code}: {_last_line(self.log_path)}")
                return
            self._record("verifying")
            problem = self._verify()
            if problem is not None:
                self._fail(problem)
                return
            reader = DatabaseReader(self.out)
            try:
                version = reader.manifest.get("checksum")
            finally:
                reader.close()
            if self._stopping.is_set():
                return
            write_pointer(self.settings.pointer_path, self.out, version)
            self._record("done")
            print(f"shapedb serve: {self.out} is built and verified; the workers switch to it",
                  file=sys.stderr, flush=True)
        except (OSError, DatabaseError, ValueError) as exc:
            self._fail(f"{type(exc).__name__}: {exc}")

    def stop(self) -> None:
        """Stop the build if it still runs (SIGTERM to its process group, SIGKILL after STOP_SECONDS)."""
        with self._lock:
            self._stopping.set()
            proc = self._proc
        if proc is not None and proc.poll() is None:
            for sig in (signal.SIGTERM, signal.SIGKILL):
                try:
                    os.killpg(proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    proc.wait(STOP_SECONDS)
                    break
                except subprocess.TimeoutExpired:
                    continue
        if self._thread is not None:
            self._thread.join(STOP_SECONDS)

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the build, its verification and the swap to end; whether they have."""
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()
