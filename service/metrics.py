"""Prometheus metrics of one app instance (one registry per app, none at import time).

With ``--workers N`` every worker has its own registry: ``/metrics`` reports
the worker that answered (label ``pid`` on ``shapedb_worker_info``).
"""

from __future__ import annotations

import bisect
import os
import threading
import time
from collections.abc import Sequence

from prometheus_client import CollectorRegistry, Counter, Gauge, generate_latest
from prometheus_client.exposition import CONTENT_TYPE_LATEST
from prometheus_client.metrics_core import HistogramMetricFamily
from prometheus_client.utils import floatToGoString

LATENCY_BUCKETS = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
SEARCH_BUCKETS = (1e-5, 2.5e-5, 5e-5, 1e-4, 2.5e-4, 5e-4, 1e-3, 2.5e-3, 5e-3, 0.01, 0.025, 0.05, 0.1, 0.5, 1.0)


class LabelledHistogram:
    """A Prometheus histogram with labels, for the request path: one bisect and one lock
    per observation (``prometheus_client.Histogram`` takes a lock per bucket it updates,
    and ``labels()`` validates on every call: several microseconds per request here).

    Exposed as ``prometheus_client.Histogram`` exposes it: ``<name>_bucket`` (cumulative,
    ``le`` as Prometheus formats it, ``+Inf`` last), ``<name>_count`` and ``<name>_sum``
    per label set (no ``_created`` series). An observation ``v`` counts in every bucket
    whose bound is ``>= v``.
    """

    def __init__(self, name: str, documentation: str, labelnames: Sequence[str], buckets: Sequence[float],
                 registry: CollectorRegistry) -> None:
        bounds = [float(b) for b in buckets]
        if bounds != sorted(set(bounds)) or not bounds:
            raise ValueError(f"histogram buckets must be strictly increasing, got {list(buckets)}")
        if bounds[-1] != float("inf"):
            bounds.append(float("inf"))
        self.name, self.documentation, self.labelnames = name, documentation, tuple(labelnames)
        self._bounds = bounds
        self._le = [floatToGoString(b) for b in bounds]
        self._series: dict[tuple, list] = {}  # label values -> [per-bucket counts..., sum]
        self._lock = threading.Lock()
        registry.register(self)

    def observe(self, labels: tuple, value: float) -> None:
        """Count ``value`` under the label values ``labels`` (a tuple of str, in labelnames order)."""
        i = bisect.bisect_left(self._bounds, value)
        with self._lock:
            series = self._series.get(labels)
            if series is None:
                if len(labels) != len(self.labelnames):
                    raise ValueError(f"{self.name}: {len(self.labelnames)} label values expected, got {labels!r}")
                series = self._series[labels] = [0] * len(self._bounds) + [0.0]
            series[i] += 1
            series[-1] += value

    def collect(self):
        family = HistogramMetricFamily(self.name, self.documentation, labels=self.labelnames)
        with self._lock:
            snapshot = [(labels, list(series)) for labels, series in self._series.items()]
        for labels, series in snapshot:
            running, buckets = 0, []
            for le, n in zip(self._le, series):
                running += n
                buckets.append((le, running))
            family.add_metric(list(labels), buckets, series[-1])
        yield family

    def describe(self):
        yield HistogramMetricFamily(self.name, self.documentation, labels=self.labelnames)


class Metrics:
    """The service's metrics; :class:`MetricsMiddleware` feeds the HTTP ones."""

    content_type = CONTENT_TYPE_LATEST

    def __init__(self) -> None:
        r = self.registry = CollectorRegistry(auto_describe=True)
        self.requests = Counter("shapedb_http_requests_total", "HTTP requests by route template and status",
                                ["method", "route", "status"], registry=r)
        self.latency = LabelledHistogram("shapedb_http_request_duration_seconds",
                                         "HTTP request latency by route template", ["method", "route"],
                                         LATENCY_BUCKETS, r)
        self.in_flight = Gauge("shapedb_http_requests_in_flight", "Requests being served", registry=r)
        self.search = LabelledHistogram("shapedb_search_seconds", "Index search time per query",
                                        ["variant", "mode"], SEARCH_BUCKETS, r)
        self.database = Gauge("shapedb_database_info", "The database served (value 1): name and version",
                              ["name", "version"], registry=r)
        self.entries = Gauge("shapedb_database_entries", "Entries of the database served", registry=r)
        self.descriptor_bytes = Gauge("shapedb_descriptor_ram_bytes", "RAM held by the descriptor indexes",
                                      registry=r)
        self.swaps = Counter("shapedb_database_swaps_total", "Databases swapped in (start-up included)",
                             registry=r)
        self.data_corrupt = Counter("shapedb_data_corrupt_total",
                                    "Payload reads refused: the blob does not match its stored checksum",
                                    registry=r)
        self.load_failures = Counter("shapedb_database_load_failures_total", "Databases refused", registry=r)
        Gauge("shapedb_worker_info", "This worker process (value 1)", ["pid"], registry=r).labels(
            str(os.getpid())).set(1)
        # Labelled children by label values: ``labels()`` validates and locks
        # on every call, a few microseconds per request on the hot path.
        self._children: dict[tuple, object] = {}

    def _child(self, metric, *values: str):
        key = (metric._name, *values)
        child = self._children.get(key)
        if child is None:
            child = self._children[key] = metric.labels(*values)
        return child

    def observe_search(self, variant: str, mode: str, micros: int) -> None:
        self.search.observe((variant, mode), micros * 1e-6)

    def observe_request(self, method: str, route: str, status: int, seconds: float) -> None:
        """One HTTP request: its latency by route template, and its count by status."""
        self.latency.observe((method, route), seconds)
        self._child(self.requests, method, route, str(status)).inc()

    def set_database(self, db) -> None:
        self.database.clear()
        self.database.labels(db.name, db.version).set(1)
        self.entries.set(db.entries)
        self.descriptor_bytes.set(db.descriptor_ram_bytes)
        self.swaps.inc()

    def render(self) -> bytes:
        return generate_latest(self.registry)


class MetricsMiddleware:
    """Pure ASGI middleware: request count and latency per route template."""

    def __init__(self, app, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        status = [500]

        async def send_wrapper(message):
            if message["type"] == "http.response.start":
                status[0] = message["status"]
            await send(message)

        m = self.metrics
        m.in_flight.inc()
        t0 = time.perf_counter()
        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            route = scope.get("route")
            template = getattr(route, "path", None) or "unmatched"
            method = scope.get("method", "")
            m.observe_request(method, template, status[0], time.perf_counter() - t0)
            m.in_flight.dec()
