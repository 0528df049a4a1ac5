"""Fixtures of the Zenoh endpoint tests: a real service process, an in-process hub + bus, raw Zenoh sessions."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Coroutine, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import httpx
import pytest
import zenoh

T = TypeVar("T")

SCENE = [
    {"type": "beam", "x": 100.0, "y": 110.0, "rotation": 0.0},
    {"type": "cube", "x": 90.0, "y": 90.0, "rotation": 0.0},
    {"type": "cube", "x": 110.0, "y": 90.0, "rotation": 0.0},
]
OTHER_SCENE = [
    {"type": "cylinder", "x": 60.0, "y": 60.0, "rotation": 0.0},
    {"type": "prism", "x": 140.0, "y": 150.0, "rotation": 30.0},
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def peer_session(connect: str) -> zenoh.Session:
    """A raw Zenoh session in client mode, as a third-party tool (``zenoh subscribe``) would open."""
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([connect]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


def wait_for(predicate: Any, timeout: float = 30.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


@dataclass
class Service:
    """An ``artgrid serve`` subprocess with REST on ``url`` and Zenoh on ``endpoint``."""

    proc: subprocess.Popen[bytes]
    url: str
    endpoint: str
    data_dir: Path
    log: Path

    def stop(self, timeout: float = 15.0) -> float:
        """SIGTERM, wait; return seconds until exit (SIGKILL and fail if it hangs past ``timeout``)."""
        t0 = time.monotonic()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                raise AssertionError(f"service did not exit within {timeout} s of SIGTERM") from None
        return time.monotonic() - t0


def start_service(tmp: Path, *extra: str) -> Service:
    port, zport = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    data_dir = tmp / "data"
    log = tmp / "service.log"
    cmd = [
        sys.executable, "-m", "client.cli", "serve", "--port", str(port), "--data-dir", str(data_dir),
        "--zenoh-listen", endpoint, "--log-level", "warning", *extra,
    ]  # fmt: skip
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
    svc = Service(proc, f"http://127.0.0.1:{port}", endpoint, data_dir, log)

    def ready() -> bool:
        if proc.poll() is not None:
            raise AssertionError(f"service exited with {proc.returncode}:\n{log.read_text(errors='replace')}")
        try:
            return httpx.get(f"{svc.url}/readyz", timeout=1.0).status_code == 200
        except httpx.HTTPError:
            return False

    try:
        wait_for(ready, 60.0, "the service to be ready")
    except BaseException:
        svc.stop()
        raise
    return svc


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Service]:
    """One service for a module's tests; each test uses its own cell names."""
    pytest.importorskip("service.api.app", reason="the REST app is not there yet")
    svc = start_service(tmp_path_factory.mktemp("svc"), "--max-body-bytes", "65536")
    try:
        yield svc
    finally:
        svc.stop()


@pytest.fixture
def raw(service: Service) -> Iterator[zenoh.Session]:
    """A raw client-mode session to the service."""
    session = peer_session(service.endpoint)
    try:
        yield session
    finally:
        session.close()


class Kit:
    """The helpers above, handed to tests as the ``kit`` fixture (test modules cannot import conftest)."""

    SCENE = SCENE
    OTHER_SCENE = OTHER_SCENE
    Service = Service
    free_port = staticmethod(free_port)
    peer_session = staticmethod(peer_session)
    wait_for = staticmethod(wait_for)
    start_service = staticmethod(start_service)


@pytest.fixture(scope="session")
def kit() -> Kit:
    return Kit()


class LoopThread:
    """An asyncio loop on its own thread, as uvicorn runs the service's loop."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, name="test-loop", daemon=True)
        self.thread.start()

    def run(self, coro: Coroutine[Any, Any, T], timeout: float = 60.0) -> T:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def stop(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(10)
        self.loop.close()


@pytest.fixture
def loop_thread() -> Iterator[LoopThread]:
    lt = LoopThread()
    try:
        yield lt
    finally:
        lt.stop()
