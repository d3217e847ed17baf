"""``shapedb serve`` and ``shapedb load`` (registered through the ``shapedb.commands`` entry point)."""

from __future__ import annotations

import json
import os
import sys


def _serve(args) -> int:
    import uvicorn

    from service.settings import Settings
    from service.state import read_pointer, write_pointer

    env = {"SHAPEDB_DB": args.db, "SHAPEDB_WORKERS": str(args.workers)}
    if args.db_root:
        env["SHAPEDB_DB_ROOT"] = args.db_root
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
    uvicorn.run("service.app:app_from_env", factory=True, host=args.host, port=args.port,
                workers=args.workers if args.workers > 1 else None, log_level=args.log_level,
                timeout_graceful_shutdown=10)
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
    p.set_defaults(func=_serve)

    p = sub.add_parser("load", help="make a running service switch to another database (admin route)")
    p.add_argument("dir", help="database directory, under the service's db_root (absolute or relative to it)")
    p.add_argument("--url", required=True, help="service URL, e.g. http://127.0.0.1:8000")
    p.add_argument("--token", help="admin token (default: $SHAPEDB_ADMIN_TOKEN)")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds to wait for verify + index")
    p.set_defaults(func=_load)
