"""The HTTP server's own limits: a connection cap (overall and per client address) and a header timeout.

uvicorn bounds the idle time between requests (keep-alive), but not how long a client may take to send its headers,
nor how many connections it may hold: a few hundred sockets sending half a request line each would hold the
open-file limit and take the service offline. :func:`guarded_protocol` returns uvicorn's httptools protocol (its
parser is compiled: a trivial request costs about 0.5 ms less than with h11, measured in ``README.md``) with:

- ``max_connections`` open connections at most, and ``max_client_connections`` from one client address; a
  connection over either cap is closed as soon as it is accepted (before its first byte is read), and the
  refusals are logged once per run ("refusing ...", then "accepting again after refusing N" once none has been
  refused for a while), never once per attempt;
- ``header_timeout`` seconds for a request's headers to arrive, counted from the connection or from the end of
  the previous response; a connection that misses it is closed;
- ``max_header_bytes`` (16 KiB, h11's bound, which uvicorn applies only to h11) for a request line and headers: a
  request whose headers run longer is answered 400 and its connection closed.

A connection the server ends while the client may still be sending is closed the way HTTP servers have long had
to: the answer, then the end of the server's side of the stream, then whatever the client still sends read and
dropped until it ends its side, for ``LINGER_SECONDS`` and ``LINGER_BYTES`` at most. That is every 400 that ends a
connection (those headers, or a request the parser refuses), and every answer that closes its connection before the
request's body was read (413 for a declared size over the limit, 408 for a body too slow). Closing at once with the
client still sending (its bytes cross the answer on the wire) makes the kernel answer those bytes with a reset, and
a reset can throw the answer away in the client's buffers before it is read, or make a proxy in front report a
broken upstream instead of it. Any other close (after a complete request, an idle connection, a stop) is at once.

The request body's own deadline (``--body-timeout``, answered 408) is the ASGI middleware's:
:class:`service.api.limits.BodyLimitMiddleware`.

The service runs on uvloop's event loop where it is installed (a dependency except on Windows; :data:`EVENT_LOOP`),
asyncio's otherwise. Measured with the same code and memory, two servers side by side and their rounds alternated
(100 Ga2 categories, two recognize workers): 968 recognize puts/s over Zenoh against 907 on asyncio's loop, and one
client's REST recognize and Zenoh get 0.06 ms sooner (4.19 against 4.25 ms, 3.23 against 3.30 ms in a slow moment).
The loop's own work (callbacks, futures, the pipes of the recognize workers, the self-pipe Zenoh's threads wake it
with) runs in compiled code there.
"""

from __future__ import annotations

import asyncio
import importlib.util
import logging
import resource
import time
from collections import Counter
from collections.abc import Coroutine
from typing import Any, TypeVar

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

__all__ = [
    "EVENT_LOOP", "LINGER_BYTES", "LINGER_SECONDS", "MAX_HEADER_BYTES", "RefusalLog", "guarded_protocol",
    "raise_open_file_limit", "run_on_service_loop",
]

#: The event loop the service runs on (uvicorn's ``loop`` setting): uvloop's where it is installed.
EVENT_LOOP = "uvloop" if importlib.util.find_spec("uvloop") is not None else "asyncio"

_T = TypeVar("_T")


def _new_loop() -> asyncio.AbstractEventLoop:
    if EVENT_LOOP == "uvloop":
        import uvloop

        return uvloop.new_event_loop()
    return asyncio.new_event_loop()


def run_on_service_loop(main: Coroutine[Any, Any, _T]) -> _T:
    """``asyncio.run(main)`` on the kind of event loop the service runs on (the benches' in-process hub, timed
    beside the server, runs on the same loop)."""
    with asyncio.Runner(loop_factory=_new_loop) as runner:
        return runner.run(main)

