"""Build orders on Zenoh: planning queries and requests in, orders out to the bridge, its events back in.

Keys (built and parsed by :mod:`schemas.keys`) (``<cell>`` one chunk, owned by this instance)::

    artgrid/<cell>/plan            get   BuildRequest JSON -> BuildOrder JSON (nothing is sent to the bridge)
    artgrid/<cell>/build/request   put   BuildRequest JSON: plan it and publish the order; a refusal goes out
                                         as ErrorReply JSON on ``artgrid/<cell>/error`` (``id=`` echoed)
    artgrid/<cell>/build           pub   the BuildOrder for the bridge (REST-planned orders too)
    artgrid/<cell>/arm/events      sub   the bridge's BuildEvent JSON, folded into the orders' status

An order is sent only when a bridge serving the cell holds its liveliness token
(``artgrid/@bridges/<cell or *>/<id>``, see :func:`schemas.keys.bridge_token`); otherwise the request is
refused with ``no_bridge`` and nothing is sent, rather than the order being lost. Sending an order moves a
robot, so a ``build/request`` needs the attachment ``token=<token>`` when the service has a token; a ``plan``
get is a read. At most :data:`MAX_REQUESTS_IN_FLIGHT` build requests are
planned at once; more are refused with ``queue_full``.
"""

from __future__ import annotations

import asyncio
import fnmatch
import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Final

import pydantic
import zenoh

import schemas
from schemas.keys import CellKey, Topic, bridges_of, cell_key, parse_key
from service.core.errors import BadInput, PayloadTooLarge, ServiceError

if TYPE_CHECKING:
    from service.bus.zenoh_bus import ZenohBus

__all__ = ["MAX_REQUESTS_IN_FLIGHT", "BuildLink"]

log = logging.getLogger(__name__)

MAX_REQUESTS_IN_FLIGHT: Final = 64
#: Seconds the service waits for the bridges' liveliness tokens before sending an order.
BRIDGE_QUERY_SECONDS: Final = 2.0
_JSON: Final = "application/json"


