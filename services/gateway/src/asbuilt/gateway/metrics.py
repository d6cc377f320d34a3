"""Prometheus metrics: requests by route and status, request durations, jobs by status, queue length."""

from __future__ import annotations

import time
from typing import Callable

from fastapi import FastAPI, Request, Response
from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Counter, Histogram, generate_latest
from prometheus_client.core import GaugeMetricFamily

from .db import ACTIVE, TERMINAL


class JobCollector:
    """Reads job counts from the database at scrape time."""

    def __init__(self, counts: Callable[[], dict[str, int]]) -> None:
        self.counts = counts

    def collect(self):
        counts = self.counts()
        g = GaugeMetricFamily("asbuilt_gateway_jobs", "Jobs by status", labels=["status"])
        for status in (*ACTIVE, *TERMINAL):
            g.add_metric([status], counts.get(status, 0))
        yield g
        q = GaugeMetricFamily("asbuilt_gateway_queue_length", "Jobs accepted or running")
        q.add_metric([], sum(counts.get(s, 0) for s in ACTIVE))
        yield q


def install(app: FastAPI, counts: Callable[[], dict[str, int]]) -> CollectorRegistry:
    """Add the request middleware and GET /metrics; returns the registry."""
    registry = CollectorRegistry()
    requests = Counter("asbuilt_gateway_requests", "HTTP requests", ["method", "route", "status"], registry=registry)
    durations = Histogram(
        "asbuilt_gateway_request_seconds", "HTTP request durations", ["method", "route"], registry=registry,
        buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10),
    )
    registry.register(JobCollector(counts))

    @app.middleware("http")
    async def _measure(request: Request, call_next):
        start = time.perf_counter()
        status = 500
        try:
            response = await call_next(request)
            status = response.status_code
            return response
        finally:
            route = request.scope.get("route")
            path = getattr(route, "path", None) or "unmatched"
            requests.labels(request.method, path, str(status)).inc()
            durations.labels(request.method, path).observe(time.perf_counter() - start)

    @app.get("/metrics", tags=["operations"], summary="Prometheus metrics", response_class=Response)
    async def metrics() -> Response:
        return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)

    return registry