#: The request line and headers of one request may take this many bytes at most (h11's default bound).
MAX_HEADER_BYTES = 16 * 1024
#: After a 400 that ends a connection, what the client still sends is dropped for this long and this much at most.
LINGER_SECONDS = 2.0
LINGER_BYTES = 1024 * 1024

log = logging.getLogger(__name__)


class RefusalLog:
    """Logs a run of refused connections once when it starts and once when it has ended.

    A run ends after :attr:`quiet` seconds without a refusal; the end is logged (with the count) at the next
    connection accepted or refused, so a sustained attack writes two lines, not one per attempt.
    """

    quiet = 10.0

    def __init__(self) -> None:
        self.refusing = False
        self.refused = 0
        self.last = 0.0

    def _end_if_quiet(self, now: float) -> None:
        if self.refusing and now - self.last >= self.quiet:
            log.warning("accepting connections again after refusing %d", self.refused)
            self.refusing = False
            self.refused = 0

    def refuse(self, why: str) -> None:
        now = time.monotonic()
        self._end_if_quiet(now)
        if not self.refusing:
            self.refusing = True
            log.warning("refusing new connections: %s (logged once until none is refused for %g s)", why, self.quiet)
        self.refused += 1
        self.last = now

    def accepted(self) -> None:
        self._end_if_quiet(time.monotonic())


def raise_open_file_limit(wanted: int) -> int:
    """Raise the soft open-file limit towards ``wanted`` (never above the hard limit); returns the soft limit."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    target = wanted if hard == resource.RLIM_INFINITY else min(wanted, hard)
    if soft != resource.RLIM_INFINITY and soft < target:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
            soft = target
        except (ValueError, OSError):
            pass
    return int(soft)


class _LingeringTransport:
    """The transport uvicorn's protocol and its request cycles hold: its ``close`` asks the protocol whether to
    linger (see the module docstring); everything else is the socket transport's own."""

    def __init__(self, transport: asyncio.Transport, linger: Any) -> None:
        self._transport = transport
        self._linger = linger
        self.lingering = False

    def close(self) -> None:
        if not self.lingering and not self._linger():
            self._transport.close()

    def is_closing(self) -> bool:
        return self.lingering or self._transport.is_closing()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._transport, name)


