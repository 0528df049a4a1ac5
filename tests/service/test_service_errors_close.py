"""After a 500 the connection is closed and the reply says so: the client's next call opens a fresh one."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import uvicorn

from service.api.app import create_app
from service.settings import Settings


@pytest.fixture
def failing_server(tmp_path: Path) -> Iterator[str]:
    """The real application on a real socket, with one extra route whose handler fails unexpectedly."""
    app = create_app(Settings(data_dir=tmp_path / "data", zenoh_enabled=False))

    @app.get("/fails")
    async def fails() -> None:
        raise RuntimeError("an unexpected failure")

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, log_level="critical", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=30)
        sock.close()


def test_a_500_closes_its_connection_and_says_so(failing_server: str) -> None:
    with httpx.Client(base_url=failing_server, timeout=10) as c:
        for _ in range(3):
            r = c.get("/fails")
            assert r.status_code == 500 and r.json()["error"] == "internal"
            assert r.headers.get("connection") == "close"
            assert "Traceback" not in r.text and "unexpected failure" not in r.text
            # The same client, the very next call: a fresh connection, never a reset one.
            assert c.get("/healthz").status_code == 200
