"""Any instance serves any cell: REST requests about a cell owned by another instance go to it over Zenoh.

A cell matching this instance's ``cells`` patterns is always served here. Any other cell is looked up in the
table of live owners (:mod:`service.bus.ownership`):

- ``POST /observe`` goes to the owner's ``artgrid/<cell>/learn`` or ``.../recognize`` queryable, the ones every
  Zenoh client uses; the owner's ObserveReply (its ``served_by`` names the owner) comes back as it is;
- ``/cells/<cell>/...`` (any method) and ``POST /demonstrations`` go to the owner's generic
  ``artgrid/<cell>/rest`` queryable, which runs the request through the owner's own REST app: status, body and
  content type come back unchanged;
- no live owner: ``no_owner``; an owner that went away mid-request: ``owner_unavailable``; an error reply of
  the owner keeps its code and gets that code's status from :mod:`schemas.errors` (every code, no 500s).

The caller's bearer token travels with the request and the owner checks it, as its own REST API would. Every
response carries ``X-ARTgrid-Served-By``: the instance whose hub answered. A request that arrived forwarded is
never forwarded again. Without the Zenoh endpoint nothing is forwarded (a foreign cell is 404, as before).

``GET /cells`` lists the cells of the whole deployment: this instance's own, plus one ``artgrid/*/info`` get
answered by every other instance for its cells (``CellInfo.owner`` says whose).
"""

from __future__ import annotations

import fnmatch
import logging
import re
from typing import Any, Final

import httpx
import pydantic
from starlette.types import ASGIApp, Message, Receive, Scope, Send

import schemas
from schemas import CELL_PATTERN, errors
from schemas.errors import ErrorSpec
from schemas.keys import Topic, cell_key
from service.api.guard import FORWARDED_HOST
from service.bus.remote import (
    FORWARDED_HEADERS,
    RETURNED_HEADERS,
    NoReply,
    Remote,
    RestRequest,
    RestResponse,
)
from service.settings import Settings

__all__ = ["SERVED_BY", "ForwardMiddleware", "Forwarder", "local_handler"]

log = logging.getLogger(__name__)

SERVED_BY: Final = "x-artgrid-served-by"
#: Set on a request that another instance forwarded here: serve it locally, whatever its cell.
FORWARDED: Final = "x-artgrid-forwarded"
_JSON: Final = "application/json"
_CELL_PATH: Final = re.compile(r"^/cells/([^/]+)(?:/.*)?$")
_CELL_RE: Final = re.compile(CELL_PATTERN)


def _error(spec: ErrorSpec, message: str, served_by: str) -> tuple[int, dict[str, str], bytes]:
    return spec.status, {"content-type": _JSON, SERVED_BY: served_by}, spec.body(message)


