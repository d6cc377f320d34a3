"""Broker across real processes: 3 worker processes, 200 tasks from many caller threads, one worker SIGKILLed mid-run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import httpx

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.errors import AsbuiltError
from asbuilt.core.messages.jobs import Empty
from asbuilt.core.messages.vlm import ParseInstructionTask, VlmRequest, VlmResponse
from asbuilt.core.testing import free_port

N_TASKS = 200
N_CALLERS = 16


def _spawn(module: str, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", module], env={**os.environ, "ASBUILT_LOG_LEVEL": "WARNING", **env}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _wait_for(cond, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if cond():
                return
        except AsbuiltError:
            pass
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_200_tasks_survive_a_killed_worker_with_exactly_one_answer_each(zenoh_router):
    metrics_port = free_port()
    procs = [_spawn("asbuilt.vlm_broker", {"ASBUILT_VLM_BROKER_WORKER_CONCURRENCY": "2", "ASBUILT_VLM_BROKER_METRICS_PORT": str(metrics_port)})]
    workers = {f"vlmw-{i}": _spawn("asbuilt.vlm_worker", {"ASBUILT_VLM_BACKEND": "sleep", "ASBUILT_VLM_SLEEP_S": "0.05", "ASBUILT_INSTANCE_ID": f"vlmw-{i}"}) for i in range(3)}
    procs += list(workers.values())
    bus = Bus("test-caller")
    try:
        _wait_for(lambda: len(bus.request(keys.VLM_BROKER_STATS, Empty(), timeout_s=2).workers) == 3, 30, "broker to see 3 workers")
        replies: dict[int, list] = {}
        lock = threading.Lock()
        answered = threading.Event()
        next_task = iter(range(N_TASKS))

        def caller() -> None:
            while True:
                with lock:
                    i = next(next_task, None)
                if i is None:
                    return
                text = f"Open the door number {i} next to the pump"
                out = bus.request_all(keys.VLM_SUBMIT, VlmRequest(task=ParseInstructionTask(text=text), deadline_s=20, task_id=f"t{i}"), timeout_s=25)
                with lock:
                    replies[i] = out
                    if len(replies) >= 40:
                        answered.set()

        threads = [threading.Thread(target=caller) for _ in range(N_CALLERS)]
        for t in threads:
            t.start()
        assert answered.wait(30)
        victim = workers["vlmw-1"]
        victim.send_signal(signal.SIGKILL)
        victim.wait(5)
        for t in threads:
            t.join(60)
        assert len(replies) == N_TASKS
        by_worker: dict[str, int] = {}
        for i, out in replies.items():
            assert len(out) == 1, f"task {i}: {len(out)} replies"
            resp = out[0]
            assert isinstance(resp, VlmResponse), f"task {i}: {resp!r}"
            assert resp.task_id == f"t{i}" and resp.answer.parsed["prompt"] == f"Open the door number {i} next to the pump"
            assert resp.answer.parsed["referent_object_hierarchy"] == ["pump"] and not resp.cached
            assert 1 <= resp.attempts <= 3
            by_worker[resp.worker] = by_worker.get(resp.worker, 0) + 1
        assert set(by_worker) == set(workers) and sum(by_worker.values()) == N_TASKS
        stats = bus.request(keys.VLM_BROKER_STATS, Empty(), timeout_s=2)
        assert sorted(stats.workers) == ["vlmw-0", "vlmw-2"]
        assert stats.answered == N_TASKS and stats.failed == 0 and stats.queue_length == 0
        assert stats.requeued >= 1, "the killed worker had tasks in flight; they must have been requeued"
        assert any(r[0].attempts >= 2 for r in replies.values())
        text = httpx.get(f"http://127.0.0.1:{metrics_port}/metrics", timeout=5).text
        assert f'asbuilt_vlm_tasks_total{{kind="parse_instruction",outcome="answered"}} {float(N_TASKS)}' in text
        assert "asbuilt_vlm_requeues_total" in text and "asbuilt_vlm_task_seconds_bucket" in text
        assert "asbuilt_vlm_workers 2.0" in text
    finally:
        bus.close()
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
