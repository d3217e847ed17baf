"""GET /metrics: Prometheus text exposition of this worker."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from service.deps import MetricsDep

router = APIRouter(tags=["metrics"])


@router.get("/metrics", response_class=Response)
async def metrics(m: MetricsDep):
    return Response(m.render(), media_type=m.content_type)
