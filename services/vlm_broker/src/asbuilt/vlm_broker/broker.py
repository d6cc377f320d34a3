"""The broker's logic (no bus here): bounded queue, least-loaded dispatch to live workers, requeue, deadlines, cache.

Concurrency: `submit` never blocks; it answers at once (cache hit, Busy, bad input) or enqueues the
task with a reply callback. One dispatcher thread pairs queued tasks with free worker slots
(least in flight first) and hands each attempt to a thread pool that sends it with `send`. A task's
reply callback is called exactly once: with its answer, or with the error that ended it.
"""

from __future__ import annotations

import itertools
import threading
import time
import uuid
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable

from asbuilt.core.errors import (
    AsbuiltError,
    BusError,
    Busy,
    ConfigError,
    DeadlineExceeded,
    InputError,
    ModelOutputError,
    NotImplementedCapability,
    RemoteError,
)
from asbuilt.core.logging import get_logger
from asbuilt.core.messages.vlm import VlmBrokerStats, VlmRequest, VlmResponse, validate_task

from .cache import LruCache, task_key
from .metrics import BrokerMetrics
from .settings import VlmBrokerSettings

log = get_logger(__name__)

Reply = Callable[[VlmResponse | AsbuiltError], None]
Send = Callable[[str, VlmRequest, float], VlmResponse]
"""send(worker instance, request, timeout_s) -> response; raises AsbuiltError (DeadlineExceeded on timeout)."""

FINAL_ERRORS = (InputError, ModelOutputError, ConfigError, NotImplementedCapability)
"""Errors a worker answers that another attempt would not change; every other error is retried."""
FINAL_CODES = {cls.code for cls in FINAL_ERRORS} | {"invalid_data"}


def _is_final(error: AsbuiltError) -> bool:
    return isinstance(error, FINAL_ERRORS) or error.code in FINAL_CODES
INFLIGHT_GRACE_S = 1.0
"""How long past its deadline an attempt may stay unanswered before the task is failed without it."""


@dataclass
class _Job:
    id: str
    task_id: str
    req: VlmRequest
    key: str
    reply: Reply
    received: float
    deadline: float
    attempts: int = 0
    worker: str | None = None
    token: int = 0
    done: bool = False
    last_error: str = ""


@dataclass
class _WorkerState:
    inflight: dict[str, int] = field(default_factory=dict)
    dispatched: int = 0


def _final_error(job: _Job, error: AsbuiltError | None) -> AsbuiltError:
    """The error a caller gets when a task ran out of attempts: the last error's kind, with the whole story."""
    msg = f"VLM task {job.task_id} ({job.req.task.kind}) failed after {job.attempts} attempts; last: {job.last_error}"
    detail = {"task_id": job.task_id, "attempts": job.attempts}
    if error is None:
        return BusError(msg, detail=detail)
    if isinstance(error, RemoteError):
        return RemoteError(error.code, msg, service=error.service, detail=detail)
    try:
        return type(error)(msg, detail=detail)
    except TypeError:
        return AsbuiltError(msg, detail=detail)


