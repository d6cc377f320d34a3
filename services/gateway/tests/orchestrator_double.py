"""Test double of the orchestrator (not the real one): serves JOB_SUBMIT / JOB_CONTROL / JOB_LIST / JOB_EVENT_LOG
over zenoh, publishes (and logs) job events and writes small result files, checkpointing each step so a restarted double resumes.

Run: python orchestrator_double.py --state DIR [--steps N] [--step-s S] [--flagged K]
A job with inputs seed == 13 ends failed, seed == 99 is refused (InputError); JOB_SUBMIT is idempotent per job_id.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import struct
import sys
import threading
import time
import zlib
from pathlib import Path

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.errors import InputError, NotFound
from asbuilt.core.messages import JobEvent
from asbuilt.core.messages.jobs import Empty, JobControl, JobEventList, JobEventsQuery, JobList, JobState, JobSubmit


def _png(width: int, height: int, rgb: tuple[int, int, int]) -> bytes:
    raw = b"".join(b"\x00" + bytes(rgb) * width for _ in range(height))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)) + \
        chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


def _write(path: Path, data: bytes) -> None:
    tmp = path.with_name("." + path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_results(out: Path, vocabulary: list[str], flagged: int) -> None:
    """Small, self-consistent result files of a segment job."""
    out.mkdir(parents=True, exist_ok=True)
    labels = list(vocabulary)
    views = [{"id": v, "camera": {"width": 640, "height": 480, "K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]],
                                  "world_to_camera": [[1, 0, 0, -v], [0, 0, -1, 1.5], [0, 1, 0, 4], [0, 0, 0, 1]]}}
             for v in range(3)]
    instances = []
    for i, _ in enumerate(labels):
        status = "flagged" if i < flagged else "verified"
        inst = {"id": i, "label": i, "confidence": 0.5 if status == "flagged" else 0.95, "status": status,
                "points": 10 + i, "aabb": {"min": [i, 0.0, 0.0], "max": [i + 0.5, 0.4, 2.0]}, "views": [0, 1 + i % 2]}
        if status == "flagged":
            inst["hypothesis"] = f"missing terminal device at the end of {labels[i]} {i}"
            (out / "snapshots").mkdir(exist_ok=True)
            _write(out / "snapshots" / f"{i}.png", _png(4, 3, (200, 30, 30)))
        instances.append(inst)
    _write(out / "segments.json", json.dumps({"labels": labels, "instances": instances}).encode())
    _write(out / "trace.json", json.dumps({"views": views, "decisions": [{"kind": "stop", "reason": "double"}]}).encode())
    _write(out / "scene_graph.json", json.dumps({"nodes": [], "edges": []}).encode())
    _write(out / "alignment.json", json.dumps({"scale": 1.0, "rmse": 0.0}).encode())
    _write(out / "report.html", b"<html><body>test double report</body></html>")
    header = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n" \
             b"property int instance\nproperty int label\nend_header\n0 0 0 0 0\n"
    _write(out / "labelled.ply", header)


class Double:
    """Jobs held in memory plus one checkpoint file per job."""

    def __init__(self, bus: Bus, state: Path, steps: int, step_s: float, flagged: int) -> None:
        self.bus, self.state, self.steps, self.step_s, self.flagged = bus, state, steps, step_s, flagged
        self.lock = threading.Lock()
        self.jobs: dict[str, dict] = {}
        self.cancel: set[str] = set()

    def _ckpt(self, job: dict) -> None:
        _write(self.state / f"{job['job_id']}.json", json.dumps(job).encode())

    def _event(self, job: dict, kind: str, **fields) -> None:
        job["seq"] += 1
        ev = JobEvent(job_id=job["job_id"], seq=job["seq"], kind=kind, ts=time.time(), **fields)
        job.setdefault("events", []).append(ev.model_dump())
        self.bus.publish(keys.JOB_EVENTS.at(job_id=job["job_id"]), ev)

    def _state(self, job: dict) -> JobState:
        return JobState(job_id=job["job_id"], status=job["status"], progress=job["progress"], message=job["message"],
                        last_seq=job["seq"])

    def _run(self, job: dict) -> None:
        sub = job["submit"]
        while job["step"] < self.steps:
            time.sleep(self.step_s)
            if job["job_id"] in self.cancel:
                job.update(status="dismissed", message="cancelled")
                self._event(job, "status", status="dismissed", message="cancelled")
                self._ckpt(job)
                return
            job["step"] += 1
            job["progress"] = 100.0 * job["step"] / (self.steps + 1)
            job["message"] = f"view {job['step']} of {self.steps}"
            self._event(job, "trace", message=f"rendered view {job['step']}", data={"step": "view", "view": job["step"]})
            self._event(job, "progress", progress=job["progress"], message=job["message"])
            self._ckpt(job)
        if sub["inputs"].get("seed") == 13:
            job.update(status="failed", message="test double was told to fail")
            self._event(job, "status", status="failed", message=job["message"])
        else:
            write_results(Path(sub["out_dir"]), sub["inputs"].get("vocabulary", ["wall"]), self.flagged)
            job.update(status="successful", message="done", progress=100.0)
            self._event(job, "status", status="successful", message="done", progress=100.0)
        self._ckpt(job)

    def submit(self, req: JobSubmit) -> JobState:
        if req.inputs.get("seed") == 99:
            raise InputError("test double refuses seed 99")
        with self.lock:
            job = self.jobs.get(req.job_id)
            if job is None:
                path = self.state / f"{req.job_id}.json"
                job = json.loads(path.read_text()) if path.is_file() else {
                    "job_id": req.job_id, "submit": req.model_dump(), "step": 0, "seq": 0,
                    "status": "running", "progress": 0.0, "message": "started"}
                self.jobs[req.job_id] = job
                job["submits"] = job.get("submits", 0) + 1
                self._ckpt(job)
                if job["status"] == "running":
                    threading.Thread(target=self._run, args=(job,), daemon=True).start()
            return self._state(job)

    def control(self, req: JobControl) -> JobState:
        with self.lock:
            job = self.jobs.get(req.job_id)
            if job is None:
                raise NotFound(f"no job {req.job_id}")
            if req.action == "cancel":
                self.cancel.add(req.job_id)
            return self._state(job)

    def events(self, req: JobEventsQuery) -> JobEventList:
        with self.lock:
            job = self.jobs.get(req.job_id)
            if job is None:
                raise NotFound(f"no job {req.job_id}")
            logged = [JobEvent(**e) for e in job.get("events", []) if e["seq"] > req.after]
            return JobEventList(events=logged[: req.limit])

    def list(self, _req: Empty) -> JobList:
        with self.lock:
            return JobList(jobs=[self._state(j) for j in self.jobs.values()])


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--state", required=True)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--step-s", type=float, default=0.2)
    ap.add_argument("--flagged", type=int, default=1)
    args = ap.parse_args()
    state = Path(args.state)
    state.mkdir(parents=True, exist_ok=True)
    bus = Bus("orchestrator", instance=f"orchestrator-double-{os.getpid()}")
    double = Double(bus, state, args.steps, args.step_s, args.flagged)
    bus.serve(keys.JOB_SUBMIT, double.submit)
    bus.serve(keys.JOB_CONTROL, double.control)
    bus.serve(keys.JOB_LIST, double.list, inline=True)
    bus.serve(keys.JOB_EVENT_LOG, double.events)
    bus.declare_liveliness()
    sys.stderr.write("orchestrator double ready\n")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    stop.wait()
    bus.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
