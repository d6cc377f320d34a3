"""Keeps job rows true to the orchestrator: submits, ingests events, reconciles, re-submits, finalises exports.

Rules: a job the orchestrator does not hold for `unknown_grace_s` is submitted again (JOB_SUBMIT is idempotent
per job_id and resumes from the orchestrator's checkpoint); after `max_submit_attempts` submissions it is
marked failed with the reason. A job the orchestrator reports successful gets model.ifc and review.bcf
written before it becomes successful here.
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from asbuilt.core import keys
from asbuilt.core.errors import AsbuiltError, DataError
from asbuilt.core.logging import get_logger, log_context
from asbuilt.core.messages import JobEvent, SceneRef
from asbuilt.core.messages.jobs import Empty, JobControl, JobEventList, JobEventsQuery, JobState, JobSubmit

from .db import Database
from .export.results import export_job
from .settings import GatewaySettings

log = get_logger(__name__)

REFUSALS = ("invalid_input", "invalid_data", "not_implemented", "not_found", "config", "backend_unavailable")
"""Error codes of a JOB_SUBMIT answer that submitting again cannot fix: the job fails at once with the reason."""


class Supervisor:
    """Background job supervision over a Bus (`bus` may be None: then jobs wait and eventually fail)."""

    def __init__(self, settings: GatewaySettings, db: Database, bus: Any) -> None:
        self.settings = settings
        self.db = db
        self.bus = bus
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="gateway-supervisor", daemon=True)
        self._finisher = ThreadPoolExecutor(max_workers=2, thread_name_prefix="gateway-finish")
        self._finishing: set[str] = set()
        self._backfilled: dict[str, int] = {}
        self._lock = threading.Lock()
        self.last_error = ""

    def start(self) -> None:
        """Subscribe to all job events and start the reconcile loop (first pass at once)."""
        if self.bus is not None:
            self.bus.subscribe(keys.ALL_JOB_EVENTS, self.on_event)
        self._thread.start()

    def close(self) -> None:
        """Stop the loop."""
        self._stop.set()
        self._wake.set()
        self._thread.join(5)
        self._finisher.shutdown(wait=False, cancel_futures=True)

    def wake(self) -> None:
        """Run a reconcile pass soon (after a new submission)."""
        self._wake.set()

    # events from the orchestrator

    def on_event(self, ev: JobEvent) -> bool:
        """Persist one event (dedup on job_id, seq) and apply it to the job row; True when it was new."""
        with log_context(job_id=ev.job_id):
            if not self.db.add_event(ev.model_dump()):
                return False
            if ev.kind == "progress":
                self._running(ev.job_id, ev.progress, ev.message)
            elif ev.kind == "status":
                self._apply_status(ev.job_id, ev.status, ev.progress, ev.message)
            return True

    def _running(self, job_id: str, progress: float | None, message: str) -> None:
        job = self.db.job(job_id)
        if job is None or job["status"] not in ("accepted", "running") or job["finishing"]:
            return
        fields: dict[str, Any] = {"status": "running", "unknown_since": None}
        if job["started"] is None:
            fields["started"] = time.time()
        if progress is not None:
            fields["progress"] = max(float(job["progress"]), min(max(float(progress), 0.0), 99.0))
        if message:
            fields["message"] = message
        self.db.update_job(job_id, **fields)

    def _apply_status(self, job_id: str, status: str, progress: float | None, message: str) -> None:
        if status == "running":
            self._running(job_id, progress, message)
        elif status == "successful":
            self._finish_later(job_id)
        elif status in ("failed", "dismissed"):
            if self.db.finish_job(job_id, status, message or f"the orchestrator reports the job {status}"):
                log.info("job %s", status, extra={"fields": {"reason": message}})

    def apply_state(self, job: dict, state: JobState) -> None:
        """Apply the orchestrator's JobState to a job row, after back-filling the events it published that are
        not stored here (sent while this gateway was down)."""
        self.db.update_job(job["id"], unknown_since=None)
        self.backfill(job["id"], state.last_seq)
        self._apply_status(job["id"], state.status, state.progress, state.message)

    def backfill(self, job_id: str, last_seq: int) -> int:
        """Ask the orchestrator for the events of a job from the first one up to last_seq not stored here, and
        ingest them in order (`on_event`); returns how many were new. A job is asked once per last_seq (a seq the
        orchestrator never logged, cut off by its crash, is not asked for again). Best effort: a failed request is
        retried next pass."""
        if self.bus is None or last_seq <= self._backfilled.get(job_id, 0):
            return 0
        first = self.db.first_missing_seq(job_id, last_seq)
        if first is None:
            return 0
        new, after = 0, first - 1
        while after < last_seq:
            try:
                replies = self.bus.request_all(keys.JOB_EVENT_LOG, JobEventsQuery(job_id=job_id, after=after),
                                               timeout_s=self.settings.submit_timeout_s)
            except AsbuiltError as exc:
                log.warning("event back-fill failed: %s", exc.message)
                return new
            logs = [r for r in replies if isinstance(r, JobEventList) and r.events]
            if not logs:
                break
            events = max(logs, key=lambda r: r.events[-1].seq).events
            new += sum(self.on_event(ev) for ev in events)
            after = events[-1].seq
        self._backfilled[job_id] = last_seq
        if new:
            log.info("back-filled %d events", new)
        return new

    # finishing: exports, then successful

    def _finish_later(self, job_id: str) -> None:
        with self._lock:
            if job_id in self._finishing:
                return
            self._finishing.add(job_id)
        self.db.update_job(job_id, finishing=1, status="running")
        self._finisher.submit(self._finish, job_id)

    def _finish(self, job_id: str) -> None:
        with log_context(job_id=job_id):
            try:
                job = self.db.job(job_id)
                if job is None or job["status"] not in ("accepted", "running"):
                    return
                try:
                    counts = export_job(Path(job["out_dir"]), job_id)
                except DataError as exc:
                    self.db.finish_job(job_id, "failed", f"results incomplete: {exc.message}")
                    log.error("job failed at export: %s", exc.message)
                    return
                except Exception as exc:
                    self.db.finish_job(job_id, "failed", f"IFC/BCF export failed: {type(exc).__name__}: {exc}")
                    log.exception("export failed")
                    return
                msg = f"done: {counts['elements']} elements in model.ifc, {counts['topics']} review topics in review.bcf"
                self.db.finish_job(job_id, "successful", msg, progress=100.0)
                log.info("job successful", extra={"fields": counts})
            finally:
                with self._lock:
                    self._finishing.discard(job_id)

    # submission and reconciliation

    def _submit_msg(self, job: dict) -> JobSubmit:
        scan = self.db.scan(job["scan_id"], job["project"])
        if scan is None:
            raise DataError(job["scan_id"], "the job's scan is gone")
        parts = scan["parts"]
        scene = SceneRef(scan_id=scan["id"], splat_path=parts["splat"]["path"], cloud_path=parts["cloud"]["path"])
        inputs = dict(job["inputs"])
        if "anchors" in parts:
            inputs["anchors_path"] = parts["anchors"]["path"]
        return JobSubmit(job_id=job["id"], process=job["process"], inputs=inputs, scene=scene, out_dir=job["out_dir"])

    def submit(self, job: dict) -> None:
        """Submit (or re-submit) one job; counts the attempt and fails the job after the last one."""
        attempts = int(job["submit_attempts"]) + 1
        now = time.time()
        try:
            msg = self._submit_msg(job)
        except DataError as exc:
            self.db.finish_job(job["id"], "failed", exc.message)
            return
        try:
            if self.bus is None:
                raise AsbuiltError("the gateway runs without a bus")
            state = self.bus.request(keys.JOB_SUBMIT, msg, timeout_s=self.settings.submit_timeout_s)
        except AsbuiltError as exc:
            self.last_error = exc.message
            self.db.update_job(job["id"], submit_attempts=attempts, submitted=now, unknown_since=now)
            if exc.code in REFUSALS:
                self.db.finish_job(job["id"], "failed", f"the orchestrator refused the job: {exc.message}")
                log.error("job refused by the orchestrator: %s", exc.message)
            elif attempts >= self.settings.max_submit_attempts:
                reason = f"the orchestrator did not take the job after {attempts} submissions: {exc.message}"
                self.db.finish_job(job["id"], "failed", reason)
                log.error("job failed: %s", reason)
            else:
                log.warning("submission %d failed: %s", attempts, exc.message)
            return
        self.db.update_job(job["id"], submit_attempts=attempts, submitted=now, unknown_since=None)
        log.info("job submitted", extra={"fields": {"attempt": attempts, "orchestrator_status": state.status}})
        self.apply_state(job, state)

    def held_jobs(self) -> dict[str, JobState] | None:
        """Jobs every orchestrator instance holds, by id; None when no orchestrator answers."""
        if self.bus is None:
            return None
        try:
            replies = self.bus.request_all(keys.JOB_LIST, Empty(), timeout_s=self.settings.submit_timeout_s)
        except AsbuiltError as exc:
            self.last_error = exc.message
            return None
        lists = [r for r in replies if not isinstance(r, AsbuiltError)]
        if not lists:
            return None
        return {state.job_id: state for jl in lists for state in jl.jobs}

    def reconcile(self) -> None:
        """One pass over every accepted/running job."""
        active = self.db.active_jobs()
        if not active:
            return
        held = self.held_jobs() or {}
        now = time.time()
        for job in active:
            with log_context(job_id=job["id"]):
                if job["finishing"]:
                    self._finish_later(job["id"])
                    continue
                state = held.get(job["id"])
                if state is not None:
                    self.apply_state(job, state)
                    continue
                if job["submitted"] is None:
                    self.submit(job)
                    continue
                since = job["unknown_since"]
                if since is None:
                    self.db.update_job(job["id"], unknown_since=now)
                elif now - since >= self.settings.unknown_grace_s:
                    self.submit(job)

    def cancel(self, job: dict) -> None:
        """Ask every orchestrator instance to cancel a job (the one holding it does); best effort, the job is
        dismissed here either way."""
        if self.bus is None:
            return
        try:
            replies = self.bus.request_all(keys.JOB_CONTROL, JobControl(job_id=job["id"], action="cancel"),
                                           timeout_s=self.settings.submit_timeout_s)
        except AsbuiltError as exc:
            log.warning("cancel not delivered to the orchestrator: %s", exc.message)
            return
        if not any(isinstance(r, JobState) for r in replies):
            log.warning("no orchestrator instance confirmed the cancel")

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.reconcile()
            except Exception:
                log.exception("reconcile pass failed")
            self._wake.wait(self.settings.reconcile_interval_s)
            self._wake.clear()
