"""Prometheus metrics of one app: request counts and latencies by route template, observations, categories.

Each app has its own registry (several apps can live in one test process). Observation and category figures are
read from the hub at scrape time by a custom collector, so the core keeps no Prometheus objects.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from schemas.errors import INTERNAL
from service.core import CellHub

__all__ = ["Metrics"]


class _HubCollector(Collector):
    def __init__(self, hub: CellHub) -> None:
        self.hub = hub

    def collect(self) -> Iterator[Metric]:
        obs = CounterMetricFamily(
            "artgrid_observations", "Observations answered, by cell and mode (learn, recognize).",
            labels=["cell", "mode"],
        )
        for (cell, mode), n in sorted(self.hub.observed.items()):
            obs.add_metric([cell, mode], n)
        yield obs
        cats = GaugeMetricFamily("artgrid_categories", "Categories per cell and level.", labels=["cell", "level"])
        cells = GaugeMetricFamily("artgrid_cells", "Cells served by this instance.")
        counts = self.hub.category_counts()
        for cell, ga1, ga2 in counts:
            cats.add_metric([cell, "1"], ga1)
            cats.add_metric([cell, "2"], ga2)
        cells.add_metric([], len(counts))
        yield cats
        yield cells


class Metrics:
    """The registry and the ASGI middleware that fills it."""

    def __init__(self, hub: CellHub) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter(
            "artgrid_http_requests", "HTTP requests by method, route template and status.",
            ["method", "route", "status"], registry=self.registry,
        )
        self.latency = Histogram(
            "artgrid_http_request_duration_seconds", "HTTP request latency by method and route template.",
            ["method", "route"], registry=self.registry,
            buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0),
        )
        self.registry.register(_HubCollector(hub))

    def middleware(self, app: ASGIApp) -> ASGIApp:
        """Wrap ``app`` so every HTTP request is counted and timed under its route template."""

        async def wrapped(scope: Scope, receive: Receive, send: Send) -> None:
            if scope["type"] != "http":
                await app(scope, receive, send)
                return
            status = {"code": INTERNAL.status}  # no response started: the app failed

            async def record(message: Message) -> None:
                if message["type"] == "http.response.start":
                    status["code"] = int(message["status"])
                await send(message)

            t0 = time.perf_counter()
            try:
                await app(scope, receive, record)
            finally:
                route = scope.get("route")
                template = getattr(route, "path", None) or "unmatched"
                method = scope.get("method", "GET")
                self.latency.labels(method, template).observe(time.perf_counter() - t0)
                self.requests.labels(method, template, str(status["code"])).inc()

        return wrapped
