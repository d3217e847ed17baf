"""One router per resource: match, entries, info, health, admin, metrics."""

from service.routers import admin, entries, health, info, match, metrics

# Tried in this order (service.app.add_routes: one flat list, each route ahead
# at a cost): the hot path first.
ROUTERS = (match.router, entries.router, info.router, health.router, admin.router, metrics.router)

__all__ = ["ROUTERS"]
