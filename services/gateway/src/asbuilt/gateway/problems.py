"""RFC 7807 problem documents: one exception type for HTTP errors and the handlers that render them."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from asbuilt.core.errors import AsbuiltError
from asbuilt.core.logging import get_logger

log = get_logger(__name__)

PROBLEM_JSON = "application/problem+json"
TYPE_BASE = "https://asbuilt.dev/problems/"


class Problem(Exception):
    """An HTTP error answered as a problem document; `kind` becomes the type URI's last segment."""

    def __init__(
        self,
        status: int,
        kind: str,
        title: str,
        detail: str = "",
        *,
        headers: dict[str, str] | None = None,
        **extra: Any,
    ) -> None:
        super().__init__(detail or title)
        self.status = status
        self.kind = kind
        self.title = title
        self.detail = detail
        self.headers = headers or {}
        self.extra = extra

    def body(self, instance: str = "") -> dict:
        """The problem document as a dict."""
        out = {"type": TYPE_BASE + self.kind, "title": self.title, "status": self.status, "detail": self.detail}
        if instance:
            out["instance"] = instance
        out.update(self.extra)
        return out


def problem_response(problem: Problem, instance: str = "") -> JSONResponse:
    """The JSON response for a problem."""
    return JSONResponse(problem.body(instance), status_code=problem.status, headers=problem.headers, media_type=PROBLEM_JSON)


def not_found(what: str, ident: str) -> Problem:
    """The 404 for something absent or owned by another project (the two look the same)."""
    return Problem(404, "not-found", f"{what} not found", f"no {what} with id {ident!r}")


def install(app: FastAPI) -> None:
    """Register handlers so every error leaves as a problem document."""

    @app.exception_handler(Problem)
    async def _problem(request: Request, exc: Problem) -> JSONResponse:
        return problem_response(exc, request.url.path)

    @app.exception_handler(AsbuiltError)
    async def _asbuilt(request: Request, exc: AsbuiltError) -> JSONResponse:
        status = exc.http_status if 400 <= exc.http_status < 600 else 500
        kind = exc.code.replace("_", "-")
        return problem_response(Problem(status, kind, type(exc).__name__, exc.message, **_plain(exc.detail)), request.url.path)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [
            {"loc": [str(p) for p in e.get("loc", ())], "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))}
            for e in exc.errors()
        ]
        first = errors[0] if errors else {"loc": [], "msg": "invalid request"}
        detail = f"{'.'.join(first['loc'])}: {first['msg']}" if first["loc"] else first["msg"]
        return problem_response(Problem(422, "invalid-request", "Invalid request", detail, errors=errors), request.url.path)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        kind = {404: "not-found", 405: "method-not-allowed", 401: "unauthorized"}.get(exc.status_code, "http-error")
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        return problem_response(
            Problem(exc.status_code, kind, detail or "HTTP error", detail, headers=dict(exc.headers or {})), request.url.path
        )

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return problem_response(Problem(500, "internal", "Internal error", type(exc).__name__), request.url.path)


def _plain(detail: dict) -> dict:
    return {k: v if isinstance(v, (str, int, float, bool, type(None), list, dict)) else str(v) for k, v in detail.items()
            if k not in ("type", "title", "status", "detail", "instance")}
