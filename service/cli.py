"""``shapedb serve`` and ``shapedb load`` (registered through the ``shapedb.commands`` entry point)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys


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


def _load(args) -> int:
    import httpx

    token = args.token or os.environ.get("SHAPEDB_ADMIN_TOKEN")
    if not token:
        print("shapedb load: give --token or set SHAPEDB_ADMIN_TOKEN", file=sys.stderr)
        return 2
    url = args.url.rstrip("/") + "/v1/admin/databases/load"
    try:
        resp = httpx.post(url, json={"path": args.dir, "wait": True}, timeout=args.timeout,
                          headers={"Authorization": f"Bearer {token}", "Accept": "application/json"})
    except httpx.HTTPError as exc:
        print(f"shapedb load: {url}: {exc}", file=sys.stderr)
        return 2
    try:
        body = resp.json()
    except ValueError:
        body = {"error": {"code": "http_error", "message": resp.text[:300]}}
    if resp.status_code >= 400:
        err = body.get("error", {}) if isinstance(body, dict) else {}
        print(f"shapedb load: refused ({resp.status_code} {err.get('code')}): {err.get('message')}", file=sys.stderr)
        return 1
    json.dump(body, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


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

    p = sub.add_parser("load", help="make a running service switch to another database (admin route)")
    p.add_argument("dir", help="database directory, under the service's db_root (absolute or relative to it)")
    p.add_argument("--url", required=True, help="service URL, e.g. http://127.0.0.1:8000")
    p.add_argument("--token", help="admin token (default: $SHAPEDB_ADMIN_TOKEN)")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds to wait for verify + index")
    p.set_defaults(func=_load)
