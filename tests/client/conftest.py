"""A real ARTgrid server for the client tests: ``artgrid serve`` as a subprocess on a free loopback port.

One token-protected server serves the whole session; tests keep apart by using their own cell names.
"""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from servers import ServiceProcess as Server
from servers import free_port

from client import ARTgridClient, AsyncARTgridClient

TOKEN = "client-test-token"


def make_server(tmp: Path, token: str | None = TOKEN, port: int | None = None) -> Server:
    tmp.mkdir(parents=True, exist_ok=True)
    args: tuple[str, ...] = ()
    if token is not None:
        (tmp / "token").write_text(token + "\n")
        args = ("--token-file", str(tmp / "token"))
    return Server(data_dir=tmp / "data", log=tmp / "server.log", port=port or free_port(), extra_args=args)


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with make_server(tmp_path_factory.mktemp("artgrid-server")).running() as srv:
        yield srv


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
