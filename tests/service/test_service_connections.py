"""Slow and numerous sockets cannot take the service offline: header and body deadlines, connection caps."""

from __future__ import annotations

import socket
import time

import httpx

from service.api.server import LINGER_SECONDS

from .conftest import SCENES, Spawner, memory_of

ATTACKER = "127.0.0.3"  # any 127/8 address is this host: the attacker's sockets come from another address


def _half_sent(port: int, n: int) -> list[socket.socket]:
    out = []
    for _ in range(n):
        s = socket.socket()
        s.bind((ATTACKER, 0))
        s.connect(("127.0.0.1", port))
        s.sendall(b"POST /observe HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: appl")
        out.append(s)
    return out


def _closed_by_server(s: socket.socket, within: float) -> bool:
    s.settimeout(within)
    try:
        return s.recv(1024) == b""
    except ConnectionResetError:
        return True
    except TimeoutError:
        return False


def _head(s: socket.socket) -> bytes:
    """What the server sent on ``s`` up to the end of its reply's headers (and whatever came with them)."""
    reply = b""
    while b"\r\n\r\n" not in reply:
        chunk = s.recv(4096)
        assert chunk, "closed without an answer"
        reply += chunk
    return reply


def _answered_while_sending(port: int, request: bytes, status: bytes, more: bytes) -> bytes:
    """Send ``request``, read its answer's head (status ``status``), send ``more`` as a client still sending does,
    then read to the end of the stream (a reset raises): the whole answer."""
    with socket.create_connection(("127.0.0.1", port)) as s:
        s.settimeout(30)
        s.sendall(request)
        reply = _head(s)
        assert reply.startswith(b"HTTP/1.1 " + status), reply[:200]
        s.sendall(more)
        while chunk := s.recv(4096):
            reply += chunk
        return reply


def test_slow_and_numerous_sockets_are_bounded(spawn: Spawner) -> None:
    s = spawn("--header-timeout", "2", "--body-timeout", "2", "--max-client-connections", "16",
              "--max-connections", "64")
    with s.client() as c:
        assert c.post("/observe", json={"cell": "k", "objects": SCENES["arch"]}).status_code == 200
        before = memory_of(c, "k")
    socks = _half_sent(s.port, 100)
    try:
        # One client address holds at most 16: the rest were closed at once, and others are still served.
        local = httpx.Client(base_url=s.url, transport=httpx.HTTPTransport(local_address="127.0.0.1"), timeout=10)
        with local:
            assert local.get("/healthz").status_code == 200
        refused = [x for x in socks if _closed_by_server(x, 0.5)]
        assert len(refused) >= 100 - 16, len(refused)
        # The ones accepted never finish their headers: the header deadline closes them.
        held = [x for x in socks if x not in refused]
        assert all(_closed_by_server(x, 30) for x in held)
    finally:
        for x in socks:
            x.close()
    # A body trickled slower than the body deadline is answered 408 and changes nothing.
    with socket.create_connection(("127.0.0.1", s.port)) as slow:
        slow.sendall(b"POST /observe HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                     b"Content-Length: 1000\r\n\r\n{\"cell\": \"k\",")
        slow.settimeout(30)
        reply = _head(slow)
        assert reply.startswith(b"HTTP/1.1 408"), reply[:200]
        assert b"connection: close" in reply.lower()
    with s.client() as c:
        assert memory_of(c, "k") == before
    time.sleep(0.2)
    log = s.log()
    assert log.count("refusing new connections") == 1, log[-3000:]
    assert "Traceback" not in log, log[-3000:]


def test_overlong_headers_are_refused_and_the_connection_closed(server) -> None:  # type: ignore[no-untyped-def]
    # 20 KiB of headers in slices (not one packet), then no end of the headers: refused before they end.
    with socket.create_connection(("127.0.0.1", server.port)) as s:
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        for k in range(20):
            s.sendall(b"X-Filler-%d: " % k + b"a" * 1000 + b"\r\n")
        s.settimeout(30)
        reply = b""
        while True:
            chunk = s.recv(4096)
            if not chunk:
                break
            reply += chunk
        assert reply.startswith(b"HTTP/1.1 400"), reply[:200]
    # A client still sending when the 400 comes (its slices cross the answer on the wire) reads the whole answer
    # and then the end of the stream, not a reset that can throw the answer away unread.
    reply = _answered_while_sending(server.port, b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Filler: "
                                    + b"a" * 17000, b"400", b"a" * 4000)
    assert reply.endswith(b"Invalid HTTP request received."), reply[-200:]
    # So does a request the parser refuses (here its request line) with more of it on the way.
    reply = _answered_while_sending(server.port, b"GET /healthz HTTP/1.1 and more\r\n", b"400",
                                    b"Host: 127.0.0.1\r\n" * 100)
    assert reply.endswith(b"Invalid HTTP request received."), reply[-200:]
    # What a refused client may still send is bounded, by bytes and by time: its sends then fail.
    for size, pause in ((4096, 0.0), (1, 0.2)):
        with socket.create_connection(("127.0.0.1", server.port)) as s:
            s.sendall(b"\x00 / HTTP/1.1\r\n\r\n")
            assert _head(s).startswith(b"HTTP/1.1 400")
            start = time.monotonic()
            try:
                while time.monotonic() - start < 30:
                    s.sendall(b"a" * size)
                    time.sleep(pause)
                raise AssertionError(f"still accepting {size}-byte sends after 30 s")
            except (BrokenPipeError, ConnectionResetError):
                pass
            # A trickle is closed by the time bound, a flood by the byte bound well before it (1 MiB: milliseconds).
            took = time.monotonic() - start
            assert took >= LINGER_SECONDS if pause else took < LINGER_SECONDS, (size, pause, took)
    # Headers just under the bound are served, on a connection that stays open for the next request.
    with socket.create_connection(("127.0.0.1", server.port)) as s:
        s.settimeout(30)
        for _ in range(2):
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Filler: " + b"a" * 15000 + b"\r\n\r\n")
            reply = _head(s)
            assert reply.startswith(b"HTTP/1.1 200"), reply[:200]
            head, _, rest = reply.partition(b"\r\n\r\n")
            length = int(next(v for k, _, v in (h.partition(b":") for h in head.split(b"\r\n")[1:])
                              if k.lower() == b"content-length"))
            while len(rest) < length:
                rest += s.recv(4096)
    with server.client() as c:
        assert c.get("/healthz").status_code == 200


def test_an_answer_before_the_body_is_read_whole_is_not_lost_to_a_reset(server) -> None:  # type: ignore[no-untyped-def]
    # A declared body over the limit is answered 413 at once, while the client is still uploading it: the client
    # reads the whole answer (the limit named) and then the end of the stream, and is never reset.
    reply = _answered_while_sending(server.port, b"POST /observe HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: "
                                    b"application/json\r\nContent-Length: 500000000\r\n\r\n" + b"x" * 1000, b"413",
                                    b"x" * 100_000)
    body = reply.partition(b"\r\n\r\n")[2]
    assert b'"payload_too_large"' in body and b"limit" in body, body[:300]
    # A request read whole is closed at once when its answer says so: no lingering on a complete request.
    with socket.create_connection(("127.0.0.1", server.port)) as s:
        s.settimeout(30)
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        start = time.monotonic()
        reply = b""
        while chunk := s.recv(4096):
            reply += chunk
        assert reply.startswith(b"HTTP/1.1 200"), reply[:200]
        assert time.monotonic() - start < LINGER_SECONDS, "a complete request's connection lingered"
    with server.client() as c:
        assert c.get("/healthz").status_code == 200
