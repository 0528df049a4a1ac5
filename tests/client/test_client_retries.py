"""Retries happen only where they are safe: reads and recognize are retried, learning is sent exactly once.

Faults are real: a server that is not up yet, and a loopback TCP relay in front of the real server that passes
the request through but drops the reply (so the server has acted on it and the client never hears back).
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from client import ARTgridClient, AsyncARTgridClient, ConnectionFailed

TOKEN = "client-test-token"
TOWER = [("beam", 100, 120, 0), ("cube", 100, 100, 0), ("cube", 100, 80, 0)]


class ReplyDroppingRelay:
    """Relays TCP connections to ``upstream``; the first ``drop`` connections lose their reply.

    A dropped connection forwards the request, waits until the server has begun to answer (so it has acted:
    the service replies only after a learning event is committed), then closes the client side.
    """

    def __init__(self, upstream: int, drop: int) -> None:
        self.upstream = upstream
        self.drop = drop
        self.connections = 0
        self._lock = threading.Lock()
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.port: int = self._listener.getsockname()[1]
        self._closed = False
        threading.Thread(target=self._accept, daemon=True).start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def _accept(self) -> None:
        while not self._closed:
            try:
                conn, _ = self._listener.accept()
            except OSError:
                return
            with self._lock:
                index = self.connections
                self.connections += 1
            threading.Thread(target=self._serve, args=(conn, index < self.drop), daemon=True).start()

    @staticmethod
    def _pump(src: socket.socket, dst: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while chunk := src.recv(65536):
                dst.sendall(chunk)
        with contextlib.suppress(OSError):
            dst.shutdown(socket.SHUT_WR)

    def _serve(self, conn: socket.socket, drop: bool) -> None:
        up = socket.create_connection(("127.0.0.1", self.upstream))
        forward = threading.Thread(target=self._pump, args=(conn, up), daemon=True)
        forward.start()
        try:
            if drop:
                with contextlib.suppress(OSError):
                    up.recv(1)  # the server's answer has begun
            else:
                self._pump(up, conn)
        finally:
            # shutdown, unlike close, takes effect at once even while the other thread sits in recv().
            for s in (conn, up):
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)
            forward.join()
            conn.close()
            up.close()

    def close(self) -> None:
        self._closed = True
        with contextlib.suppress(OSError):
            self._listener.shutdown(socket.SHUT_RDWR)
        self._listener.close()


@pytest.fixture()
def relay(server: Any) -> Iterator[Callable[[int], ReplyDroppingRelay]]:
    made: list[ReplyDroppingRelay] = []

    def make(drop: int) -> ReplyDroppingRelay:
        r = ReplyDroppingRelay(server.port, drop)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def _observations(server: Any, cell: str) -> int:
    with ARTgridClient(server.url, token=TOKEN, retries=0) as art:
        return art.cell(cell).observations


def test_a_learn_whose_reply_is_lost_is_not_sent_again(server: Any, cell: str, relay: Any) -> None:
    with ARTgridClient(server.url, token=TOKEN) as art:
        art.learn(TOWER, cell=cell)
    proxy = relay(drop=1)
    with ARTgridClient(proxy.url, token=TOKEN, retries=5, backoff=0.05) as art, pytest.raises(ConnectionFailed) as lost:
        art.learn(TOWER, cell=cell)
    assert lost.value.attempts == 1 and lost.value.sent
    assert type(lost.value) is ConnectionFailed  # the dropped connection was seen, not waited out to a timeout
    assert proxy.connections == 1
    # The server learned it once: the lost reply did not turn into a second learning event.
    assert _observations(server, cell) == 2


def test_async_learn_is_not_sent_again_either(server: Any, cell: str, relay: Any) -> None:
    with ARTgridClient(server.url, token=TOKEN) as art:
        art.learn(TOWER, cell=cell)
    proxy = relay(drop=1)

    async def attempt() -> ConnectionFailed:
        async with AsyncARTgridClient(proxy.url, token=TOKEN, retries=5, backoff=0.05) as art:
            try:
                await art.learn(TOWER, cell=cell)
            except ConnectionFailed as exc:
                return exc
        raise AssertionError("the learn should have failed")

    failure = asyncio.run(attempt())
    assert failure.attempts == 1
    assert proxy.connections == 1
    assert _observations(server, cell) == 2


@pytest.mark.parametrize("kind", ["sync", "async"])
def test_a_recognize_whose_reply_is_lost_is_retried(server: Any, cell: str, relay: Any, kind: str) -> None:
    with ARTgridClient(server.url, token=TOKEN) as art:
        art.learn(TOWER, cell=cell)
    proxy = relay(drop=2)
    if kind == "sync":
        with ARTgridClient(proxy.url, token=TOKEN, retries=3, backoff=0.05) as art:
            reply = art.recognize(TOWER, cell=cell)
    else:

        async def go() -> Any:
            async with AsyncARTgridClient(proxy.url, token=TOKEN, retries=3, backoff=0.05) as art:
                return await art.recognize(TOWER, cell=cell)

        reply = asyncio.run(go())
    assert reply.recognized
    assert proxy.connections == 3  # two lost replies, then the answer
    assert _observations(server, cell) == 1


def test_reads_give_up_after_their_retries(server: Any, cell: str, relay: Any) -> None:
    proxy = relay(drop=10)
    with ARTgridClient(proxy.url, token=TOKEN, retries=2, backoff=0.01) as art, pytest.raises(ConnectionFailed) as gone:
        art.cells()
    assert gone.value.attempts == 3
    assert proxy.connections == 3


def test_recognize_waits_for_a_server_that_is_starting(server_factory: Any, cell: str) -> None:
    # A first server learns a structure and stops; a second one on the same memory comes up only after the
    # client has begun to call.
    first = server_factory("memory")
    first.start()
    first.wait_ready()
    with ARTgridClient(first.url, token=TOKEN) as art:
        art.learn(TOWER, cell=cell)
    first.stop()

    second = server_factory("memory")  # same folder, same data dir, a new port
    result: dict[str, Any] = {}
    started = threading.Event()

    def call() -> None:
        with ARTgridClient(second.url, token=TOKEN, retries=60, backoff=0.2, max_backoff=1.0) as art:
            started.set()
            try:
                result["reply"] = art.recognize(TOWER, cell=cell)
            except Exception as exc:  # reported by the assertion below
                result["error"] = exc

    waiter = threading.Thread(target=call)
    waiter.start()
    started.wait()
    # Meanwhile a learn fails at once: it is not retried, and nothing was sent.
    with ARTgridClient(second.url, token=TOKEN, retries=60) as art, pytest.raises(ConnectionFailed) as down:
        art.learn(TOWER, cell=cell)
    assert down.value.attempts == 1 and not down.value.sent

    second.start()
    second.wait_ready()
    waiter.join()
    assert "error" not in result, result.get("error")
    assert result["reply"].recognized
    # Only the first server's learning event exists: the failed learn was never delivered later.
    with ARTgridClient(second.url, token=TOKEN) as art:
        assert art.cell(cell).observations == 1
