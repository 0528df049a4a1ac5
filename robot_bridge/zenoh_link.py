"""The bridge on Zenoh: build orders in on ``artgrid/<cell>/build``, progress out on ``artgrid/<cell>/arm/events``.

The session runs in client mode (``connect`` endpoint, default ``tcp/127.0.0.1:7447``) with multicast scouting
off, so it talks to exactly the router or peer it is told. Orders run one at a time in arrival order. A put on
``artgrid/<cell>/arm/abort`` aborts the order under way. A payload that is not a valid
:class:`schemas.BuildOrder` (or names another cell than its key) is answered by a ``failed`` event with order id
``invalid`` and the validation message. Events use congestion control BLOCK so none is dropped.

While serving, the bridge holds a liveliness token ``artgrid/@bridges/<cell>/<id>``: the service sends an order
only when one is alive.

Zenoh calls subscriber callbacks on its own threads; they only hand payloads to the event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import uuid
from collections.abc import Callable, Iterator

import zenoh
from pydantic import ValidationError

from robot_bridge.bridge import Bridge, BuildReport
from schemas.build import BuildEvent, BuildOrder
from schemas.keys import CellKey, Topic, bridge_token, cell_key, parse_key
from schemas.session import zenoh_config

__all__ = ["DEFAULT_CONNECT", "ZenohBridge", "open_session"]

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


def open_session(connect: str = DEFAULT_CONNECT, mode: str = "client") -> zenoh.Session:
    """A Zenoh session connecting to ``connect`` (client mode by default), multicast scouting off."""
    return zenoh.open(zenoh_config(mode, [connect]))


@contextlib.contextmanager
def _session(connect: str) -> Iterator[zenoh.Session]:
    session = open_session(connect)
    try:
        yield session
    finally:
        session.close()  # type: ignore[no-untyped-call]  # an open session keeps the process alive


class ZenohBridge:
    """Serve build orders for ``cell`` (``*`` for every cell) until :meth:`stop`.

    Parameters
    ----------
    bridge
        Carries out the orders.
    cell
        The cell whose key expressions to serve.
    connect
        Zenoh endpoint to connect to.
    on_report
        Called with each finished build's report.
    """

    def __init__(
        self,
        bridge: Bridge,
        cell: str = "default",
        connect: str = DEFAULT_CONNECT,
        on_report: Callable[[BuildReport], None] | None = None,
    ) -> None:
        self.bridge, self.cell, self.connect, self.on_report = bridge, cell, connect, on_report
        self._stop = asyncio.Event()
        self.ready = asyncio.Event()

    def stop(self) -> None:
        self._stop.set()

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        orders: asyncio.Queue[tuple[str, bytes]] = asyncio.Queue()

        def on_build(sample: zenoh.Sample) -> None:
            loop.call_soon_threadsafe(orders.put_nowait, (str(sample.key_expr), sample.payload.to_bytes()))

        def on_abort(sample: zenoh.Sample) -> None:
            loop.call_soon_threadsafe(self.bridge.abort)

        with _session(self.connect) as session:
            publishers: dict[str, zenoh.Publisher] = {}

            def publish(ev: BuildEvent) -> None:
                pub = publishers.get(ev.cell)
                if pub is None:
                    pub = session.declare_publisher(
                        cell_key(ev.cell, Topic.ARM_EVENTS), congestion_control=zenoh.CongestionControl.BLOCK
                    )
                    publishers[ev.cell] = pub
                pub.put(ev.model_dump_json().encode())

            self.bridge.on_event = publish
            subs = [
                session.declare_subscriber(cell_key(self.cell, Topic.BUILD), on_build),
                session.declare_subscriber(cell_key(self.cell, Topic.ARM_ABORT), on_abort),
            ]
            # The service sends an order only while a bridge for its cell holds a token (so none is lost).
            token = session.liveliness().declare_token(bridge_token(self.cell, uuid.uuid4().hex[:16]))
            self.ready.set()
            stopper = asyncio.create_task(self._stop.wait())
            try:
                while not self._stop.is_set():
                    getter = asyncio.create_task(orders.get())
                    done, _ = await asyncio.wait({getter, stopper}, return_when=asyncio.FIRST_COMPLETED)
                    if getter not in done:
                        getter.cancel()
                        break
                    key, payload = getter.result()
                    order = self._parse(key, payload, publish)
                    if order is not None:
                        report = await self.bridge.execute(order)
                        if self.on_report is not None:
                            self.on_report(report)
            finally:
                stopper.cancel()
                token.undeclare()  # type: ignore[no-untyped-call]
                for sub in subs:
                    sub.undeclare()  # type: ignore[no-untyped-call]
                for pub in publishers.values():
                    pub.undeclare()  # type: ignore[no-untyped-call]
                self.bridge.on_event = None

    @staticmethod
    def _parse(key: str, payload: bytes, publish: Callable[[BuildEvent], None]) -> BuildOrder | None:
        parsed = parse_key(key)
        key_cell = parsed.cell if isinstance(parsed, CellKey) else "default"
        try:
            order = BuildOrder.model_validate_json(payload)
        except ValidationError as exc:
            err = exc.errors()[0]
            where = ".".join(str(p) for p in err["loc"]) or "order"
            message = f"invalid build order: {where}: {err['msg']}"
        else:
            if order.cell == key_cell:
                return order
            message = f"build order for cell {order.cell!r} put on {key}"
        publish(BuildEvent(order_id="invalid", cell=key_cell, kind="failed", message=message[:1000]))
        return None
