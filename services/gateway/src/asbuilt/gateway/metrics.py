"""Prometheus metrics: requests by route and status, request durations, jobs by status, queue length."""

from __future__ import annotations

import time
from typing import Callable

from fastapi import FastAPI, Response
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

    app.add_middleware(_Measure, requests=requests, durations=durations)

    @app.get("/metrics", tags=["operations"], summary="Prometheus metrics", response_class=Response)
    async def metrics() -> Response:
        return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)

    return registry


class _Measure:
    """Pure ASGI middleware counting requests by method, route template and status, and timing them."""

    def __init__(self, app, requests: Counter, durations: Histogram) -> None:
        self.app = app
        self.requests = requests
        self.durations = durations

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        status = 500

        async def _send(message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, _send)
        finally:
            path = getattr(scope.get("route"), "path", None) or "unmatched"
            self.requests.labels(scope["method"], path, str(status)).inc()
            self.durations.labels(scope["method"], path).observe(time.perf_counter() - start)
