"""Dependencies shared by the routers: the hub, and bearer-token checks."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from schemas import ErrorReply
from service.core import CellHub, Unauthorized

__all__ = ["ERRORS", "Hub", "ReadAccess", "WriteAccess", "check_token", "errors"]

_bearer = HTTPBearer(auto_error=False, description="The service's API token (required to change memory).")

#: ErrorReply responses, by status, for the OpenAPI document.
ERRORS: dict[int | str, dict[str, object]] = {
    401: {"model": ErrorReply, "description": "Missing or wrong bearer token"},
    404: {"model": ErrorReply, "description": "Unknown cell or category"},
    409: {"model": ErrorReply, "description": "The cell exists already"},
    413: {"model": ErrorReply, "description": "Body or image over the limit"},
    422: {"model": ErrorReply, "description": "Bad input (the message names the problem)"},
    503: {"model": ErrorReply, "description": "Starting or stopping, or the store refused a write (disk full)"},
}


def errors(*codes: int) -> dict[int | str, dict[str, object]]:
    """The ErrorReply responses for ``codes`` (plus 422 and 503, which any route may give)."""
    return {c: ERRORS[c] for c in sorted({*codes, 422, 503})}


def get_hub(request: Request) -> CellHub:
    hub: CellHub = request.app.state.hub
    return hub


Hub = Annotated[CellHub, Depends(get_hub)]


def check_token(request: Request, credentials: HTTPAuthorizationCredentials | None) -> None:
    """Raise Unauthorized unless no token is configured or the request carries it."""
    token: str | None = request.app.state.token
    if token is None:
        return
    given = credentials.credentials if credentials is not None else ""
    if not given or not hmac.compare_digest(given.encode(), token.encode()):
        raise Unauthorized("this request changes memory and needs 'Authorization: Bearer <token>'"
                           if not given else "the bearer token is wrong")


def _write(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
) -> HTTPAuthorizationCredentials | None:
    check_token(request, credentials)
    return credentials


def _read(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
) -> HTTPAuthorizationCredentials | None:
    if request.app.state.protect_reads:
        check_token(request, credentials)
    return credentials


def _credentials(
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> HTTPAuthorizationCredentials | None:
    return credentials


WriteAccess = Annotated[HTTPAuthorizationCredentials | None, Depends(_write)]
ReadAccess = Annotated[HTTPAuthorizationCredentials | None, Depends(_read)]
#: The credentials without a check (routes whose need depends on the body, like POST /observe).
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(_credentials)]