class Forwarder:
    """Decides where a cell's requests are served and carries the foreign ones to their owner.

    Parameters
    ----------
    settings
        ``cells`` and ``instance_name`` of this instance.
    bus
        The running Zenoh endpoint (its ``ownership`` and ``remote``), or None: then nothing is forwarded.
    """

    def __init__(self, settings: Settings, bus: Any | None) -> None:
        self.settings = settings
        self.instance = settings.instance_name
        self._bus: Any = bus

    @property
    def active(self) -> bool:
        bus = self._bus
        return bus is not None and bus.running and bus.remote is not None and bus.ownership is not None

    def owns(self, cell: str) -> bool:
        return any(fnmatch.fnmatchcase(cell, p) for p in self.settings.cells)

    def forwards(self, cell: str) -> bool:
        """Whether requests about ``cell`` go to another instance."""
        return self.active and not self.owns(cell)

    def _remote(self) -> Remote:
        remote: Remote = self._bus.remote
        return remote

    def owner_of(self, cell: str) -> str | None:
        owner = self._bus.ownership.owner_of(cell) if self.active else None
        return None if owner is None else str(owner.instance)

    def _no_owner(self, cell: str) -> tuple[int, dict[str, str], bytes]:
        return _error(
            errors.NO_OWNER,
            f"no live instance owns cell {cell!r}; instance {self.instance!r} owns {list(self.settings.cells)}",
            self.instance,
        )

    async def rest(self, cell: str, request: RestRequest) -> tuple[int, dict[str, str], bytes]:
        """(status, headers, body) of ``request`` as the owner of ``cell`` answered it."""
        owner = self.owner_of(cell)
        if owner is None:
            return self._no_owner(cell)
        try:
            response = await self._remote().rest(cell, request)
        except NoReply:
            return self._unavailable(cell, owner)
        except ValueError as exc:  # an error reply: the owner refused the envelope itself
            return self._from_error(str(exc).encode(), owner)
        headers = {k: v for k, v in response.headers.items() if k in RETURNED_HEADERS}
        headers[SERVED_BY] = response.served_by or owner
        return response.status, headers, response.body

    def _unavailable(self, cell: str, owner: str) -> tuple[int, dict[str, str], bytes]:
        return _error(
            errors.OWNER_UNAVAILABLE, f"instance {owner!r}, the owner of cell {cell!r}, did not answer", self.instance
        )

    def _from_error(self, payload: bytes, owner: str) -> tuple[int, dict[str, str], bytes]:
        try:
            err = schemas.ErrorReply.model_validate_json(payload)
        except pydantic.ValidationError:
            return _error(errors.BAD_OWNER_REPLY, f"instance {owner!r} sent an unreadable error", self.instance)
        return errors.status_of(err.error), {"content-type": _JSON, SERVED_BY: owner}, payload

    async def observe(self, obs: schemas.Observation, token: str | None) -> tuple[int, dict[str, str], bytes]:
        """Carry an observation to its owner's ``learn`` or ``recognize`` queryable."""
        owner = self.owner_of(obs.cell)
        if owner is None:
            return self._no_owner(obs.cell)
        attachment = f"token={token}".encode() if token else None
        try:
            reply = await self._remote().call(
                cell_key(obs.cell, Topic(obs.mode)), obs.model_dump_json(exclude_none=True).encode(),
                encoding=_JSON, attachment=attachment,
            )
        except NoReply:
            return self._unavailable(obs.cell, owner)
        if not reply.ok:
            return self._from_error(reply.payload, owner)
        return 200, {"content-type": _JSON, SERVED_BY: owner}, reply.payload

    async def demonstrate(self, demo: schemas.Demonstration, headers: dict[str, str]) -> tuple[
        int, dict[str, str], bytes
    ]:
        """Carry a demonstration (as JSON) to its owner's REST app."""
        kept = {k: v for k, v in headers.items() if k == "authorization"}
        kept["content-type"] = _JSON
        request = RestRequest(
            "POST", "/demonstrations", "", kept, demo.model_dump_json(exclude_none=True).encode(), self.instance
        )
        return await self.rest(demo.cell, request)

    async def cells(self, local: list[schemas.CellInfo], token: str | None) -> list[schemas.CellInfo]:
        """This instance's own cells of ``local`` plus every other instance's cells, by name."""
        if not self.active:
            return local
        found = {c.name: c for c in local if self.owns(c.name)}
        attachment = f"token={token}".encode() if token else None
        for reply in await self._remote().gather(cell_key("*", Topic.INFO), attachment):
            if not reply.ok:
                continue
            try:
                info = schemas.CellInfo.model_validate_json(reply.payload)
            except pydantic.ValidationError:
                log.warning("an instance sent an unreadable CellInfo; skipped")
                continue
            if info.owner != self.instance:
                found.setdefault(info.name, info)
        return [found[n] for n in sorted(found)]


def local_handler(app: ASGIApp, instance: str) -> tuple[Any, httpx.AsyncClient]:
    """The handler of forwarded requests (runs them through ``app``) and the client to close at shutdown."""
    client = httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url=f"http://{FORWARDED_HOST}")

    async def handle(request: RestRequest) -> RestResponse:
        headers = {k: v for k, v in request.headers.items() if k in FORWARDED_HEADERS}
        headers[FORWARDED] = request.sender or "1"
        response = await client.request(
            request.method, request.path, params=request.query or None, headers=headers, content=request.body
        )
        kept = {k: v for k, v in response.headers.items() if k in RETURNED_HEADERS}
        return RestResponse(response.status_code, kept, response.content, instance)

    return handle, client


async def _send(send: Send, status: int, headers: dict[str, str], body: bytes) -> None:
    raw = [(k.encode("latin-1"), v.encode("latin-1")) for k, v in headers.items()]
    raw.append((b"content-length", str(len(body)).encode()))
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})


class ForwardMiddleware:
    """Forwards ``/cells/<cell>...`` requests about foreign cells; marks every response with the serving instance.

    ``state`` is the app's state; its ``forwarder`` is set by the lifespan (absent before: nothing is forwarded).
    """

    def __init__(self, app: ASGIApp, state: Any, instance: str) -> None:
        self.app = app
        self.state = state
        self.mark = (SERVED_BY.encode(), instance.encode("latin-1", errors="replace"))

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        forwarder: Forwarder | None = getattr(self.state, "forwarder", None)
        match = _CELL_PATH.match(scope["path"])
        if forwarder is not None and match is not None and _CELL_RE.fullmatch(match.group(1)):
            headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
            cell = match.group(1)
            if FORWARDED not in headers and forwarder.forwards(cell):
                body = bytearray()
                while True:
                    message = await receive()
                    if message["type"] != "http.request":
                        return  # the client went away
                    body += message.get("body", b"")
                    if not message.get("more_body", False):
                        break
                request = RestRequest(
                    scope["method"], scope["path"], scope.get("query_string", b"").decode("latin-1"),
                    {k: v for k, v in headers.items() if k in FORWARDED_HEADERS}, bytes(body), forwarder.instance,
                )
                await _send(send, *await forwarder.rest(cell, request))
                return

        async def marked(message: Message) -> None:
            if message["type"] == "http.response.start":
                names = {k.lower() for k, _ in message.get("headers", [])}
                if self.mark[0] not in names:
                    message = {**message, "headers": [*message.get("headers", []), self.mark]}
            await send(message)

        await self.app(scope, receive, marked)
