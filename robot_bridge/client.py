"""The bridge's side of the arm link: an asyncio client around :class:`robot_bridge.protocol.Connection`.

One reader task feeds received bytes to the protocol object and resolves one future per request (ACK, then DONE
or ERR). Requests may overlap, which is what lets ``ABORT`` reach the arm while a move is waiting for its DONE.
An e-stop notice fails every waiting request at once. Silence longer than ``idle_timeout`` (the arm sends
heartbeats) counts as a lost connection.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from robot_bridge.protocol import (
    Connection,
    ConnectionClosed,
    NoticeReceived,
    ProtocolError,
    Reply,
    ReplyReceived,
    Role,
)
from schemas.arm import ESTOP_VERBS, ErrorCode, Verb

__all__ = ["ArmClient", "ArmCommandError", "ArmDisconnected", "ArmError", "ArmTimeout"]

LineHook = Callable[[str, str], None]  # (direction "send"/"recv", line without newline)


class ArmError(Exception):
    """Root of the arm client's errors."""


class ArmDisconnected(ArmError):
    """The connection failed or closed; the arm may still be finishing the last command."""


class ArmTimeout(ArmError):
    """No ACK or DONE within the allowed time (reported as E_TIMEOUT)."""

    code = ErrorCode.E_TIMEOUT


class ArmCommandError(ArmError):
    """The arm answered ERR (or hit its e-stop while the command waited)."""

    def __init__(self, reply: Reply) -> None:
        super().__init__(f"{reply.code.value if reply.code else '?'} {reply.text}")
        self.reply = reply

    @property
    def code(self) -> ErrorCode:
        assert self.reply.code is not None
        return self.reply.code


@dataclass
class _Waiter:
    verb: Verb
    ack: asyncio.Future[Reply] = field(default_factory=lambda: asyncio.get_running_loop().create_future())
    done: asyncio.Future[Reply] = field(default_factory=lambda: asyncio.get_running_loop().create_future())


