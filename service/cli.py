"""``shapedb serve`` and ``shapedb load`` (registered through the ``shapedb.commands`` entry point)."""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import time


def _starter_database(args) -> str | None:
    """The complete starter database of ``--build`` (built first in the foreground when it is
    not complete), or None when that build fails."""
    from service.autobuild import child_ends_with_us, cli_command, database_complete

    starter = args.starter or os.path.join(os.path.dirname(os.path.abspath(args.db)), "starter")
    if database_complete(starter):
        return starter
    print(f"shapedb serve: {args.db} is not built yet; building the {args.starter_preset!r} database "
          f"{starter} to serve meanwhile", file=sys.stderr, flush=True)
    cmd = cli_command("build", "--preset", args.starter_preset, "--out", starter)
    if args.build_workers is not None:
        cmd += ["--workers", str(args.build_workers)]
    if subprocess.run(cmd, stdin=subprocess.DEVNULL, preexec_fn=child_ends_with_us()).returncode != 0:
        print(f"shapedb serve: the build of {starter} failed", file=sys.stderr)
        return None
    return starter


class _Stopped(Exception):
    """SIGTERM outside uvicorn's own handler: before it serves, or the SIGTERM that uvicorn raises
    again once it has shut down gracefully (single process)."""


def _stop_on_sigterm(signum, frame):
    raise _Stopped()


def _serve(args) -> int:
    """``shapedb serve``: 0 after a shutdown on SIGTERM or SIGINT (Ctrl-C), as uvicorn's own
    supervisor (``--workers`` > 1) and its SIGINT; a single uvicorn process would otherwise end
    by the SIGTERM it raises again (exit status 143). A background build is stopped first."""
    previous = signal.signal(signal.SIGTERM, _stop_on_sigterm)
    try:
        return _serve_until_stopped(args)
    except (_Stopped, KeyboardInterrupt):
        return 0
    finally:
        signal.signal(signal.SIGTERM, previous)


#: glibc malloc arenas of a server process (``MALLOC_ARENA_MAX``) unless the environment sets
#: it: glibc's default (8 per core) lets the threadpool's arenas grow a worker's RSS by
#: megabytes a minute under mixed load with no leak behind it (docs/performance.md, "Soak").
MALLOC_ARENAS = 2
#: mallopt's parameter number of the arena limit (glibc's malloc.h).
M_ARENA_MAX = -8


def _limit_malloc_arenas() -> None:
    """Cap glibc's malloc arenas at :data:`MALLOC_ARENAS` for the workers (their environment)
    and for this process (``mallopt``; a single-worker server runs in it). Only where glibc
    provides ``mallopt``; an explicit ``MALLOC_ARENA_MAX`` wins."""
    if "MALLOC_ARENA_MAX" in os.environ:
        return
    os.environ["MALLOC_ARENA_MAX"] = str(MALLOC_ARENAS)
    mallopt = getattr(ctypes.CDLL(None), "mallopt", None)  # absent outside glibc
    if mallopt is not None:
        mallopt(M_ARENA_MAX, MALLOC_ARENAS)


def _serve_until_stopped(args) -> int:
    import uvicorn

    from service.autobuild import BackgroundBuild, database_complete
    from service.settings import Settings
    from service.state import read_pointer, write_pointer
    from store.progress import remove_progress

    served, db_root = args.db, args.db_root
    background = args.build is not None and not database_complete(args.db)
    if background:
        served = _starter_database(args)
        if served is None:
            return 1
        if not db_root:  # the pointer file and the progress record live in the root of both
            db_root = os.path.commonpath([os.path.realpath(args.db), os.path.realpath(served)])
    env = {"SHAPEDB_DB": served, "SHAPEDB_WORKERS": str(args.workers)}
    if db_root:
        env["SHAPEDB_DB_ROOT"] = db_root
    os.environ.update(env)
    _limit_malloc_arenas()
    settings = Settings()  # fails here, with the setting named, before any worker starts
    if settings.pointer_path is not None:
        # A fresh `serve` starts from --db: point the workers at it (a respawned
        # worker then follows later admin loads, not --db).
        try:
            write_pointer(settings.pointer_path, str(settings.under_root(settings.db)), None)
        except ValueError:
            if read_pointer(settings.pointer_path) is not None:
                os.remove(settings.pointer_path)
        remove_progress(settings.build_record_path)
    build = None
    try:
        if background:
            build = BackgroundBuild(args.build, os.path.abspath(args.db), settings, workers=args.build_workers,
                                    limit=args.build_limit)
            build.start()
            print(f"shapedb serve: serving {served} now; building {args.db} (preset {args.build!r}) in the "
                  f"background at nice {build.nice}, then swapping it in (progress: GET /readyz; log: "
                  f"{build.log_path})", file=sys.stderr, flush=True)
        uvicorn.run("service.app:app_from_env", factory=True, host=args.host, port=args.port,
                    workers=args.workers if args.workers > 1 else None, log_level=args.log_level,
                    timeout_graceful_shutdown=10)
    finally:
        if build is not None:
            build.stop()
    return 0