class BuildLink:
    """The build keys of one :class:`~service.bus.zenoh_bus.ZenohBus` (it declares them per owned chunk)."""

    def __init__(self, bus: ZenohBus) -> None:
        self.bus = bus
        self._in_flight = 0

    # -- declarations ------------------------------------------------------------------------------------------

    def declare(self, session: zenoh.Session, chunk: str) -> list[Any]:
        return [
            session.declare_queryable(cell_key(chunk, Topic.PLAN), self._on_plan(chunk)),
            session.declare_subscriber(cell_key(chunk, Topic.BUILD_REQUEST), self._on_request(chunk)),
            session.declare_subscriber(cell_key(chunk, Topic.ARM_EVENTS), self._on_event(chunk)),
        ]

    async def bridge_present(self, cell: str) -> bool:
        """The hub's ``bridge_present``: whether some bridge's liveliness token covers ``cell``."""
        session = self.bus._session
        if session is None:
            return False

        def ask() -> bool:
            replies = session.liveliness().get(bridges_of(cell), timeout=BRIDGE_QUERY_SECONDS)
            return any(r.ok is not None for r in replies)

        return await asyncio.to_thread(ask)

    def publish(self, order: schemas.BuildOrder) -> None:
        """The hub's ``publish_order``: the order goes to the bridge on ``artgrid/<cell>/build`` (BLOCK)."""
        outbox = self.bus._outbox
        if outbox is None:
            raise ServiceError("the Zenoh endpoint is closing")
        outbox.send(cell_key(order.cell, Topic.BUILD), order.model_dump_json().encode(), None)

    # -- helpers -------------------------------------------------------------------------------------------------

    def _cell(self, chunk: str, key: str, topic: Topic) -> str | None:
        """The cell of ``key`` when this chunk's declaration should serve it (owned, first to match), else None."""
        parsed = parse_key(key)
        if not isinstance(parsed, CellKey) or parsed.topic is not topic:
            return None
        cell = parsed.cell
        if not any(fnmatch.fnmatchcase(cell, p) for p in self.bus.settings.cells):
            return None
        for candidate in self.bus._chunks:
            if zenoh.KeyExpr(cell_key(candidate, topic)).includes(key):
                return cell if candidate == chunk else None
        return None

    def _request(self, payload: bytes | None) -> schemas.BuildRequest:
        if payload is not None and len(payload) > self.bus.settings.max_body_bytes:
            raise PayloadTooLarge(f"build request of {len(payload)} bytes is over the limit")
        try:
            return schemas.BuildRequest.model_validate_json(payload or b"")
        except pydantic.ValidationError as exc:
            errors = exc.errors(include_url=False)
            where = "; ".join(f"{'.'.join(str(p) for p in e['loc']) or '(payload)'}: {e['msg']}" for e in errors[:5])
            raise BadInput(f"invalid build request: {where}") from None

    # -- plan queries ----------------------------------------------------------------------------------------

    def _on_plan(self, chunk: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            key = str(query.key_expr)
            cell = self._cell(chunk, key, Topic.PLAN)
            if cell is None:
                from service.bus.zenoh_bus import _drop

                _drop(query)
                return
            payload, attachment = query.payload, query.attachment
            body = payload.to_bytes() if payload is not None else None
            raw = attachment.to_bytes() if attachment is not None else None
            self.bus._submit(query, self._answer_plan(cell, key, query, body, raw), "zenoh plan query")

        return on_query

    async def _answer_plan(
        self, cell: str, key: str, query: zenoh.Query, body: bytes | None, attachment: bytes | None
    ) -> None:
        from service.bus.zenoh_bus import parse_attachment

        self.bus._check_token(parse_attachment(attachment), write=False)
        order = await self.bus.hub.plan_build(cell, self._request(body), publish=False)
        query.reply(key, order.model_dump_json(), encoding=_JSON)

    # -- build requests --------------------------------------------------------------------------------------

    def _on_request(self, chunk: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            cell = self._cell(chunk, str(sample.key_expr), Topic.BUILD_REQUEST)
            if cell is None:
                return
            attachment = sample.attachment
            self.bus._call_soon(
                self._start_request, cell, sample.payload.to_bytes(),
                attachment.to_bytes() if attachment is not None else None,
            )  # fmt: skip

        return on_sample

    def _start_request(self, cell: str, body: bytes, attachment: bytes | None) -> None:
        task = asyncio.get_running_loop().create_task(self._run_request(cell, body, attachment))
        self.bus._tasks.add(task)
        task.add_done_callback(self.bus._tasks.discard)

    async def _run_request(self, cell: str, body: bytes, attachment: bytes | None) -> None:
        from service.bus.zenoh_bus import QueueFull, parse_attachment

        params: dict[str, str] | None = None
        self._in_flight += 1
        try:
            params = parse_attachment(attachment)
            if self._in_flight > MAX_REQUESTS_IN_FLIGHT:
                raise QueueFull(f"{MAX_REQUESTS_IN_FLIGHT} build requests are being planned; slow down")
            self.bus._check_token(params, write=True)
            await self.bus.hub.plan_build(cell, self._request(body), publish=True)
        except Exception as exc:
            if not isinstance(exc, ServiceError):
                log.exception("zenoh build request for %s failed", cell)
            self.bus._publish_error(cell_key(cell, Topic.BUILD), exc, params)
        finally:
            self._in_flight -= 1

    # -- the bridge's events ---------------------------------------------------------------------------------

    def _on_event(self, chunk: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT or self._cell(chunk, str(sample.key_expr), Topic.ARM_EVENTS) is None:
                return
            if len(sample.payload) > 64 * 1024:
                return
            try:
                event = schemas.BuildEvent.model_validate_json(sample.payload.to_bytes())
            except pydantic.ValidationError:
                log.info("zenoh: ignored an unreadable build event on %s", sample.key_expr)
                return
            if cell_key(event.cell, Topic.ARM_EVENTS) != str(sample.key_expr):
                return  # an event must come on its own cell's key
            self.bus._call_soon(self.bus.hub.build_event, event)

        return on_sample
