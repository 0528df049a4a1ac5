"""The memory page: ``GET /`` shows each cell's categories as pictures, live, in the style of the paper's Fig. 5.

One row per Ga1 category: its prototype, then the prototypes of its Ga2 children with their counts. Over each
prototype the page draws the category's MTO (objects in their type colour, opacity = activity) and the stored
assembly sequence as numbered steps. Beside the memory: the latest observations of the cell with the categories
they went to, and a form that posts an object list or an image to ``POST /observe``.

There is no build step: ``static/`` holds one HTML file, one vanilla JS file and one CSS file, served by explicit
routes (a router cannot carry a ``StaticFiles`` mount into the app that includes it). Everything the page shows
from data goes through DOM text nodes and attributes, never ``innerHTML``, and the page is served with a
Content-Security-Policy that allows only this origin's scripts, styles, images and connections.

Routes
------
``GET /``
    The page.
``GET /page/page.js``, ``GET /page/page.css``
    Its script and style sheet.
``GET /page/catalog.json``
    The object types the page draws: id, name, shape, size, colour and the footprint polygon at rotation 0
    (workspace units around the centroid, y down), so the drawing follows the catalog the service uses.
``GET /page/cells/{cell}/recent``
    The latest observe replies of a cell (newest first), from ``CellHub.recent``.
``GET /events``
    Server-sent events: ``event: observe`` with an ``ObserveReply`` as JSON after every observation, from any
    transport; ``event: build`` with a ``BuildStatus`` when a build order is sent or the bridge reports on it;
    ``event: resync`` when a slow client fell behind and should reload; a comment line as
    heartbeat every 15 s so proxies keep the connection open and a vanished client is noticed. The stream
    listens for the client's disconnect and unsubscribes from the hub when it ends.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from collections.abc import Sequence
from importlib import resources
from typing import Annotated, Any

from fastapi import APIRouter, Path, Query
from fastapi.responses import JSONResponse, Response
from starlette.types import Message, Receive, Scope, Send

import schemas
from schemas import CELL_PATTERN
from schemas.errors import CELL_NOT_FOUND, NOT_FOUND, UNAUTHORIZED
from service.api.deps import CellHubFor, Hub, ReadAccess, errors
from service.api.forward import resolved
from service.core import CellHub
from service.perception.catalog import Catalog

__all__ = ["EventStream", "catalog_payload", "page_router"]


#: Seconds between two heartbeat comments on an idle event stream.
HEARTBEAT_SECONDS = 15.0
#: Replies buffered per event stream before the client is told to resync instead.
STREAM_BUFFER = 256
#: Milliseconds a browser waits before reconnecting a dropped stream (the SSE ``retry`` field).
RECONNECT_MS = 3000

_CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
    "connect-src 'self'; form-action 'self'; base-uri 'none'; frame-ancestors 'none'"
)
_ASSETS = {"page.js": "text/javascript; charset=utf-8", "page.css": "text/css; charset=utf-8"}

CellPath = Annotated[str, Path(pattern=CELL_PATTERN, description="Cell name.")]


def _static_text(name: str) -> str:
    return resources.files("service.api").joinpath("static", name).read_text(encoding="utf-8")


def catalog_payload(catalog: Catalog) -> dict[str, Any]:
    """The object types as the page draws them (JSON-ready).

    Parameters
    ----------
    catalog : Catalog
        The catalog the service classifies with.

    Returns
    -------
    dict
        ``{"workspace": [200, 200], "types": [...]}``; each type has ``id``, ``name``, ``shape``, ``size``,
        ``colour`` (``#rrggbb``) and ``polygon`` (vertices at rotation 0 around the centroid, y down).

    Examples
    --------
    >>> p = catalog_payload(Catalog.default())
    >>> [(t["name"], t["colour"]) for t in p["types"]][:2]
    [('cube', '#dc2828'), ('beam', '#2850dc')]
    """
    types = []
    for t in catalog:
        r, g, b = t.colour
        types.append(
            {
                "id": t.id,
                "name": t.name,
                "shape": t.shape,
                "size": list(t.size),
                "colour": f"#{r:02x}{g:02x}{b:02x}",
                "polygon": [[round(float(x), 3), round(float(y), 3)] for x, y in t.local_polygon()],
            }
        )
    return {"workspace": [200, 200], "types": types}


def _sse(event: str, data: str) -> bytes:
    # JSON from model_dump_json has no raw newlines, but a data field must never carry one.
    lines = "".join(f"data: {line}\n" for line in data.splitlines() or [""])
    return f"event: {event}\n{lines}\n".encode()


class EventStream(Response):
    """A ``text/event-stream`` response fed by ``hub.add_listener`` until the client goes away.

    The listener only appends to a bounded buffer and wakes the stream (the hub calls it on the event-loop
    thread; ``call_soon_threadsafe`` keeps it safe from any other thread too). A client that falls more than
    ``buffer`` replies behind gets one ``resync`` event instead of the backlog. The stream watches ``receive``
    for ``http.disconnect`` itself, so it ends, and unsubscribes, as soon as the browser closes the page rather
    than at the next failed write.

    Parameters
    ----------
    hub : CellHub
        Source of the replies.
    heartbeat : float
        Seconds of silence before a comment line is sent.
    buffer : int
        Replies held for a slow client.
    """

    media_type = "text/event-stream"

    def __init__(self, hub: CellHub, heartbeat: float = HEARTBEAT_SECONDS, buffer: int = STREAM_BUFFER) -> None:
        # Not Response.__init__: it would give the stream a Content-Length of its empty body.
        self.status_code = 200
        self.background = None
        self.init_headers({"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
        self._hub = hub
        self._heartbeat = heartbeat
        self._buffer = buffer

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Run the stream until the client disconnects."""
        loop = asyncio.get_running_loop()
        pending: deque[bytes] = deque()
        wake = asyncio.Event()
        state = {"overflow": False}

        def push(frame: bytes) -> None:
            if len(pending) >= self._buffer:
                pending.clear()
                state["overflow"] = True
            else:
                pending.append(frame)
            wake.set()

        def on_reply(reply: schemas.ObserveReply) -> None:
            loop.call_soon_threadsafe(push, _sse("observe", reply.model_dump_json()))

        def on_build(status: schemas.BuildStatus) -> None:
            loop.call_soon_threadsafe(push, _sse("build", status.model_dump_json()))

        async def wait_disconnect() -> None:
            while True:
                message: Message = await receive()
                if message["type"] == "http.disconnect":
                    return

        unsubscribe = self._hub.add_listener(on_reply)
        unsubscribe_builds = self._hub.add_build_listener(on_build)
        gone = asyncio.ensure_future(wait_disconnect())
        try:
            await send({"type": "http.response.start", "status": self.status_code, "headers": self.raw_headers})
            await self._send(send, f"retry: {RECONNECT_MS}\n: connected\n\n".encode())
            while not gone.done():
                woken = asyncio.ensure_future(wake.wait())
                await asyncio.wait({woken, gone}, timeout=self._heartbeat, return_when=asyncio.FIRST_COMPLETED)
                woken.cancel()
                if gone.done():
                    break
                wake.clear()
                chunks: list[bytes] = []
                if state["overflow"]:
                    state["overflow"] = False
                    chunks.append(_sse("resync", "{}"))
                while pending:
                    chunks.append(pending.popleft())
                await self._send(send, b"".join(chunks) if chunks else b": heartbeat\n\n")
        except OSError:
            # The transport broke before the disconnect message arrived; nothing left to tell the client.
            pass
        finally:
            unsubscribe()
            unsubscribe_builds()
            gone.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await gone

    @staticmethod
    async def _send(send: Send, body: bytes) -> None:
        await send({"type": "http.response.body", "body": body, "more_body": True})


def page_router() -> APIRouter:
    """The routes of the memory page (see the module docstring); the hub is ``app.state.hub``.

    Reads follow the service's ``protect_reads`` setting like every other read route. A browser's
    ``EventSource`` cannot send a bearer token, so with ``protect_reads`` the page works but has no live updates.
    """
    router = APIRouter(tags=["page"])
    index = _static_text("index.html")
    assets = {name: _static_text(name) for name in _ASSETS}

    @router.get("/", include_in_schema=False)
    async def page() -> Response:
        return Response(
            index,
            media_type="text/html; charset=utf-8",
            headers={"Content-Security-Policy": _CSP, "Cache-Control": "no-cache", "X-Content-Type-Options": "nosniff"},
        )

    @router.get("/page/catalog.json", summary="Object types as the page draws them")
    async def catalog(hub: Hub, _: ReadAccess) -> dict[str, Any]:
        return catalog_payload(hub.catalog)

    @router.get(
        "/page/cells/{cell}/recent",
        response_model=list[schemas.ObserveReply],
        summary="Latest observe replies of a cell, newest first",
        responses=errors(UNAUTHORIZED, CELL_NOT_FOUND),
    )
    async def recent(
        cell: CellPath, hub: CellHubFor, _: ReadAccess, limit: Annotated[int, Query(ge=1, le=100)] = 20
    ) -> Sequence[schemas.ObserveReply]:
        return await resolved(hub.recent(cell, limit=limit))

    @router.get(
        "/events",
        summary="Live observe replies as server-sent events",
        status_code=200,
        response_class=EventStream,
        responses={200: {"content": {"text/event-stream": {}}, "description": "event: observe, data: ObserveReply"}},
    )
    async def events(hub: Hub, _: ReadAccess) -> EventStream:
        return EventStream(hub)

    # After /page/catalog.json so that path is not taken for an asset name.
    @router.get("/page/{name}", include_in_schema=False)
    async def asset(name: str) -> Response:
        if name not in assets:
            body = NOT_FOUND.reply(f"no page asset {name!r}")
            return JSONResponse(body.model_dump(exclude_none=True), status_code=NOT_FOUND.status)
        return Response(
            assets[name],
            media_type=_ASSETS[name],
            headers={"Cache-Control": "no-cache", "X-Content-Type-Options": "nosniff"},
        )

    return router
