"""Routes of processes and jobs: list, execute (idempotent, bounded queue), status, dismiss, results."""

from __future__ import annotations

import hashlib
import json
import mimetypes
import re
import shutil
import time
import uuid
from pathlib import Path

from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse

from asbuilt.core.logging import get_logger, log_context

from .auth import project
from .db import ACTIVE
from .problems import Problem, not_found
from .processes import NOT_YET, RESULT_MEDIA, ExecuteRequest, describe_segment

log = get_logger(__name__)
router = APIRouter()

RESULT_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")


def iso(ts: float | None) -> str | None:
    """UNIX seconds -> ISO 8601 UTC with milliseconds (None stays None)."""
    if ts is None:
        return None
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(ts)) + f".{int((ts % 1) * 1000):03d}Z"


def status_body(job: dict) -> dict:
    """The OGC status document of a job."""
    base = f"/v1/jobs/{job['id']}"
    links = [
        {"href": base, "rel": "self", "type": "application/json", "title": "status"},
        {"href": base + "/events", "rel": "monitor", "type": "text/event-stream", "title": "progress events"},
    ]
    if job["status"] == "successful":
        links.append({"href": base + "/results", "rel": "http://www.opengis.net/def/rel/ogc/1.0/results",
                      "type": "application/json", "title": "results"})
    return {
        "jobID": job["id"],
        "processID": job["process"],
        "type": "process",
        "status": job["status"],
        "progress": int(round(float(job["progress"]))),
        "message": job["message"],
        "created": iso(job["created"]),
        "started": iso(job["started"]),
        "finished": iso(job["finished"]),
        "updated": iso(job["updated"]),
        "inputs": job["inputs"],
        "links": links,
    }


@router.get("/v1/processes", tags=["processes"], summary="Processes offered (segment; localise, query, fuse are not offered yet)")
async def list_processes() -> dict:
    seg = describe_segment()
    summary = {k: seg[k] for k in ("id", "title", "description", "version", "jobControlOptions", "outputTransmission")}
    summary["links"] = [{"href": "/v1/processes/segment", "rel": "self", "type": "application/json"}]
    return {"processes": [summary], "links": [{"href": "/v1/processes", "rel": "self", "type": "application/json"}]}


def _process(process: str) -> None:
    if process in NOT_YET:
        raise Problem(501, "not-implemented", "Process not available yet", f"{process} ({NOT_YET[process]}) is not offered yet")
    if process != "segment":
        raise Problem(404, "no-such-process", "No such process", f"no process named {process!r}; see /v1/processes")


@router.get("/v1/processes/{process}", tags=["processes"], summary="Description of one process")
async def get_process(process: str) -> dict:
    _process(process)
    return describe_segment()


@router.post(
    "/v1/processes/{process}/execution",
    tags=["processes"],
    status_code=201,
    summary="Start a job (OGC execute); only inputs.scan is required",
    responses={404: {"description": "unknown process or scan"}, 422: {"description": "invalid inputs"},
               429: {"description": "queue full"}},
)
async def execute(
    process: str,
    body: ExecuteRequest,
    request: Request,
    proj: str = Depends(project),
    idempotency_key: str | None = Header(None, max_length=200),
) -> JSONResponse:
    gw = request.app.state.gw
    _process(process)
    inputs = body.inputs.for_orchestrator()
    if gw.db.scan(body.inputs.scan, proj) is None:
        raise Problem(404, "not-found", "scan not found", f"no scan with id {body.inputs.scan!r}; upload it with POST /v1/scans")
    idem = None
    if idempotency_key:
        digest = hashlib.sha256(json.dumps({"process": process, "inputs": inputs}, sort_keys=True).encode()).hexdigest()
        idem = (idempotency_key, digest)
        prev = gw.db.idempotent_job(proj, idempotency_key)
        if prev is not None and prev[0] == digest:
            job = gw.db.job(prev[1], proj)
            return JSONResponse(status_body(job), status_code=201, headers={"Location": f"/v1/jobs/{job['id']}", "Idempotent-Replayed": "true"})
    queued = gw.db.count_active()
    if queued >= gw.settings.queue_limit:
        retry = str(gw.settings.retry_after_s)
        raise Problem(429, "queue-full", "Too many jobs", f"{queued} jobs are accepted or running (limit {gw.settings.queue_limit}); retry later",
                      headers={"Retry-After": retry})
    job_id = "job-" + uuid.uuid4().hex
    now = time.time()
    out_dir = gw.jobs_root / job_id
    row = {"id": job_id, "project": proj, "process": process, "scan_id": body.inputs.scan, "inputs": inputs,
           "status": "accepted", "progress": 0.0, "message": "accepted", "created": now, "updated": now,
           "out_dir": str(out_dir)}
    try:
        job, created = gw.db.add_job(row, idem)
    except KeyError:
        raise Problem(422, "idempotency-key-reused", "Idempotency-Key reused",
                      "this Idempotency-Key was used with a different request body") from None
    if created:
        out_dir.mkdir(parents=True, exist_ok=True)
        with log_context(job_id=job_id):
            log.info("job accepted", extra={"fields": {"process": process, "project": proj, "scan": body.inputs.scan}})
        gw.supervisor.wake()
    headers = {"Location": f"/v1/jobs/{job['id']}"}
    if not created:
        headers["Idempotent-Replayed"] = "true"
    return JSONResponse(status_body(job), status_code=201, headers=headers)


