"""Dependencies shared by the routers: the hub, the hub of a cell's owner, and bearer-token checks.

A route about one cell takes :data:`CellHubFor` (the cell from its path) or calls :func:`hub_for` (the cell from
its body): this instance's hub for its own cells, a :class:`~service.api.forward.RemoteHub` for the others. The
token checks leave a forwarded request to the owner, which checks the token itself.

Every dependency is ``async def``: none of them blocks, and the framework runs a plain ``def`` one in its thread
pool, a hop there and back on every request.
"""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.security.utils import get_authorization_scheme_param

from schemas import errors as codes
from schemas.errors import ErrorSpec
from service.api.forward import CellOps, Forwarder
from service.core import CellHub, Unauthorized

__all__ = [
    "BEARER_SECURITY", "CellHubFor", "Hub", "ReadAccess", "WriteAccess", "bearer", "check_token", "client_of", "errors",
    "forwarded", "hub_for",
]

_bearer = HTTPBearer(auto_error=False, description="The service's API token (required to change memory).")
#: The OpenAPI ``security`` of a route that reads the token with :func:`bearer` (the scheme ``_bearer`` declares).
BEARER_SECURITY: list[dict[str, list[str]]] = [{_bearer.scheme_name: []}]


def bearer(request: Request) -> HTTPAuthorizationCredentials | None:
    """The request's bearer credentials, read as ``_bearer`` (``HTTPBearer(auto_error=False)``) reads them.

    For the observation routes, which run on every recognize: a direct read skips the framework's dependency
    solving (measured at about a fifth of the route's own cost); the route declares :data:`BEARER_SECURITY`.
    """
    authorization = request.headers.get("Authorization")
    scheme, credentials = get_authorization_scheme_param(authorization)
    if not (authorization and scheme and credentials) or scheme.lower() != "bearer":
        return None
    return HTTPAuthorizationCredentials(scheme=scheme, credentials=credentials)

#: What a request about a cell of another instance may meet on its way there (see :mod:`service.api.forward`).
FORWARDING: tuple[ErrorSpec, ...] = (codes.NO_OWNER, codes.OWNER_UNAVAILABLE, codes.BAD_OWNER_REPLY)


def errors(*specs: ErrorSpec, forwarded: bool = True) -> dict[int | str, dict[str, object]]:
    """The OpenAPI ErrorReply responses of a route that may answer with ``specs`` (codes of :mod:`schemas.errors`).

    Bad input and unavailability are added (any route may give them), and the forwarding codes unless the
    route is never forwarded (``forwarded=False``).
    """
    always = (codes.BAD_INPUT, codes.NOT_READY, codes.STORE_UNAVAILABLE)
    return codes.openapi_responses(*specs, *always, *(FORWARDING if forwarded else ()))


def client_of(request: Request) -> str:
    """Who sent the request, for per-client allowances: its address (forwarded requests are the instance's)."""
    return f"rest:{request.client.host}" if request.client is not None else "rest"


async def get_hub(request: Request) -> CellHub:
    hub: CellHub = request.app.state.hub
    return hub


Hub = Annotated[CellHub, Depends(get_hub)]


def _forwarder(request: Request, cell: str | None) -> Forwarder | None:
    forwarder: Forwarder | None = request.app.state.forwarder
    return forwarder if forwarder is not None and cell is not None and forwarder.forwards(cell) else None


def hub_for(request: Request, cell: str, credentials: HTTPAuthorizationCredentials | None) -> CellOps:
    """The hub that serves ``cell``: this instance's, or the owner's over the bus (carrying the token)."""
    forwarder = _forwarder(request, cell)
    if forwarder is None:
        hub: CellHub = request.app.state.hub
        return hub

    def served(owner: str) -> None:
        request.state.served_by = owner

    return forwarder.remote(credentials.credentials if credentials is not None else None, served)


def forwarded(request: Request, cell: str | None) -> bool:
    """Whether requests about ``cell`` go to its owner (who then checks the token)."""
    return _forwarder(request, cell) is not None


async def _cell_hub(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
) -> CellOps:
    return hub_for(request, request.path_params["cell"], credentials)


#: The hub of the path's ``{cell}``: this instance's or a proxy of the owner's.
CellHubFor = Annotated[CellOps, Depends(_cell_hub)]


def check_token(request: Request, credentials: HTTPAuthorizationCredentials | None) -> None:
    """Raise Unauthorized unless no token is configured or the request carries it."""
    token: str | None = request.app.state.token
    if token is None:
        return
    given = credentials.credentials if credentials is not None else ""
    if not given or not hmac.compare_digest(given.encode(), token.encode()):
        raise Unauthorized("this request changes memory and needs 'Authorization: Bearer <token>'"
                           if not given else "the bearer token is wrong")


async def _write(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
) -> HTTPAuthorizationCredentials | None:
    if not forwarded(request, request.path_params.get("cell")):
        check_token(request, credentials)
    return credentials


async def _read(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
) -> HTTPAuthorizationCredentials | None:
    if request.app.state.protect_reads and not forwarded(request, request.path_params.get("cell")):
        check_token(request, credentials)
    return credentials


async def _credentials(
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> HTTPAuthorizationCredentials | None:
    return credentials


WriteAccess = Annotated[HTTPAuthorizationCredentials | None, Depends(_write)]
ReadAccess = Annotated[HTTPAuthorizationCredentials | None, Depends(_read)]
#: The credentials without a check (routes whose need depends on the body, like POST /observe).
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(_credentials)]
