"""One router per resource: match, entries, info, health, admin, metrics; and the
benchmark's baselines (bench), which the app includes only when enabled."""

from service.routers import admin, bench, entries, health, info, match, metrics

#: The resource routers, in the order the app includes them (the hot path first).
ROUTERS = (match.router, entries.router, info.router, health.router, admin.router, metrics.router)
#: ``/v1/_empty`` (bench/bench_http.py), included only with ``SHAPEDB_BENCH_ROUTES=1``.
BENCH_ROUTER = bench.router

__all__ = ["BENCH_ROUTER", "ROUTERS"]
