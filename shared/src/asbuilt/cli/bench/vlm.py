"""VLM broker: overhead against a direct worker request, and throughput scaling with 1, 2, 4 workers of fixed latency.

Starts its own zenoh router, broker and worker processes on loopback. Workers run the `sleep` backend,
a benchmark stand-in that waits a fixed time and answers with the heuristic rules (no model).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the VLM broker benchmark."""
    parser.add_argument("--tasks", type=int, default=300, help="tasks per overhead measurement (default 300)")
    parser.add_argument("--callers", type=int, default=8, help="concurrent caller threads in the overhead test (default 8)")
    parser.add_argument("--delay-s", type=float, default=0.2, help="fixed time per task of the scaling workers (default 0.2)")
    parser.add_argument("--workers", default="1,2,4", help="worker counts of the scaling test (default 1,2,4)")
    parser.add_argument("--concurrency", type=int, default=1, help="tasks in flight per worker in the scaling test (default 1)")
    parser.add_argument("--rounds", type=int, default=20, help="tasks per worker slot in the scaling test (default 20)")
    parser.add_argument("--repeats", type=int, default=3, help="alternating repeats of the overhead pair; the best of each is shown")
    parser.add_argument("--image-px", type=int, default=0, help="send label_masks tasks with an NxN image instead of text tasks")


