"""Prometheus metrics of one broker, in its own registry (so several brokers can live in one process)."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, start_http_server


class BrokerMetrics:
    """Queue length, workers, in-flight per worker, latency per task kind, outcome and requeue counters."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        self.queue_length = Gauge("asbuilt_vlm_queue_length", "Tasks waiting for a worker", registry=r)
        self.workers = Gauge("asbuilt_vlm_workers", "Live vlm_worker instances", registry=r)
        self.inflight = Gauge("asbuilt_vlm_inflight", "Tasks in flight per worker", ["worker"], registry=r)
        self.latency = Histogram(
            "asbuilt_vlm_task_seconds", "Time from submission to answer", ["kind"], registry=r,
            buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0),
        )
        self.tasks = Counter("asbuilt_vlm_tasks", "Tasks by kind and outcome", ["kind", "outcome"], registry=r)
        self.requeues = Counter("asbuilt_vlm_requeues", "Attempts requeued, by reason", ["reason"], registry=r)
        self._server = None

    def serve_http(self, port: int, host: str = "127.0.0.1") -> int:
        """Expose /metrics on host:port; returns the bound port."""
        server, _thread = start_http_server(port, addr=host, registry=self.registry)
        self._server = server
        return int(server.server_address[1])

    def close(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
