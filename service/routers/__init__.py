"""One router per resource: match, entries, info, health, admin, metrics."""

from service.routers import admin, entries, health, info, match, metrics

ROUTERS = (match.router, entries.router, info.router, health.router, admin.router, metrics.router)

__all__ = ["ROUTERS"]