@router.get("/v1/jobs", tags=["jobs"], summary="The caller's jobs, newest first")
async def list_jobs(
    request: Request,
    proj: str = Depends(project),
    status: str | None = Query(None, pattern="^(accepted|running|successful|failed|dismissed)$"),
    limit: int = Query(100, ge=1, le=1000),
    offset: int = Query(0, ge=0, le=10**9),
) -> dict:
    jobs = request.app.state.gw.db.jobs(proj, status=status, limit=limit, offset=offset)
    return {"jobs": [status_body(j) for j in jobs], "links": [{"href": "/v1/jobs", "rel": "self", "type": "application/json"}]}


def _job(request: Request, job_id: str, proj: str) -> dict:
    job = request.app.state.gw.db.job(job_id, proj)
    if job is None:
        raise not_found("job", job_id)
    return job


@router.get("/v1/jobs/{job_id}", tags=["jobs"], summary="Status of one job")
async def get_job(job_id: str, request: Request, proj: str = Depends(project)) -> dict:
    return status_body(_job(request, job_id, proj))


@router.delete("/v1/jobs/{job_id}", tags=["jobs"], summary="Dismiss a job (cancels it when running; removes results when finished)")
async def dismiss_job(job_id: str, request: Request, proj: str = Depends(project)) -> dict:
    gw = request.app.state.gw
    job = _job(request, job_id, proj)
    with log_context(job_id=job_id):
        if job["status"] in ACTIVE:
            await run_in_threadpool(gw.supervisor.cancel, job)
            gw.db.finish_job(job_id, "dismissed", "dismissed by the user")
            log.info("job dismissed while active")
        elif job["status"] != "dismissed":
            gw.db.update_job(job_id, only_active=False, status="dismissed", message="dismissed by the user; results removed")
            await run_in_threadpool(shutil.rmtree, job["out_dir"], True)
            log.info("finished job dismissed, results removed")
    return status_body(_job(request, job_id, proj))


def _ready(job: dict) -> Path:
    if job["status"] != "successful":
        if job["status"] in ACTIVE:
            raise Problem(404, "result-not-ready", "Result not ready", f"job {job['id']} is {job['status']}; results come when it is successful",
                          jobStatus=job["status"])
        raise Problem(404, "no-results", "No results", f"job {job['id']} is {job['status']}: {job['message']}", jobStatus=job["status"])
    return Path(job["out_dir"])


def _files(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.is_file() and RESULT_NAME.match(p.name) and not p.name.startswith("."))


@router.get("/v1/jobs/{job_id}/results", tags=["results"], summary="Result files of a successful job, with links")
async def list_results(job_id: str, request: Request, proj: str = Depends(project)) -> dict:
    job = _job(request, job_id, proj)
    folder = _ready(job)
    results = []
    for p in _files(folder):
        media = RESULT_MEDIA.get(p.name) or mimetypes.guess_type(p.name)[0] or "application/octet-stream"
        results.append({"name": p.name, "href": f"/v1/jobs/{job_id}/results/{p.name}", "type": media, "bytes": p.stat().st_size})
    return {"results": results, "links": [{"href": f"/v1/jobs/{job_id}/results", "rel": "self", "type": "application/json"}]}


@router.get("/v1/jobs/{job_id}/results/{name}", tags=["results"], summary="Download one result file",
            responses={200: {"content": {"application/octet-stream": {}}}})
async def get_result(job_id: str, name: str, request: Request, proj: str = Depends(project)) -> FileResponse:
    job = _job(request, job_id, proj)
    folder = _ready(job)
    if not RESULT_NAME.match(name) or name.startswith("."):
        raise not_found("result", name)
    path = folder / name
    if not path.is_file():
        raise not_found("result", name)
    media = RESULT_MEDIA.get(name) or mimetypes.guess_type(name)[0] or "application/octet-stream"
    return FileResponse(path, media_type=media, filename=name)
