"""Fixtures of the service tests: a real ``artgrid serve`` subprocess on a free loopback port."""

from __future__ import annotations

import os
import resource
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Server:
    """A running service process."""

    data_dir: Path
    port: int
    proc: subprocess.Popen[bytes]
    log_path: Path | None = None
    extra: list[str] = field(default_factory=list)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path else ""

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def client(self, token: str | None = None, timeout: float = 30.0) -> httpx.Client:
        headers = {"authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=timeout)

    def stop(self, sig: int = signal.SIGTERM) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        return int(self.proc.returncode)

    def kill(self) -> None:
        """SIGKILL: no shutdown code runs."""
        self.stop(signal.SIGKILL)


def _limit_address_space(limit: int) -> Callable[[], None]:
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    return apply


def peak_rss(server: Server) -> int:
    """The server process's peak resident memory so far, in bytes (``VmHWM``)."""
    for line in Path(f"/proc/{server.proc.pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmHWM in /proc status")


def start_server(
    data_dir: Path,
    *args: str,
    env: dict[str, str] | None = None,
    port: int | None = None,
    wait: bool = True,
    address_space: int | None = None,
    until_log: str | None = None,
    limit: float = 60.0,
) -> Server:
    """Start ``artgrid serve`` with Zenoh off; wait until /readyz answers 200 (or, with ``until_log``, until its
    log holds that text, for an instance that waits before it serves).

    The port is the OS's choice unless ``port`` is given; when another process took it in the meantime (the
    server exits naming the port in use), it starts again on a fresh one. ``address_space`` (bytes) runs the server
    under that ``RLIMIT_AS``, so a memory regression fails the test instead of taking the machine down.
    """
    for attempt in range(5):
        server = _launch(data_dir, args, env, port or free_port(), address_space)
        if not wait:
            return server
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:
            if server.proc.poll() is not None:
                break
            if until_log is not None:
                if until_log in server.log():
                    return server
            else:
                try:
                    if httpx.get(f"{server.url}/readyz", timeout=1.0).status_code == 200:
                        return server
                except httpx.HTTPError:
                    pass
            time.sleep(0.05)
        else:
            server.stop(signal.SIGKILL)
            raise RuntimeError(f"server did not become ready: {server.log()}")
        if port is None and f"port {server.port} on 127.0.0.1 is in use" in server.log() and attempt < 4:
            continue  # lost the race for the port
        raise RuntimeError(f"server exited with {server.proc.returncode}: {server.log()}")
    raise AssertionError("unreachable")


def _launch(
    data_dir: Path, args: tuple[str, ...], env: dict[str, str] | None, port: int, address_space: int | None
) -> Server:
    full_env = {k: v for k, v in os.environ.items() if not k.startswith("ARTGRID_")}
    full_env["ARTGRID_ZENOH_ENABLED"] = "false"
    full_env.update(env or {})
    cmd = [sys.executable, "-m", "client.cli", "serve", "--port", str(port), "--data-dir", str(data_dir),
           "--log-level", "warning", *args]  # fmt: skip
    data_dir.parent.mkdir(parents=True, exist_ok=True)
    log_path = data_dir.parent / f"server-{port}.log"
    with open(log_path, "ab") as log:
        proc = subprocess.Popen(
            cmd, env=full_env, stdout=subprocess.DEVNULL, stderr=log,
            preexec_fn=None if address_space is None else _limit_address_space(address_space),
        )  # fmt: skip
    return Server(data_dir, port, proc, log_path)


@pytest.fixture
def server(tmp_path: Path) -> Iterator[Server]:
    s = start_server(tmp_path / "data")
    try:
        yield s
    finally:
        s.stop()


SCENES: dict[str, list[dict[str, object]]] = {
    "arch": [
        {"type": "cube", "x": 80.0, "y": 110.0},
        {"type": "cube", "x": 120.0, "y": 110.0},
        {"type": "beam", "x": 100.0, "y": 90.0},
    ],
    "tower": [
        {"type": "cylinder", "x": 100.0, "y": 130.0},
        {"type": "cube", "x": 100.0, "y": 110.0},
        {"type": "cube", "x": 100.0, "y": 90.0},
        {"type": "prism", "x": 100.0, "y": 68.0},
    ],
    "row": [
        {"type": "beam", "x": 40.0, "y": 100.0},
        {"type": "beam", "x": 82.0, "y": 100.0},
        {"type": "beam", "x": 124.0, "y": 100.0},
        {"type": "beam", "x": 166.0, "y": 100.0},
    ],
}


def shifted(scene: list[dict[str, object]], dx: float, dy: float) -> list[dict[str, object]]:
    return [{**o, "x": float(o["x"]) + dx, "y": float(o["y"]) + dy} for o in scene]  # type: ignore[arg-type]


class Spawner:
    """Starts servers for one test and stops whatever is still running at its end."""

    def __init__(self, tmp_path: Path) -> None:
        self.tmp_path = tmp_path
        self.servers: list[Server] = []

    def __call__(self, *args: str, data_dir: Path | None = None, **kw: object) -> Server:
        s = start_server(data_dir or self.tmp_path / "data", *args, **kw)  # type: ignore[arg-type]
        self.servers.append(s)
        return s

    def close(self) -> None:
        for s in self.servers:
            s.stop(signal.SIGKILL)


@pytest.fixture
def spawn(tmp_path: Path) -> Iterator[Spawner]:
    sp = Spawner(tmp_path)
    try:
        yield sp
    finally:
        sp.close()


@pytest.fixture
def scenes() -> dict[str, list[dict[str, object]]]:
    return SCENES


@pytest.fixture(scope="module")
def module_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """One throwaway server for a whole test module."""
    s = start_server(tmp_path_factory.mktemp("module") / "data", "--max-body-bytes", "2000000")
    try:
        yield s
    finally:
        s.stop(signal.SIGKILL)


def memory_of(client: httpx.Client, cell: str) -> tuple[dict[str, object], dict[str, object]]:
    """A cell's whole memory as comparable values: the export's arrays (as bytes) and JSON, minus its timestamp.

    Two exports of an unchanged memory differ only in ``exported_at`` and the zip's member times.
    """
    from service.store import decode

    r = client.get(f"/cells/{cell}/export")
    assert r.status_code == 200, r.text
    snap = decode(r.content)
    state = {k: (v.dtype.str, v.shape, v.tobytes()) if hasattr(v, "tobytes") else v for k, v in snap.state.items()}
    extra = {k: v for k, v in snap.extra.items() if k != "exported_at"}
    return state, extra