class RollStopped(Exception):
    """Why a rolling load (``shapedb load DIR --url A --url B ...``) stopped.

    ``code``: ``unreachable`` (no answer), ``not_ready`` (``/readyz`` is not 200 before the
    roll), ``refused`` (the replica answered 4xx; ``status`` and the replica's own error
    code ``reason``), ``not_confirmed`` (the replica did not report the new database within
    the settle timeout), ``version_mismatch`` (the replica loaded another version of DIR
    than the replicas before it). ``refused`` and ``version_mismatch`` exit 1, the others 2.
    """

    EXIT = {"refused": 1, "version_mismatch": 1}

    def __init__(self, code: str, url: str, message: str, status: int | None = None, reason: str | None = None):
        super().__init__(message)
        self.code, self.url, self.status, self.reason = code, url, status, reason

    @property
    def exit_status(self) -> int:
        return self.EXIT.get(self.code, 2)

    def as_dict(self) -> dict:
        return {"code": self.code, "url": self.url, "status": self.status, "reason": self.reason,
                "message": str(self)}


def _say(msg: str) -> None:
    print(f"shapedb load: {msg}", file=sys.stderr, flush=True)


def _db_label(ref: dict | None) -> str:
    """``name (version)`` of a ``{"name", "version"}`` mapping."""
    return "none" if not ref else f"{ref.get('name')} ({ref.get('version')})"


def _answer(resp) -> tuple[int, dict]:
    """(status, JSON body) of an httpx response; a body that is not JSON becomes an ``http_error``."""
    try:
        body = resp.json()
    except ValueError:
        body = {"error": {"code": "http_error", "message": resp.text[:300]}}
    return resp.status_code, body if isinstance(body, dict) else {}


def _refused(url: str, status: int, body: dict, what: str) -> RollStopped:
    err = body.get("error") if isinstance(body.get("error"), dict) else {}
    return RollStopped("refused", url, f"{what} answered {status} {err.get('code')}: {err.get('message')}",
                       status=status, reason=err.get("code"))


def _request(client, method: str, url: str, path: str, **kw) -> tuple[int, dict]:
    import httpx

    try:
        return _answer(client.request(method, url + path, **kw))
    except httpx.HTTPError as exc:
        raise RollStopped("unreachable", url, f"{method} {path}: {type(exc).__name__}: {exc}") from None


def _preflight(client, urls: list[str], headers: dict) -> dict[str, dict]:
    """``{url: /readyz body}`` of every replica, before anything is loaded: each must answer
    ``/readyz`` 200 and accept the token on ``GET /v1/admin/databases/status`` with no load running."""
    before = {}
    for url in urls:
        status, ready = _request(client, "GET", url, "/readyz")
        if status != 200:
            raise RollStopped("not_ready", url, f"/readyz answers {status}: {ready.get('error')}", status=status)
        status, st = _request(client, "GET", url, "/v1/admin/databases/status", headers=headers)
        if status != 200:
            raise _refused(url, status, st, "GET /v1/admin/databases/status")
        if (st.get("load") or {}).get("state") == "loading":
            raise RollStopped("refused", url, "a database load is already running there", status=409,
                              reason="load_in_progress")
        before[url] = ready
    return before


