#!/usr/bin/env python3
"""Render docker/nginx.conf.in or docker/haproxy.cfg.in for a set of replicas (stdout).

    python3 docker/render-proxy.py nginx --listen 127.0.0.1:8080 --server 127.0.0.1:8001 \\
        --server 127.0.0.1:8002 --prefix /tmp/px
    python3 docker/render-proxy.py haproxy --listen :8080 --server replica-1:8000 \\
        --server replica-2:8000 --resolvers system

``--server`` (repeated) is a replica's ``host:port``, in order; ``--prefix`` (nginx)
the directory of the pid file and the temporary files; ``--error-log`` and
``--access-log`` (nginx) default to files in the prefix; ``--resolvers`` (HAProxy) a
resolvers section for servers named by host name (containers). Standard library only.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
TEMPLATES = {"nginx": HERE / "nginx.conf.in", "haproxy": HERE / "haproxy.cfg.in"}
INDENT = {"nginx": " " * 8, "haproxy": " " * 4}


def server_lines(proxy: str, servers: list[str], resolvers: str | None) -> list[str]:
    """The upstream (nginx) or backend (HAProxy) lines of ``servers`` (``host:port`` each)."""
    if proxy == "nginx":
        # Left out for 2 s after 1 failed attempt (passive check): the next
        # request goes to another replica meanwhile.
        return [f"server {s} max_fails=1 fail_timeout=2s;" for s in servers]
    extra = f" resolvers {resolvers} init-addr last,libc,none" if resolvers else ""
    return [f"server r{i} {s}{extra}" for i, s in enumerate(servers, 1)]


def render(proxy: str, listen: str, servers: list[str], prefix: str | None = None, error_log: str | None = None,
           access_log: str | None = None, resolvers: str | None = None) -> str:
    """The configuration text of ``proxy`` ("nginx" or "haproxy")."""
    if not servers:
        raise ValueError("at least one --server")
    text = TEMPLATES[proxy].read_text()
    values = {"LISTEN": listen, "SERVERS": ("\n" + INDENT[proxy]).join(server_lines(proxy, servers, resolvers))}
    if proxy == "nginx":
        if prefix is None:
            raise ValueError("nginx needs --prefix (pid file, temporary files)")
        values.update(PREFIX=prefix, ERROR_LOG=error_log or f"{prefix}/error.log",
                      ACCESS_LOG=access_log or "off")
    for key, value in values.items():
        text = text.replace(f"@{key}@", value)
    left = sorted({m for line in text.splitlines() if not line.lstrip().startswith("#")
                   for m in re.findall(r"@[A-Z_]+@", line)})
    if left:
        raise ValueError(f"unfilled template names: {left}")
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("proxy", choices=sorted(TEMPLATES))
    ap.add_argument("--listen", required=True, help="address the proxy listens on, e.g. 127.0.0.1:8080 or :8080")
    ap.add_argument("--server", action="append", required=True, help="a replica's host:port (repeat)")
    ap.add_argument("--prefix", help="nginx: directory of the pid file and temporary files")
    ap.add_argument("--error-log", help="nginx: error log (default PREFIX/error.log)")
    ap.add_argument("--access-log", help="nginx: access log (default off)")
    ap.add_argument("--resolvers", help="HAProxy: resolve the servers' host names with this resolvers section")
    args = ap.parse_args(argv)
    try:
        sys.stdout.write(render(args.proxy, args.listen, args.server, args.prefix, args.error_log, args.access_log,
                                args.resolvers))
    except ValueError as exc:
        print(f"render-proxy.py: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
