"""Broker paths over real zenoh (broker and workers in this process, each with its own session):
busy queue, deadlines, attempt timeouts with requeue, cache hits, bad input, many concurrent callers."""

from __future__ import annotations

import threading
import time

import httpx
import numpy as np
import pytest

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.errors import AsbuiltError, Busy, DeadlineExceeded, InputError, ModelOutputError
from asbuilt.core.messages.jobs import Empty
from asbuilt.core.messages.vlm import LabelMasksTask, ParseInstructionTask, VlmRequest
from asbuilt.core.testing import free_port
from asbuilt.vlm_broker.main import BrokerService
from asbuilt.vlm_broker.settings import VlmBrokerSettings
from asbuilt.vlm_worker.main import setup as worker_setup
from asbuilt.vlm_worker.settings import VlmWorkerSettings


class Stack:
    """A broker and workers on their own buses; `caller` submits."""

    def __init__(self) -> None:
        self.buses: list[Bus] = []
        self.closers: list = []
        self.caller = self._bus("test-caller")
        self.service: BrokerService | None = None

    def _bus(self, name: str, instance: str = "") -> Bus:
        bus = Bus(name, instance=instance)
        self.buses.append(bus)
        return bus

    def broker(self, **settings) -> BrokerService:
        bus = self._bus("vlm_broker")
        self.service = BrokerService(bus, VlmBrokerSettings(**settings))
        self.closers.append(self.service)
        return self.service

    def worker(self, instance: str, **settings):
        bus = self._bus("vlm_worker", instance)
        w = worker_setup(bus, VlmWorkerSettings(**settings))
        bus.declare_liveliness()
        self.closers.append(w)
        return w

    def wait_workers(self, n: int) -> None:
        deadline = time.monotonic() + 10
        while len(self.service.broker.stats().workers) != n:
            assert time.monotonic() < deadline, "broker did not see the workers"
            time.sleep(0.02)

    def submit(self, task, deadline_s: float = 10.0, task_id: str = ""):
        return self.caller.request(keys.VLM_SUBMIT, VlmRequest(task=task, deadline_s=deadline_s, task_id=task_id), timeout_s=deadline_s + 3)

    def close(self) -> None:
        for c in self.closers:
            c.close()
        for b in reversed(self.buses):
            b.close()


@pytest.fixture
def stack(zenoh_router):
    s = Stack()
    yield s
    s.close()


def _task(i: int) -> ParseInstructionTask:
    return ParseInstructionTask(text=f"Open the valve number {i}")


