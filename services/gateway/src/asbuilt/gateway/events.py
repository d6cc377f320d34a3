"""GET /v1/jobs/{id}/events: Server-Sent Events from the SQLite event log, resumable with Last-Event-ID."""

from __future__ import annotations

import asyncio
import json

from fastapi import APIRouter, Depends, Header, Request
from sse_starlette.sse import EventSourceResponse

from .auth import project
from .db import TERMINAL
from .problems import Problem, not_found

router = APIRouter(tags=["jobs"])


def _sse(ev: dict) -> dict:
    data = {
        "job_id": ev["job_id"], "seq": ev["seq"], "kind": ev["kind"], "progress": ev["progress"],
        "status": ev["status"], "message": ev["message"], "data": ev["data"], "ts": ev["ts"],
    }
    return {"id": str(ev["seq"]), "event": ev["kind"], "data": json.dumps(data, default=str)}


@router.get(
    "/v1/jobs/{job_id}/events",
    summary="Progress, trace steps and status of a job as Server-Sent Events (event id = seq); ends after the final status",
    responses={200: {"content": {"text/event-stream": {}}}},
)
async def job_events(
    job_id: str,
    request: Request,
    proj: str = Depends(project),
    last_event_id: str | None = Header(None, max_length=32),
) -> EventSourceResponse:
    gw = request.app.state.gw
    if gw.db.job(job_id, proj) is None:
        raise not_found("job", job_id)
    after = -1
    if last_event_id:
        try:
            after = int(last_event_id)
        except ValueError:
            raise Problem(400, "bad-last-event-id", "Bad Last-Event-ID", "Last-Event-ID must be an event sequence number") from None

    async def stream():
        nonlocal after
        poll = gw.settings.sse_poll_s
        while True:
            events = gw.db.events(job_id, after)
            for ev in events:
                after = ev["seq"]
                yield _sse(ev)
                if ev["kind"] == "status" and ev["data"].get("final"):
                    return
            if not events:
                job = gw.db.job(job_id)
                if job is None:
                    return
                if job["status"] in TERMINAL and not gw.db.events(job_id, after, limit=1):
                    return
                if await request.is_disconnected():
                    return
                await asyncio.sleep(poll)

    return EventSourceResponse(stream(), ping=int(gw.settings.sse_ping_s), send_timeout=30)