class Broker:
    """Queue and dispatcher; `worker_up` / `worker_down` track live workers, `send` reaches one of them."""

    def __init__(self, settings: VlmBrokerSettings, send: Send, *, instance: str = "vlm_broker") -> None:
        self.settings = settings
        self.instance = instance
        self._send = send
        self._cv = threading.Condition()
        self._queue: deque[_Job] = deque()
        self._workers: dict[str, _WorkerState] = {}
        self._inflight: dict[str, _Job] = {}
        self._cache: LruCache[VlmResponse] = LruCache(settings.cache_size)
        self._pool = ThreadPoolExecutor(max_workers=settings.dispatch_threads, thread_name_prefix="vlm-dispatch")
        self._closed = False
        self._rr = itertools.count()
        self.metrics = BrokerMetrics()
        self.counts = {"submitted": 0, "answered": 0, "failed": 0, "busy": 0, "requeued": 0, "cache_hits": 0}
        self._thread = threading.Thread(target=self._dispatch_loop, name="vlm-dispatcher", daemon=True)
        self._thread.start()

    # -- workers ---------------------------------------------------------------------------------

    def worker_up(self, instance: str) -> None:
        """A worker instance is alive (liveliness PUT)."""
        with self._cv:
            if instance not in self._workers:
                self._workers[instance] = _WorkerState()
                self.metrics.inflight.labels(worker=instance).set(0)
                log.info("worker up", extra={"fields": {"worker": instance}})
            self.metrics.workers.set(len(self._workers))
            self._cv.notify_all()

    def worker_down(self, instance: str) -> None:
        """A worker instance is gone (liveliness DELETE): its tasks in flight are requeued or failed."""
        finished: list[tuple[_Job, VlmResponse | AsbuiltError]] = []
        with self._cv:
            state = self._workers.pop(instance, None)
            if state is None:
                return
            try:
                self.metrics.inflight.remove(instance)
            except KeyError:
                pass
            self.metrics.workers.set(len(self._workers))
            log.warning("worker down", extra={"fields": {"worker": instance, "inflight": len(state.inflight)}})
            for job_id in list(state.inflight):
                job = self._inflight.pop(job_id, None)
                if job is None or job.done:
                    continue
                job.token += 1
                job.last_error = f"worker {instance} disappeared"
                err = self._requeue_locked(job, "worker_lost")
                if err is not None:
                    finished.append((job, err))
            self._cv.notify_all()
        for job, err in finished:
            self._finish(job, err)

    # -- submission ------------------------------------------------------------------------------

    def submit(self, req: VlmRequest, reply: Reply) -> None:
        """Enqueue one request; `reply` is called exactly once (possibly before this returns)."""
        now = time.monotonic()
        kind = req.task.kind
        task_id = req.task_id or uuid.uuid4().hex
        try:
            validate_task(req.task)
        except AsbuiltError as exc:
            self.metrics.tasks.labels(kind=kind, outcome="invalid").inc()
            with self._cv:
                self.counts["failed"] += 1
            reply(exc)
            return
        key = task_key(req.task)
        hit = self._cache.get(key)
        if hit is not None:
            self.metrics.tasks.labels(kind=kind, outcome="cached").inc()
            self.metrics.latency.labels(kind=kind).observe(time.monotonic() - now)
            with self._cv:
                self.counts["submitted"] += 1
                self.counts["cache_hits"] += 1
                self.counts["answered"] += 1
            reply(hit.model_copy(update={"task_id": task_id, "attempts": 0, "cached": True}))
            return
        job = _Job(uuid.uuid4().hex, task_id, req, key, reply, now, now + req.deadline_s)
        with self._cv:
            if self._closed:
                busy: AsbuiltError | None = Busy("vlm_broker is shutting down")
            elif self._waiting_locked() >= self.settings.queue_size:
                busy = Busy(
                    f"vlm_broker queue is full ({self.settings.queue_size} tasks waiting, "
                    f"{len(self._workers)} workers); try again later",
                    detail={"queue_size": self.settings.queue_size, "workers": len(self._workers)},
                )
                self.counts["busy"] += 1
            else:
                busy = None
                self.counts["submitted"] += 1
                self._queue.append(job)
                self.metrics.queue_length.set(len(self._queue))
                self._cv.notify_all()
        if busy is not None:
            self.metrics.tasks.labels(kind=kind, outcome="busy").inc()
            reply(busy)

    # -- dispatch --------------------------------------------------------------------------------

    def _waiting_locked(self) -> int:
        """Queued tasks that no free worker slot will take: those the dispatcher has not moved yet do not count."""
        limit = self.settings.worker_concurrency
        free = sum(max(0, limit - len(s.inflight)) for s in self._workers.values())
        return max(0, len(self._queue) - free)

    def _free_worker_locked(self) -> str | None:
        limit = self.settings.worker_concurrency
        free = [(len(s.inflight), s.dispatched, w) for w, s in self._workers.items() if len(s.inflight) < limit]
        return min(free)[2] if free else None

    def _expire_locked(self, now: float) -> list[tuple[_Job, AsbuiltError]]:
        out: list[tuple[_Job, AsbuiltError]] = []
        if self._queue and any(j.deadline <= now for j in self._queue):
            keep: deque[_Job] = deque()
            for j in self._queue:
                if j.deadline <= now:
                    out.append((j, self._deadline_error(j)))
                else:
                    keep.append(j)
            self._queue = keep
            self.metrics.queue_length.set(len(self._queue))
        for j in list(self._inflight.values()):
            if j.deadline + INFLIGHT_GRACE_S <= now and not j.done:
                j.token += 1
                self._inflight.pop(j.id, None)
                out.append((j, self._deadline_error(j)))
        return out

    def _deadline_error(self, job: _Job) -> AsbuiltError:
        why = f"; last attempt: {job.last_error}" if job.last_error else ("; no vlm_worker alive" if not self._workers else "")
        return DeadlineExceeded(
            f"VLM task {job.task_id} ({job.req.task.kind}) got no answer within its deadline of {job.req.deadline_s:g} s "
            f"after {job.attempts} attempt(s){why}",
            detail={"task_id": job.task_id, "attempts": job.attempts},
        )

    def _dispatch_loop(self) -> None:
        while True:
            expired: list[tuple[_Job, AsbuiltError]] = []
            start: list[tuple[_Job, str, int]] = []
            with self._cv:
                if self._closed:
                    return
                now = time.monotonic()
                expired = self._expire_locked(now)
                while self._queue:
                    w = self._free_worker_locked()
                    if w is None:
                        break
                    job = self._queue.popleft()
                    job.attempts += 1
                    job.token += 1
                    job.worker = w
                    state = self._workers[w]
                    state.inflight[job.id] = job.token
                    state.dispatched = next(self._rr)
                    self._inflight[job.id] = job
                    self.metrics.inflight.labels(worker=w).set(len(state.inflight))
                    start.append((job, w, job.token))
                self.metrics.queue_length.set(len(self._queue))
                if not start and not expired:
                    pending = [j.deadline for j in self._queue] + [j.deadline + INFLIGHT_GRACE_S for j in self._inflight.values()]
                    wait = min([0.25] + [max(0.001, d - now) for d in pending])
                    self._cv.wait(wait)
            for job, err in expired:
                self._finish(job, err)
            for job, w, token in start:
                try:
                    self._pool.submit(self._attempt, job, w, token)
                except RuntimeError:
                    self._finish(job, Busy("vlm_broker is shutting down"))

    def _attempt(self, job: _Job, worker: str, token: int) -> None:
        remaining = job.deadline - time.monotonic()
        timeout = max(0.001, min(self.settings.attempt_timeout_s, remaining))
        outcome: VlmResponse | AsbuiltError
        try:
            req = VlmRequest(task=job.req.task, deadline_s=timeout, task_id=job.task_id)
            outcome = self._send(worker, req, timeout)
        except AsbuiltError as exc:
            outcome = exc
        except Exception as exc:
            log.exception("sending task %s to %s failed", job.task_id, worker)
            outcome = AsbuiltError(f"{type(exc).__name__}: {exc}")
        finish: VlmResponse | AsbuiltError | None = None
        with self._cv:
            state = self._workers.get(worker)
            if state is not None and state.inflight.get(job.id) == token:
                del state.inflight[job.id]
                self.metrics.inflight.labels(worker=worker).set(len(state.inflight))
            if job.done or job.token != token:
                self._cv.notify_all()
                return
            self._inflight.pop(job.id, None)
            if isinstance(outcome, VlmResponse):
                finish = outcome.model_copy(update={"task_id": job.task_id, "worker": outcome.worker or worker, "attempts": job.attempts, "cached": False})
            elif _is_final(outcome):
                finish = outcome
            else:
                job.last_error = f"{worker}: {outcome.code}: {outcome.message}"
                reason = "timeout" if isinstance(outcome, DeadlineExceeded) else "error"
                finish = self._requeue_locked(job, reason, outcome)
            self._cv.notify_all()
        if finish is not None:
            if isinstance(finish, VlmResponse):
                self._cache.put(job.key, finish)
            self._finish(job, finish)

    def _requeue_locked(self, job: _Job, reason: str, error: AsbuiltError | None = None) -> AsbuiltError | None:
        """Put a job back at the head of the queue; the error that ends it instead when out of attempts or time."""
        job.worker = None
        now = time.monotonic()
        if job.deadline <= now:
            return self._deadline_error(job)
        if job.attempts >= self.settings.max_attempts:
            return _final_error(job, error)
        self._queue.appendleft(job)
        self.counts["requeued"] += 1
        self.metrics.requeues.labels(reason=reason).inc()
        self.metrics.queue_length.set(len(self._queue))
        log.info("requeued", extra={"fields": {"task_id": job.task_id, "reason": reason, "attempts": job.attempts}})
        return None

    def _finish(self, job: _Job, outcome: VlmResponse | AsbuiltError) -> None:
        with self._cv:
            if job.done:
                return
            job.done = True
            self._inflight.pop(job.id, None)
            ok = isinstance(outcome, VlmResponse)
            self.counts["answered" if ok else "failed"] += 1
        kind = job.req.task.kind
        self.metrics.tasks.labels(kind=kind, outcome="answered" if ok else type(outcome).__name__).inc()
        if ok:
            self.metrics.latency.labels(kind=kind).observe(time.monotonic() - job.received)
        try:
            job.reply(outcome)
        except Exception:
            log.exception("reply for task %s failed", job.task_id)

    # -- state -----------------------------------------------------------------------------------

    def stats(self) -> VlmBrokerStats:
        """The queue, the live workers with their tasks in flight, and the counters."""
        with self._cv:
            return VlmBrokerStats(
                instance=self.instance,
                queue_length=len(self._queue),
                queue_capacity=self.settings.queue_size,
                workers={w: len(s.inflight) for w, s in sorted(self._workers.items())},
                **self.counts,
            )

    def close(self) -> None:
        """Stop dispatching; queued tasks get Busy, attempts in flight are abandoned."""
        with self._cv:
            if self._closed:
                return
            self._closed = True
            left = list(self._queue) + list(self._inflight.values())
            self._queue.clear()
            self._cv.notify_all()
        for job in left:
            self._finish(job, Busy("vlm_broker is shutting down"))
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._thread.join(timeout=2.0)
        self.metrics.close()