def test_full_queue_answers_busy_at_once(stack):
    """One task holds the only worker slot for longer than any deadline here and two more wait in the queue of
    two: a fourth submission is refused with Busy at once, and each of the three gets exactly one reply (its
    deadline error), however slowly the machine runs."""
    stack.broker(queue_size=2, worker_concurrency=1)
    stack.worker("slow", backend="sleep", sleep_s=20)
    stack.wait_workers(1)
    results: list = []

    def submit(i):
        try:
            results.append(stack.submit(_task(i), deadline_s=8))
        except AsbuiltError as exc:
            results.append(exc)

    threads = [threading.Thread(target=submit, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 6
    while stack.service.broker.stats().queue_length < 2:
        assert time.monotonic() < deadline, f"the two waiting tasks never queued: {stack.service.broker.stats()}"
        time.sleep(0.01)
    start = time.monotonic()
    with pytest.raises(Busy, match="queue is full"):
        stack.submit(_task(99))
    assert time.monotonic() - start < 1.0
    for t in threads:
        t.join(20)
    assert len(results) == 3 and all(isinstance(r, DeadlineExceeded) for r in results), results
    assert stack.service.broker.stats().busy == 1


def test_deadline_without_workers_and_with_a_slow_worker(stack):
    stack.broker()
    start = time.monotonic()
    with pytest.raises(DeadlineExceeded, match="no vlm_worker alive"):
        stack.submit(_task(1), deadline_s=0.4)
    assert 0.35 < time.monotonic() - start < 2.0
    stack.worker("slow", backend="sleep", sleep_s=4.0)
    stack.wait_workers(1)
    start = time.monotonic()
    with pytest.raises(DeadlineExceeded):
        stack.submit(_task(2), deadline_s=0.4)
    assert time.monotonic() - start < 3.0


def test_attempts_that_time_out_are_requeued_at_most_three_times(stack):
    stack.broker(attempt_timeout_s=0.15, max_attempts=3)
    stack.worker("slow", backend="sleep", sleep_s=0.6)
    stack.wait_workers(1)
    with pytest.raises(DeadlineExceeded, match="after 3 attempts"):
        stack.submit(_task(3), deadline_s=5)
    stats = stack.service.broker.stats()
    assert stats.requeued == 2 and stats.failed == 1


def test_identical_tasks_are_answered_from_the_cache(stack):
    port = free_port()
    stack.broker(metrics_port=port)
    w = stack.worker("fast", backend="heuristic", embeddings="off")
    stack.wait_workers(1)
    first = stack.submit(_task(4), task_id="a")
    second = stack.submit(_task(4), task_id="b")
    assert not first.cached and first.attempts == 1 and first.worker == "fast"
    assert second.cached and second.attempts == 0 and second.task_id == "b"
    assert second.answer == first.answer and w.answered == 1
    other = stack.submit(_task(5))
    assert not other.cached and w.answered == 2
    stats = stack.caller.request(keys.VLM_BROKER_STATS, Empty(), timeout_s=2)
    assert stats.cache_hits == 1 and stats.answered == 3
    text = httpx.get(f"http://127.0.0.1:{port}/metrics", timeout=5).text
    assert 'asbuilt_vlm_tasks_total{kind="parse_instruction",outcome="cached"} 1.0' in text


def test_bad_tasks_are_refused_without_a_worker_attempt(stack):
    stack.broker()
    w = stack.worker("fast", backend="heuristic", embeddings="off")
    stack.wait_workers(1)
    img = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(InputError, match="duplicates"):
        stack.submit(LabelMasksTask(image=img, mask_ids=[1, 1], vocabulary=["door"]))
    assert w.answered == 0


def test_many_concurrent_callers_beyond_the_bus_pool(stack):
    """32 callers (the bus pool has 8 threads), all reusing one task_id: each still gets its own answer."""
    stack.broker(worker_concurrency=8, queue_size=128)
    for i in range(2):
        stack.worker(f"w{i}", backend="sleep", sleep_s=1.0)
    stack.wait_workers(2)
    out: dict[int, object] = {}

    def submit(i):
        try:
            out[i] = stack.submit(_task(100 + i), task_id="same-id-from-every-caller")
        except AsbuiltError as exc:
            out[i] = exc

    threads = [threading.Thread(target=submit, args=(i,)) for i in range(32)]
    start = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join(20)
    elapsed = time.monotonic() - start
    assert len(out) == 32 and all(r.answer.parsed["prompt"] == f"Open the valve number {100 + i}" for i, r in out.items())
    assert elapsed < 8.0, f"32 tasks on 16 slots of 1 s took {elapsed:.2f} s: submissions were serialised (32 s)"


def test_model_output_errors_reach_the_caller_without_retries(stack):
    """An `openai` worker against a local chat-completions protocol fake (no model can run here) that
    replies with prose instead of JSON: the caller gets ModelOutputError after one attempt."""
    import json
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    hits: list[str] = []

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args) -> None:
            pass

        def do_POST(self) -> None:
            self.rfile.read(int(self.headers.get("content-length", 0)))
            hits.append(self.path)
            body = json.dumps({"choices": [{"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": "It is a valve."}}]}).encode()
            self.send_response(200)
            self.send_header("content-type", "application/json")
            self.send_header("content-length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    try:
        stack.broker()
        stack.worker("llm", backend="openai", openai_base_url=f"http://127.0.0.1:{httpd.server_address[1]}/v1", openai_model="qwen2.5-vl")
        stack.wait_workers(1)
        with pytest.raises(ModelOutputError, match="not valid JSON"):
            stack.submit(_task(7))
        assert hits == ["/v1/chat/completions"]
        assert stack.service.broker.stats().requeued == 0
    finally:
        httpd.shutdown()
        httpd.server_close()
