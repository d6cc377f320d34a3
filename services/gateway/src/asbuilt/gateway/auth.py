"""Bearer-token auth: each token maps to one project; with no tokens every caller is the 'default' project."""

from __future__ import annotations

import hmac

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from .problems import Problem

DEFAULT_PROJECT = "default"

bearer = HTTPBearer(auto_error=False, description="ASBUILT_TOKENS bearer token; not needed when the gateway runs without tokens")


def _unauthorized(detail: str) -> Problem:
    return Problem(401, "unauthorized", "Unauthorized", detail, headers={"WWW-Authenticate": 'Bearer realm="asbuilt"'})


def resolve_project(tokens: dict[str, str], authorization: str | None) -> str:
    """The project of the caller; raises a 401 Problem for a missing or unknown token when tokens are set."""
    if not tokens:
        return DEFAULT_PROJECT
    if not authorization:
        raise _unauthorized("this gateway needs 'Authorization: Bearer <token>'")
    scheme, _, token = authorization.partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise _unauthorized("the Authorization header must be 'Bearer <token>'")
    token = token.strip()
    for known, project in tokens.items():
        if hmac.compare_digest(known.encode(), token.encode()):
            return project
    raise _unauthorized("unknown token")


async def project(request: Request, _credentials: HTTPAuthorizationCredentials | None = Depends(bearer)) -> str:
    """FastAPI dependency: the caller's project."""
    return resolve_project(request.app.state.gw.tokens, request.headers.get("authorization"))