def _load_one(client, url: str, path: str, headers: dict, conflict_wait: float) -> dict:
    """POST the admin load (``wait=true``) to one replica; the ``current`` database it answers.
    409 (a load runs there, or the old environment of ``path`` still drains) is retried for
    ``conflict_wait`` seconds."""
    deadline = time.monotonic() + conflict_wait
    while True:
        status, body = _request(client, "POST", url, "/v1/admin/databases/load",
                                json={"path": path, "wait": True}, headers=headers)
        if status == 409 and time.monotonic() < deadline:
            time.sleep(0.2)
            continue
        if status != 200:
            raise _refused(url, status, body, "POST /v1/admin/databases/load")
        current = body.get("current")
        if not isinstance(current, dict) or not current.get("version"):
            raise RollStopped("refused", url, f"the load answered 200 without a current database: {body}",
                              status=status, reason="malformed_answer")
        return current


def _confirm(url: str, current: dict, headers: dict, confirmations: int, settle: float) -> float:
    """Seconds until ``confirmations`` polls in a row, each on a new connection (so that the
    kernel spreads them over the replica's workers), report ``current`` (path and version) in
    ``GET /v1/admin/databases/status`` and its version in ``GET /readyz`` (200)."""
    import httpx

    t0 = time.monotonic()
    ok = 0
    last = "no answer"
    while True:
        try:
            st = _answer(httpx.get(url + "/v1/admin/databases/status", headers=headers, timeout=10.0))
            rd = _answer(httpx.get(url + "/readyz", timeout=10.0))
            cur = st[1].get("current") or {}
            seen = (rd[1].get("database") or {}).get("version")
            good = (st[0] == 200 and rd[0] == 200 and cur.get("path") == current["path"]
                    and cur.get("version") == current["version"] and seen == current["version"])
            last = f"status {st[0]} {_db_label(cur)} at {cur.get('path')}, /readyz {rd[0]} version {seen}"
        except httpx.HTTPError as exc:
            good, last = False, f"{type(exc).__name__}: {exc}"
        ok = ok + 1 if good else 0
        if ok >= confirmations:
            return time.monotonic() - t0
        if time.monotonic() - t0 > settle:
            raise RollStopped("not_confirmed", url, f"not serving {_db_label(current)} after {settle:g} s "
                              f"(last answer: {last})")
        time.sleep(0.05)


def _roll_summary(path: str, urls: list[str], before: dict, done: list[dict], error: RollStopped | None) -> dict:
    loaded = {r["url"] for r in done}
    rest = [{"url": u, "state": "old", "database": (before.get(u) or {}).get("database"),
             "path": (before.get(u) or {}).get("path")} for u in urls if u not in loaded]
    return {"path": path, "state": "stopped" if error else "done",
            "database": done[0]["after"] if done else None, "replicas": done + rest,
            "error": error.as_dict() if error else None}