def guarded_protocol(
    *, max_connections: int, max_client_connections: int, header_timeout: float,
    max_header_bytes: int = MAX_HEADER_BYTES,
) -> type[asyncio.Protocol]:
    """uvicorn's httptools protocol with the caps, the header timeout and the header bound of the module docstring."""
    refusals = RefusalLog()
    per_client: Counter[str] = Counter()

    class GuardedProtocol(HttpToolsProtocol):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self._refused = False
            self._address: str | None = None
            self._header_timer: asyncio.TimerHandle | None = None
            self._cycle_seen: object = None
            # Bytes received since the current request began while its headers are incomplete.
            self._awaiting_headers = True
            self._header_bytes = 0
            # While lingering (the module docstring): the bytes still to drop before closing (None: not lingering).
            self._linger_left: int | None = None
            self._linger_timer: asyncio.TimerHandle | None = None
            self._socket: asyncio.Transport | None = None
            self._refusing = False  # a 400 is being sent: its close lingers

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            peer = transport.get_extra_info("peername")
            address = str(peer[0]) if isinstance(peer, tuple) and peer else "?"
            why = None
            if len(self.server_state.connections) >= max_connections:
                why = f"{max_connections} connections are open (--max-connections)"
            elif per_client[address] >= max_client_connections:
                why = f"{address} holds {max_client_connections} connections (--max-client-connections)"
            if why is not None:
                self._refused = True
                self.transport = transport
                refusals.refuse(why)
                transport.abort()
                return
            refusals.accepted()
            self._address = address
            per_client[address] += 1
            self._socket = transport
            super().connection_made(_LingeringTransport(transport, self._close_asked))  # type: ignore[arg-type]
            self._arm_header_timer()

        def connection_lost(self, exc: Exception | None) -> None:
            if self._refused:
                return
            self._cancel_header_timer()
            if self._linger_timer is not None:
                self._linger_timer.cancel()
                self._linger_timer = None
            if self._address is not None:
                per_client[self._address] -= 1
                if per_client[self._address] <= 0:
                    del per_client[self._address]
                self._address = None
            super().connection_lost(exc)

        def data_received(self, data: bytes) -> None:
            if self._refused:
                return
            if self._linger_left is not None:
                self._linger_left -= len(data)
                if self._linger_left < 0 and self._socket is not None:
                    self._socket.close()
                return
            if self._awaiting_headers:
                self._header_bytes += len(data)
            super().data_received(data)
            if self._awaiting_headers and self._header_bytes > max_header_bytes and not self.transport.is_closing():
                # Still no end of the headers after this many bytes: all of them were request line and headers.
                log.debug("closing a connection from %s: request headers beyond %d bytes", self._address,
                          max_header_bytes)
                self._awaiting_headers = False
                self.send_400_response("Invalid HTTP request received.")

        def eof_received(self) -> None:
            if self._refused:
                return
            if self._linger_left is not None:
                if self._socket is not None:
                    self._socket.close()  # the client has ended its side too
                return
            super().eof_received()

        def send_400_response(self, msg: str) -> None:
            # uvicorn's answer (and its parser's); the close it ends with then lingers (see _close_asked).
            self._refusing = True
            super().send_400_response(msg)

        def _close_asked(self) -> bool:
            """uvicorn closes the connection: linger (True) after a 400, or if the request's body may still be on its
            way."""
            if self._linger_left is None and (self._refusing or (self.cycle is not None and self.cycle.more_body)):
                self._linger()
                return True
            return False

        def _linger(self) -> None:
            """End the server's side of the stream and drop what the client still sends (the module docstring)."""
            sock = self._socket
            self._cancel_header_timer()
            if sock is None or self._linger_left is not None:
                return
            if not sock.can_write_eof():
                sock.close()
                return
            if isinstance(self.transport, _LingeringTransport):
                self.transport.lingering = True
            if not sock.is_reading():
                sock.resume_reading()  # uvicorn may have paused it while the body waited to be read
            try:
                sock.write_eof()
            except OSError:  # the client is gone already (it reset the connection): nothing to linger for
                sock.close()
                return
            self._linger_left = LINGER_BYTES
            self._linger_timer = self.loop.call_later(LINGER_SECONDS, sock.close)

        def on_headers_complete(self) -> None:
            self._awaiting_headers = False
            self._header_bytes = 0
            super().on_headers_complete()
            if self.cycle is not None and self.cycle is not self._cycle_seen:
                self._cycle_seen = self.cycle  # a request's headers are complete
                self._cancel_header_timer()

        def on_message_complete(self) -> None:
            super().on_message_complete()
            self._awaiting_headers = True  # what follows is the next request's line and headers
            self._header_bytes = 0

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if not self.transport.is_closing() and self._header_timer is None:
                self._arm_header_timer()  # the next request's headers have the same deadline

        def _arm_header_timer(self) -> None:
            self._cancel_header_timer()
            self._header_timer = self.loop.call_later(header_timeout, self._headers_too_slow)

        def _cancel_header_timer(self) -> None:
            if self._header_timer is not None:
                self._header_timer.cancel()
                self._header_timer = None

        def _headers_too_slow(self) -> None:
            self._header_timer = None
            if self.cycle is not None and self.cycle is self._cycle_seen and not self.cycle.response_complete:
                return  # a request is being answered: its body and response have their own limits
            if not self.transport.is_closing():
                log.debug("closing a connection from %s: no complete request headers within %g s",
                          self._address, header_timeout)
                self.transport.close()

    GuardedProtocol.refusals = refusals  # type: ignore[attr-defined]
    return GuardedProtocol
