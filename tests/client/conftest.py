"""A real ARTgrid server for the client tests: ``artgrid serve`` as a subprocess on a free loopback port.

One token-protected server serves the whole session; tests keep apart by using their own cell names.
"""

from __future__ import annotations

import asyncio
import itertools
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from client import ARTgridClient, AsyncARTgridClient

ARTGRID = str(Path(sys.executable).with_name("artgrid"))
TOKEN = "client-test-token"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@dataclass
class Server:
    """One ``artgrid serve`` subprocess."""

    port: int
    data_dir: Path
    token_file: Path | None
    log: Path
    process: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> None:
        cmd = [ARTGRID, "serve", "--host", "127.0.0.1", "--port", str(self.port)]
        cmd += ["--data-dir", str(self.data_dir), "--no-zenoh"]
        if self.token_file is not None:
            cmd += ["--token-file", str(self.token_file)]
        env = {k: v for k, v in os.environ.items() if not k.startswith("ARTGRID_")}
        with self.log.open("ab") as log:
            self.process = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)

    def wait_ready(self, limit: float = 90.0) -> None:
        assert self.process is not None
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"artgrid serve exited with {self.process.returncode}:\n{self.log.read_text()}")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1.0).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        raise RuntimeError(f"artgrid serve did not answer /healthz within {limit} s:\n{self.log.read_text()}")

    def stop(self) -> None:
        if self.process is None or self.process.poll() is not None:
            return
        self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


def make_server(tmp: Path, token: str | None = TOKEN, port: int | None = None) -> Server:
    tmp.mkdir(parents=True, exist_ok=True)
    token_file = None
    if token is not None:
        token_file = tmp / "token"
        token_file.write_text(token + "\n")
    return Server(port or free_port(), tmp / "data", token_file, tmp / "server.log")


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    srv = make_server(tmp_path_factory.mktemp("artgrid-server"))
    srv.start()
    try:
        srv.wait_ready()
        yield srv
    finally:
        srv.stop()


@pytest.fixture()
def art(server: Server) -> Iterator[ARTgridClient]:
    with ARTgridClient(server.url, token=TOKEN, retries=0) as client:
        yield client


_names = itertools.count()


@pytest.fixture()
def cell(request: pytest.FixtureRequest) -> str:
    """A cell name no other test uses."""
    stem = "".join(c if c.isalnum() else "-" for c in request.node.name)[:40].strip("-")
    return f"{stem}-{next(_names)}"


@pytest.fixture()
def server_factory(tmp_path: Path) -> Iterator[Callable[..., Server]]:
    """Make extra servers (own data dir, optional fixed port and token); all are stopped after the test."""
    made: list[Server] = []

    def make(name: str = "extra", token: str | None = TOKEN, port: int | None = None) -> Server:
        srv = make_server(tmp_path / name, token=token, port=port)
        made.append(srv)
        return srv

    yield make
    for srv in made:
        srv.stop()


@pytest.fixture(scope="session")
def render_png() -> Callable[..., bytes]:
    """``render_png(objects, seed=0)``: a synthetic camera PNG of a scene, drawn by the service's own renderer
    so that its detection finds the objects."""
    from service.perception.camera import render_image
    from service.perception.imageio import encode_image

    def render(objects: list[tuple[str, float, float, float]], seed: int = 0) -> bytes:
        return encode_image(render_image(objects, 400, 400, seed=seed), "png")

    return render


class _Blocking:
    """Runs an :class:`AsyncARTgridClient` on its own event loop behind blocking calls, so one scenario
    exercises both clients (every coroutine really goes through the async client's own ``_send``)."""

    def __init__(self, client: AsyncARTgridClient) -> None:
        self._client = client
        self._loop = asyncio.new_event_loop()

    def __getattr__(self, name: str) -> Any:
        method = getattr(self._client, name)

        def call(*args: Any, **kwargs: Any) -> Any:
            return self._loop.run_until_complete(method(*args, **kwargs))

        return call

    def close(self) -> None:
        self._loop.run_until_complete(self._client.aclose())
        self._loop.close()


@pytest.fixture(params=["sync", "async"])
def any_client(request: pytest.FixtureRequest, server: Server) -> Iterator[Any]:
    """The sync client, then the async one, with the same blocking call style."""
    if request.param == "sync":
        with ARTgridClient(server.url, token=TOKEN, retries=0) as art:
            yield art
    else:
        blocking = _Blocking(AsyncARTgridClient(server.url, token=TOKEN, retries=0))
        try:
            yield blocking
        finally:
            blocking.close()