class ArmClient:
    """A connection to an arm controller.

    Parameters
    ----------
    host, port
        Where the controller listens.
    ack_timeout
        Seconds to wait for a request's ACK.
    done_timeout
        Default seconds to wait for DONE after the ACK.
    idle_timeout
        Seconds of silence (no reply, no heartbeat) after which the link is considered lost; None to disable.
    on_line
        Called with every line sent and received (for the bridge's log).
    on_notice
        Called with every EVT notice (not heartbeats).
    """

    def __init__(
        self,
        host: str,
        port: int,
        *,
        ack_timeout: float = 2.0,
        done_timeout: float = 60.0,
        idle_timeout: float | None = 5.0,
        connect_timeout: float = 3.0,
        on_line: LineHook | None = None,
        on_notice: Callable[[str], None] | None = None,
    ) -> None:
        self.host, self.port = host, port
        self.ack_timeout, self.done_timeout = ack_timeout, done_timeout
        self.idle_timeout, self.connect_timeout = idle_timeout, connect_timeout
        self.on_line, self.on_notice = on_line, on_notice
        self.hello: dict[str, str] = {}
        self.estopped = False
        self._conn: Connection | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._reader_task: asyncio.Task[None] | None = None
        self._waiters: dict[int, _Waiter] = {}
        self._lost: BaseException | None = None

    @property
    def connected(self) -> bool:
        return self._conn is not None and self._lost is None

    async def connect(self) -> dict[str, str]:
        """Open the connection and shake hands; returns HELLO's DONE parameters (proto, limits)."""
        if self._writer is not None or self._reader_task is not None:
            # a reader left running would tear down the new connection when its old socket ends
            await self._teardown(ArmDisconnected("replaced by a new connection"))
        try:
            async with asyncio.timeout(self.connect_timeout):
                reader, writer = await asyncio.open_connection(self.host, self.port)
        except (OSError, TimeoutError) as exc:
            raise ArmDisconnected(f"cannot connect to arm at {self.host}:{self.port}: {exc}") from None
        self._conn, self._writer, self._lost, self._waiters = Connection(Role.CLIENT), writer, None, {}
        self._reader_task = asyncio.create_task(self._read(reader))
        try:
            reply = await self.request(Verb.HELLO, {"proto": "1"})
        except BaseException:
            await self._teardown(ArmDisconnected("handshake with the arm failed"))
            raise
        self.hello = dict(reply.params)
        return self.hello

    async def close(self) -> None:
        """Say BYE if the link is up, then close it."""
        if self.connected and self._conn is not None and self._conn.state.value == "open":
            with contextlib.suppress(ArmError):
                await self.request(Verb.BYE, done_timeout=1.0)
        await self._teardown(ArmDisconnected("closed by the bridge"))

    async def __aenter__(self) -> ArmClient:
        await self.connect()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def _teardown(self, reason: BaseException) -> None:
        if self._lost is None:
            self._lost = reason
        for w in self._waiters.values():
            for fut in (w.ack, w.done):
                if not fut.done():
                    fut.set_exception(self._lost)
                    fut.exception()  # mark retrieved: a caller may be gone already
        if self._writer is not None:
            self._writer.transport.abort()
            self._writer = None
        task, self._reader_task = self._reader_task, None
        if task is not None and task is not asyncio.current_task():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    async def _read(self, reader: asyncio.StreamReader) -> None:
        assert self._conn is not None
        conn = self._conn
        try:
            while True:
                try:
                    async with asyncio.timeout(self.idle_timeout):
                        data = await reader.read(4096)
                except TimeoutError:
                    raise ArmDisconnected(f"arm silent for {self.idle_timeout} s (no heartbeat)") from None
                events = conn.receive_eof() if not data else conn.receive_data(data)
                for ev in events:
                    self._dispatch(ev)
                if not data:
                    raise ArmDisconnected("arm closed the connection")
        except ProtocolError as exc:
            await self._teardown(ArmDisconnected(f"arm broke the protocol: {exc}"))
        except ArmDisconnected as exc:
            await self._teardown(exc)
        except OSError as exc:
            await self._teardown(ArmDisconnected(f"connection to arm lost: {exc}"))

    def _dispatch(self, ev: object) -> None:
        if isinstance(ev, ReplyReceived):
            r = ev.reply
            if self.on_line:
                self.on_line("recv", r.serialize().decode().rstrip("\n"))
            w = self._waiters.get(r.seq)
            if w is None:
                return  # seq 0: the arm's complaint about a line; logged above
            if r.kind == "ACK":
                w.ack.set_result(r)
                return
            if not w.ack.done():
                w.ack.set_result(r)
            if not w.done.done():
                w.done.set_result(r)
            del self._waiters[r.seq]
        elif isinstance(ev, NoticeReceived):
            n = ev.notice
            if n.kind == "HB":
                return
            if self.on_line:
                self.on_line("recv", n.serialize().decode().rstrip("\n"))
            if n.event == "ESTOP":
                self.estopped = True
                stop = Reply(0, "ERR", ErrorCode.E_ESTOP, "e-stop")
                for w in self._waiters.values():
                    if w.verb not in ESTOP_VERBS and not w.done.done():
                        w.done.set_result(stop)
                        if not w.ack.done():
                            w.ack.set_result(stop)
            elif n.event == "READY":
                self.estopped = False
            if self.on_notice and n.event:
                self.on_notice(n.event)
        elif isinstance(ev, ConnectionClosed):
            pass

    async def request(
        self,
        verb: Verb,
        params: Mapping[str, str] | None = None,
        *,
        done_timeout: float | None = None,
    ) -> Reply:
        """Send one request and wait for its DONE.

        Raises
        ------
        ArmCommandError
            The arm answered ERR (or its e-stop fired meanwhile).
        ArmTimeout
            No ACK within ``ack_timeout`` or no DONE within ``done_timeout``.
        ArmDisconnected
            The link is down or went down while waiting.
        """
        if self._conn is None or self._writer is None or self._lost is not None:
            raise self._lost if isinstance(self._lost, ArmDisconnected) else ArmDisconnected("not connected")
        seq, data = self._conn.send_request(verb, params)
        waiter = _Waiter(verb)
        self._waiters[seq] = waiter
        if self.on_line:
            self.on_line("send", data.decode().rstrip("\n"))
        try:
            self._writer.write(data)
            await self._writer.drain()
        except (OSError, RuntimeError) as exc:
            await self._teardown(ArmDisconnected(f"connection to arm lost while sending: {exc}"))
            raise ArmDisconnected(str(exc)) from None
        # asyncio.timeout, not wait_for: Python 3.11's wait_for returns the answer and drops a cancellation that
        # arrives in the loop iteration the answer does (a bridge cancelled just as a DONE came in went on building).
        try:
            async with asyncio.timeout(self.ack_timeout):
                first = await asyncio.shield(waiter.ack)
        except TimeoutError:
            raise ArmTimeout(f"no ACK for {seq} {verb} within {self.ack_timeout:g} s") from None
        if first.kind == "ERR":
            raise ArmCommandError(first)
        limit = self.done_timeout if done_timeout is None else done_timeout
        try:
            async with asyncio.timeout(limit):
                final = await asyncio.shield(waiter.done)
        except TimeoutError:
            raise ArmTimeout(f"no DONE for {seq} {verb} within {limit:g} s") from None
        if final.kind == "ERR":
            raise ArmCommandError(final)
        return final

    async def abort(self) -> bool:
        """Send ABORT (even while another request waits). Returns whether the arm stopped a motion."""
        try:
            reply = await self.request(Verb.ABORT, done_timeout=self.ack_timeout)
        except ArmError:
            return False
        return reply.params.get("stopped") == "1"