def _spawn(module: str, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", module],
        env={**os.environ, "ASBUILT_LOG_LEVEL": "WARNING", **env},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()


class _Tasks:
    """Distinct tasks (so the broker's cache never answers), text or label_masks with an image."""

    def __init__(self, image_px: int) -> None:
        from asbuilt.core.messages.vlm import LabelMasksTask, ParseInstructionTask

        self._label, self._parse = LabelMasksTask, ParseInstructionTask
        self.image_px = image_px
        self._rng = np.random.default_rng(0)
        self._n = 0

    def next(self, tag: str):
        self._n += 1
        if self.image_px:
            img = self._rng.integers(0, 255, (self.image_px, self.image_px, 3), dtype=np.uint8)
            return self._label(image=img, mask_ids=[1], vocabulary=["door"], features={1: {"extent": [2.0, 0.9, 0.01]}})
        return self._parse(text=f"Open the valve {self._n} next to pump {tag}")


def _drive(bus, endpoint, tasks: list, callers: int, deadline_s: float) -> tuple[float, list[float], int]:
    """Send every task with `callers` threads; (wall seconds, latencies in s, errors)."""
    from asbuilt.core.errors import AsbuiltError
    from asbuilt.core.messages.vlm import VlmRequest

    lock = threading.Lock()
    it = iter(tasks)
    lat: list[float] = []
    errors = [0]

    def run() -> None:
        while True:
            with lock:
                task = next(it, None)
            if task is None:
                return
            t0 = time.perf_counter()
            try:
                bus.request(endpoint, VlmRequest(task=task, deadline_s=deadline_s), timeout_s=deadline_s + 2)
            except AsbuiltError:
                with lock:
                    errors[0] += 1
                continue
            with lock:
                lat.append(time.perf_counter() - t0)

    threads = [threading.Thread(target=run) for _ in range(callers)]
    start = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return time.perf_counter() - start, lat, errors[0]


def _wait_workers(bus, n: int, timeout_s: float = 60) -> None:
    from asbuilt.core import keys
    from asbuilt.core.errors import AsbuiltError
    from asbuilt.core.messages.jobs import Empty

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if len(bus.request(keys.VLM_BROKER_STATS, Empty(), timeout_s=2).workers) == n:
                return
        except AsbuiltError:
            pass
        time.sleep(0.1)
    raise SystemExit(f"bench vlm: the broker did not see {n} workers within {timeout_s} s")


def run(args: argparse.Namespace) -> int:
    """Run both measurements and print the table."""
    from asbuilt.core import keys
    from asbuilt.core.bus import Bus
    from asbuilt.core.testing import free_port, wait_port

    counts = [int(x) for x in args.workers.split(",") if x.strip()]
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    os.environ["ASBUILT_ZENOH_CONNECT"] = endpoint
    router = _spawn("asbuilt.core.router", {"ASBUILT_ZENOH_CONNECT": endpoint})
    procs: list[subprocess.Popen] = []
    tasks = _Tasks(args.image_px)
    rows: list[tuple[str, str, str, str, str]] = []
    try:
        wait_port(port)
        bus = Bus("bench_vlm")
        # Overhead: one instant worker; the broker may keep as many tasks in flight as there are callers.
        procs.append(_spawn("asbuilt.vlm_worker", {"ASBUILT_VLM_BACKEND": "sleep", "ASBUILT_VLM_SLEEP_S": "0", "ASBUILT_INSTANCE_ID": "bench-w0"}))
        procs.append(_spawn("asbuilt.vlm_broker", {"ASBUILT_VLM_BROKER_WORKER_CONCURRENCY": str(args.callers), "ASBUILT_VLM_BROKER_CACHE_SIZE": "0"}))
        _wait_workers(bus, 1)
        direct_ep = keys.VLM_WORKER_TASK.at(instance="bench-w0")
        _drive(bus, direct_ep, [tasks.next("warm") for _ in range(20)], args.callers, 30)
        _drive(bus, keys.VLM_SUBMIT, [tasks.next("warm") for _ in range(20)], args.callers, 30)
        best: dict[str, tuple[float, list[float], int]] = {}
        for _ in range(args.repeats):
            for name, ep in (("direct to worker", direct_ep), ("through broker", keys.VLM_SUBMIT)):
                wall, lat, err = _drive(bus, ep, [tasks.next(name) for _ in range(args.tasks)], args.callers, 30)
                if name not in best or len(lat) / wall > len(best[name][1]) / best[name][0]:
                    best[name] = (wall, lat, err)
        for name, (wall, lat, err) in best.items():
            ms = np.asarray(lat) * 1000
            rows.append((name, "1 x instant", f"{len(lat) / wall:.0f}", f"{np.percentile(ms, 50):.1f} / {np.percentile(ms, 99):.1f}",
                         f"best of {args.repeats}, {args.callers} callers, {err} errors"))
        _stop(procs)
        procs.clear()
        base = None
        for n in counts:
            procs.append(_spawn("asbuilt.vlm_broker", {"ASBUILT_VLM_BROKER_WORKER_CONCURRENCY": str(args.concurrency), "ASBUILT_VLM_BROKER_CACHE_SIZE": "0"}))
            for i in range(n):
                procs.append(_spawn("asbuilt.vlm_worker", {"ASBUILT_VLM_BACKEND": "sleep", "ASBUILT_VLM_SLEEP_S": str(args.delay_s), "ASBUILT_INSTANCE_ID": f"bench-s{n}-{i}"}))
            _wait_workers(bus, n)
            slots = n * args.concurrency
            _drive(bus, keys.VLM_SUBMIT, [tasks.next("warm") for _ in range(slots)], slots * 2, 30)
            wall, lat, err = _drive(bus, keys.VLM_SUBMIT, [tasks.next(f"s{n}") for _ in range(slots * args.rounds)], slots * 2, 60)
            tput = len(lat) / wall
            base = base if base is not None else tput / n
            ideal = slots / args.delay_s
            ms = np.asarray(lat) * 1000
            rows.append((f"scaling, {n} worker(s)", f"{n} x {args.delay_s * 1000:g} ms x{args.concurrency}", f"{tput:.2f}",
                         f"{np.percentile(ms, 50):.0f} / {np.percentile(ms, 99):.0f}",
                         f"{tput / (base * n):.2f}x linear, {tput / ideal:.2f}x ideal, {err} errors"))
            _stop(procs)
            procs.clear()
        bus.close()
    finally:
        _stop(procs)
        _stop([router])
    payload = f"label_masks {args.image_px}x{args.image_px} image" if args.image_px else "parse_instruction text"
    print(f"asbuilt bench vlm ({payload} tasks; {os.cpu_count()} CPUs)")
    head = ("measurement", "workers", "tasks/s", "p50 / p99 ms", "note")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(5)]
    for r in [head, tuple("-" * w for w in widths), *rows]:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)))
    direct, broker = float(rows[0][2]), float(rows[1][2])
    print(f"broker overhead: {broker / direct:.2f}x the direct throughput")
    return 0
