"""Job manager: accepts, runs, cancels, lists and resumes jobs; publishes their events. No zenoh here."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

from asbuilt.core.errors import DataError, InputError, NotFound, NotImplementedCapability
from asbuilt.core.logging import get_logger
from asbuilt.core.messages import JobEvent
from asbuilt.core.messages.jobs import JobControl, JobEventList, JobEventsQuery, JobList, JobState, JobSubmit

from .loop import SegmentJob
from .ports import Ports
from .settings import LoopSettings
from .state import Checkpoint, find_checkpoints

log = get_logger(__name__)

PROCESSES = ("segment",)
FINAL = ("successful", "failed", "dismissed")


def job_state(doc: dict) -> JobState:
    """The JobState message of a job document."""
    return JobState(job_id=doc["job_id"], status=doc["status"], progress=float(doc["progress"]),
                    message=str(doc.get("message", "")), results=list(doc.get("results", [])),
                    last_seq=int(doc.get("seq", 0)))


class JobManager:
    """Holds every job this orchestrator knows; runs at most `max_concurrent` at once on worker threads.

    `publish(event)` sends one JobEvent; `ports` reaches the other services."""

    def __init__(self, ports: Ports, publish: Callable[[JobEvent], None], *, jobs_dir: str | Path,
                 loop_defaults: LoopSettings, max_concurrent: int = 1, scan_dirs: list[str | Path] | None = None) -> None:
        self.ports = ports
        self.publish = publish
        self.jobs_dir = Path(jobs_dir)
        self.scan_dirs = [Path(d) for d in (scan_dirs or [jobs_dir])]
        self.loop_defaults = loop_defaults
        self._docs: dict[str, dict] = {}
        self._cancel: dict[str, threading.Event] = {}
        self._running: set[str] = set()
        self._shutdown = threading.Event()
        self._lock = threading.RLock()
        self._pool = ThreadPoolExecutor(max_workers=max_concurrent, thread_name_prefix="job")

    # ---- bus handlers ---------------------------------------------------------------------------------
    def submit(self, req: JobSubmit) -> JobState:
        """Start a job, or return / resume the known job with this id (idempotent per job_id)."""
        if req.process not in PROCESSES:
            raise NotImplementedCapability(f"process {req.process!r} is not available; processes: {', '.join(PROCESSES)}")
        if not req.job_id:
            raise InputError("job_id must not be empty")
        with self._lock:
            doc = self._docs.get(req.job_id)
            if doc is not None:
                if doc["status"] not in FINAL and req.job_id not in self._running:
                    self._start(doc)
                return job_state(doc)
            out_dir = Path(req.out_dir) if req.out_dir else self.jobs_dir / req.job_id
            ck = Checkpoint(out_dir)
            if ck.exists():
                doc, _ = ck.load()
                if doc.get("job_id") != req.job_id:
                    raise InputError(f"out_dir {out_dir} holds the checkpoint of another job ({doc.get('job_id')})")
                self._docs[req.job_id] = doc
                if doc["status"] not in FINAL:
                    self._start(doc)
                return job_state(doc)
            for p, name in ((req.scene.splat_path, "splat"), (req.scene.cloud_path, "cloud")):
                if not p or not Path(p).is_file():
                    raise DataError(p or "(none)", f"the {name} file of scan {req.scene.scan_id} is missing")
            doc = SegmentJob.new_doc(req.job_id, req.process, dict(req.inputs), req.scene, str(out_dir), self.loop_defaults)
            Checkpoint(out_dir).save(doc, {})
            self._docs[req.job_id] = doc
            self._start(doc)
            return job_state(doc)

    def control(self, req: JobControl) -> JobState:
        """Cancel a job or report its state."""
        with self._lock:
            doc = self._docs.get(req.job_id)
            if doc is None:
                raise NotFound(f"no job {req.job_id!r} on this orchestrator")
            if req.action == "cancel" and doc["status"] not in FINAL:
                self._cancel.setdefault(req.job_id, threading.Event()).set()
                if req.job_id not in self._running:
                    doc["status"] = "dismissed"
                    doc["message"] = "cancelled before it started"
                    doc["finished"] = time.time()
                    Checkpoint(doc["out_dir"]).save(doc, Checkpoint(doc["out_dir"]).load()[1])
            return job_state(doc)

    def events(self, req: JobEventsQuery) -> JobEventList:
        """The events of a job logged after req.after (NotFound for a job this orchestrator does not hold)."""
        with self._lock:
            doc = self._docs.get(req.job_id)
        if doc is None:
            raise NotFound(f"no job {req.job_id!r} on this orchestrator")
        logged = Checkpoint(doc["out_dir"]).events(req.after, req.limit)
        return JobEventList(events=[JobEvent(**ev) for ev in logged])

    def list_jobs(self, _req: object = None) -> JobList:
        with self._lock:
            return JobList(jobs=[job_state(d) for d in self._docs.values()])

    # ---- running --------------------------------------------------------------------------------------
    def resume_all(self) -> list[str]:
        """Load every checkpoint under the scan dirs; restart the unfinished ones. Returns their ids."""
        resumed = []
        paths = sorted({p.resolve() for d in self.scan_dirs for p in find_checkpoints(d)})
        for path in paths:
            try:
                doc, _ = Checkpoint(path.parent.parent).load()
            except DataError as exc:
                log.warning("skipping checkpoint: %s", exc.message)
                continue
            with self._lock:
                if doc["job_id"] in self._docs:
                    continue
                self._docs[doc["job_id"]] = doc
                if doc["status"] not in FINAL:
                    self._start(doc)
                    resumed.append(doc["job_id"])
        if resumed:
            log.info("resuming %d unfinished jobs: %s", len(resumed), ", ".join(resumed))
        return resumed

    def _start(self, doc: dict) -> None:
        jid = doc["job_id"]
        self._running.add(jid)
        cancel = self._cancel.setdefault(jid, threading.Event())
        self._pool.submit(self._run, jid, cancel)

    def _run(self, jid: str, cancel: threading.Event) -> None:
        try:
            doc = self._docs[jid]
            ck = Checkpoint(doc["out_dir"])
            if ck.exists():
                doc, arrays = ck.load()
            else:
                arrays = {}
            job = SegmentJob(doc, arrays, self.ports, emit=self._emit, cancel=cancel, shutdown=self._shutdown)
            with self._lock:
                self._docs[jid] = job.doc
            job.run()
        except Exception:
            log.exception("job %s could not run", jid)
        finally:
            with self._lock:
                self._running.discard(jid)

    def _emit(self, ev: dict) -> None:
        try:
            self.publish(JobEvent(**ev))
        except Exception:
            log.exception("could not publish an event of job %s", ev.get("job_id"))

    def wait(self, job_id: str, timeout_s: float = 60.0) -> dict:
        """Block until the job reaches a final status (for tools and tests running in-process)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                doc = self._docs.get(job_id)
                if doc is not None and doc["status"] in FINAL and job_id not in self._running:
                    return doc
            time.sleep(0.05)
        raise TimeoutError(f"job {job_id} not finished after {timeout_s} s")

    def close(self) -> None:
        """Pause running jobs after their current step (they resume on the next start) and stop."""
        self._shutdown.set()
        self._pool.shutdown(wait=True, cancel_futures=True)