def _load(args) -> int:
    """``shapedb load DIR --url A [--url B ...]``: a rolling load, one replica at a time.

    Every replica must be ready and accept the token first (nothing is loaded otherwise).
    Then each in turn gets the admin load of DIR (``wait=true``: verified, indexed, swapped)
    and the roll waits until it reports the new database; the first refusal, an unreachable
    replica, an unconfirmed switch or another version of DIR than the first replica loaded
    stops the roll: the replicas after it keep their old database. Prints the progress on
    stderr and a JSON summary on stdout; exits 0 when every replica serves DIR, 1 when one
    refused (:class:`RollStopped`), 2 when one could not be reached or did not confirm.
    """
    import httpx

    token = args.token or os.environ.get("SHAPEDB_ADMIN_TOKEN")
    if not token:
        _say("give --token or set SHAPEDB_ADMIN_TOKEN")
        return 2
    urls = [u.rstrip("/") for u in args.url]
    if len(set(urls)) != len(urls):
        _say(f"a replica is named twice in --url: {urls}")
        return 2
    headers = {"Authorization": f"Bearer {token}", "Accept": "application/json"}
    before: dict[str, dict] = {}
    done: list[dict] = []
    error = None
    with httpx.Client(timeout=args.timeout) as client:
        try:
            before = _preflight(client, urls, headers)
            for k, url in enumerate(urls, 1):
                old = before[url].get("database")
                _say(f"[{k}/{len(urls)}] {url}: loading {args.dir} (serving {_db_label(old)})")
                t0 = time.monotonic()
                current = _load_one(client, url, args.dir, headers, args.conflict_wait)
                load_s = time.monotonic() - t0
                ref = {"name": current.get("name"), "version": current["version"]}
                if done and ref["version"] != done[0]["after"]["version"]:
                    done.append({"url": url, "state": "other", "before": old, "after": ref,
                                 "path": current.get("path"), "load_seconds": load_s})
                    raise RollStopped("version_mismatch", url, f"{args.dir} there is {_db_label(ref)}, not "
                                      f"{_db_label(done[0]['after'])} as on {done[0]['url']}")
                confirm_s = _confirm(url, current, headers, args.confirmations, args.settle_timeout)
                same = " (the same version as before)" if old and old.get("version") == ref["version"] else ""
                _say(f"[{k}/{len(urls)}] {url}: serving {_db_label(ref)}{same}; load {load_s:.2f} s, "
                     f"confirmed in {confirm_s:.2f} s")
                done.append({"url": url, "state": "new", "before": old, "after": ref, "path": current.get("path"),
                             "load_seconds": load_s, "confirm_seconds": confirm_s})
        except RollStopped as exc:
            error = exc
    summary = _roll_summary(args.dir, urls, before, done, error)
    json.dump(summary, sys.stdout, indent=1)
    sys.stdout.write("\n")
    if error is None:
        _say(f"every replica ({len(urls)}) serves {_db_label(summary['database'])}")
        return 0
    _say(f"stopped at {error.url}: {error.code}: {error}")
    if not before:
        _say("nothing was loaded (the check before the roll failed)")
    new = [r["url"] for r in done if r["state"] == "new"]
    other = [r["url"] for r in done if r["state"] == "other"]
    old = [f"{r['url']} ({_db_label(r['database'])})" for r in summary["replicas"] if r["state"] == "old"]
    if new:
        _say(f"on the new database {_db_label(done[0]['after'])}: {', '.join(new)}")
    if other:
        _say(f"on another version of {args.dir}: {', '.join(other)}")
    if before and old:
        _say(f"still on their old database: {', '.join(old)}")
    return error.exit_status


def register(sub) -> None:
    """Add ``serve`` and ``load`` to the ``shapedb`` command's subparsers."""
    p = sub.add_parser("serve", help="serve a database over HTTP (uvicorn)")
    p.add_argument("--db", required=True, help="database directory")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--workers", type=int, default=1, help="worker processes (each loads the database)")
    p.add_argument("--db-root", default=os.environ.get("SHAPEDB_DB_ROOT"),
                   help="admin loads stay under this directory (default: $SHAPEDB_DB_ROOT); "
                        "the admin token comes from $SHAPEDB_ADMIN_TOKEN")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    p.add_argument("--build", default=None, metavar="PRESET",
                   help="if --db is not a complete database: serve --starter at once, build --db from PRESET "
                        "in the background (nice 19) and swap it in once it is complete and verified")
    p.add_argument("--starter", default=None, metavar="DIR",
                   help="with --build: the database served meanwhile, built first (foreground) when it is not "
                        "complete (default: DIR 'starter' beside --db)")
    p.add_argument("--starter-preset", default="starter", metavar="PRESET",
                   help="with --build: the preset of --starter (default: starter, 17 shapes)")
    p.add_argument("--build-workers", type=int, default=None, metavar="N",
                   help="with --build: worker processes of the builds (default: CPU count)")
    p.add_argument("--build-limit", type=int, default=None, metavar="N",
                   help="with --build: only the first N shapes of PRESET (tests)")
    p.set_defaults(func=_serve)

    p = sub.add_parser("load", help="make running services switch to another database, one replica at a time "
                                     "(admin route)")
    p.add_argument("dir", help="database directory, under each service's db_root (absolute or relative to it)")
    p.add_argument("--url", required=True, action="append",
                   help="service URL, e.g. http://127.0.0.1:8000; repeat it for a rolling load over replicas, "
                        "in this order (each replica's own address, not a proxy's)")
    p.add_argument("--token", help="admin token (default: $SHAPEDB_ADMIN_TOKEN)")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds a replica gets to verify + index")
    p.add_argument("--settle-timeout", type=float, default=60.0,
                   help="seconds a replica gets, after its load, to report the new database on every poll")
    p.add_argument("--confirmations", type=int, default=3,
                   help="polls in a row, each on a new connection, that must report the new database")
    p.add_argument("--conflict-wait", type=float, default=10.0,
                   help="seconds a 409 (a load running on that replica) is retried before it stops the roll")
    p.set_defaults(func=_load)
