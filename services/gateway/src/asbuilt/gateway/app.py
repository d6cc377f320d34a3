"""The FastAPI application: thin routes over the gateway's runtime (see runtime.Gateway)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from fastapi import FastAPI
from fastapi.responses import JSONResponse

from . import metrics, problems

if TYPE_CHECKING:
    from .runtime import Gateway

DESCRIPTION = (
    "HTTP job API of asbuilt (OGC API - Processes style): upload scans, run the segment process, "
    "follow progress as Server-Sent Events, download results (labelled cloud, scene graph, IFC, BCF). "
    "Errors are RFC 7807 problem documents."
)


def create_app(gw: "Gateway") -> FastAPI:
    """Build the app around one runtime; every route reads state from `gw`."""
    app = FastAPI(title="asbuilt gateway", version="0.1.0", description=DESCRIPTION)
    app.state.gw = gw
    problems.install(app)
    metrics.install(app, gw.db.counts_by_status)

    @app.get("/livez", tags=["operations"], summary="The process answers")
    async def livez() -> dict:
        return {"live": True, "instance": gw.instance}

    @app.get(
        "/readyz",
        tags=["operations"],
        summary="Whether every service has a live instance (from liveliness tokens); always 200, the answer is in `ready`",
    )
    async def readyz() -> JSONResponse:
        # 200 either way: the gateway itself serves (jobs are durable and wait for the orchestrator), so a
        # probe must not take it out of rotation because another service is restarting.
        return JSONResponse(gw.live.snapshot())

    for module in gw.route_modules():
        app.include_router(module.router)
    return app
