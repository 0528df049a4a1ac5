"""``artgrid serve`` start-up: every reason it cannot start is one line on stderr naming the flag or variable to
change, with the exit code of the README's table; list settings take JSON or comma-separated lists; a client-mode
instance started before its router retries until the router is there."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest
from servers import free_port

from service.settings import SettingError, Settings

SERVE = [sys.executable, "-m", "client.cli", "serve"]


def _serve(args: list[str], env: dict[str, str] | None = None, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    base = {k: v for k, v in os.environ.items() if not k.startswith("ARTGRID_")}
    return subprocess.run(SERVE + args, capture_output=True, text=True, timeout=timeout, env={**base, **(env or {})})


def _one_line(r: subprocess.CompletedProcess[str]) -> str:
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("artgrid serve: "), lines[0]
    return lines[0]


@contextmanager
def _occupied(kind: int = socket.SOCK_STREAM) -> Iterator[int]:
    """A loopback port some other program listens on."""
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    if kind == socket.SOCK_STREAM:
        s.listen()
    try:
        yield s.getsockname()[1]
    finally:
        s.close()


def test_bad_settings_name_their_variable_or_flag(tmp_path: Path) -> None:
    data = ["--data-dir", str(tmp_path / "d"), "--no-zenoh"]
    r = _serve(data, {"ARTGRID_PORT": "abc"})
    assert r.returncode == 2 and "ARTGRID_PORT='abc'" in _one_line(r) and "pydantic" not in r.stderr
    r = _serve([*data, "--port", "70000"])
    assert r.returncode == 2 and "--port=70000" in _one_line(r)
    r = _serve([*data, "--port", "abc"])  # argparse's own: usage and the error
    assert r.returncode == 2 and "--port" in r.stderr and "Traceback" not in r.stderr
    r = _serve(["--data-dir", str(tmp_path / "d")], {"ARTGRID_ZENOH_LISTEN": "bogus"})
    assert r.returncode == 2 and "ARTGRID_ZENOH_LISTEN" in _one_line(r)
    r = _serve(["--data-dir", str(tmp_path / "d"), "--zenoh-mode", "client"])
    assert r.returncode == 2 and "--zenoh-connect" in _one_line(r)
    assert not (tmp_path / "d").exists()


def test_list_settings_take_json_or_comma_separated(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ARTGRID_ZENOH_LISTEN", "tcp/0.0.0.0:7447")
    monkeypatch.setenv("ARTGRID_CELLS", "line1-*, line2-a")
    monkeypatch.setenv("ARTGRID_ZENOH_CONNECT", '["tcp/zenoh:7447", "tcp/backup:7447"]')
    s = Settings.from_env_and_args([])
    assert s.zenoh_listen == ["tcp/0.0.0.0:7447"]
    assert s.cells == ["line1-*", "line2-a"]
    assert s.zenoh_connect == ["tcp/zenoh:7447", "tcp/backup:7447"]
    assert Settings.from_env_and_args(["--cells", "x", "--cells", "y"]).cells == ["x", "y"]
    monkeypatch.setenv("ARTGRID_CELLS", '["unclosed"')
    with pytest.raises(SettingError, match="ARTGRID_CELLS"):
        Settings.from_env_and_args([])


def test_ports_in_use_are_one_line_and_exit_4(tmp_path: Path) -> None:
    with _occupied() as busy:
        r = _serve(["--port", str(busy), "--data-dir", str(tmp_path / "a"), "--no-zenoh"])
        assert r.returncode == 4 and f"port {busy}" in (line := _one_line(r)) and "--port" in line
        r = _serve(["--port", str(free_port()), "--data-dir", str(tmp_path / "b"),
                    "--zenoh-listen", f"tcp/127.0.0.1:{busy}"])
        assert r.returncode == 4 and f"port {busy}" in (line := _one_line(r)) and "--zenoh-listen" in line


def test_an_unusable_data_folder_is_one_line_and_exit_4(tmp_path: Path) -> None:
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("x")
    r = _serve(["--port", str(free_port()), "--data-dir", str(not_a_folder), "--no-zenoh"])
    assert r.returncode == 4 and "--data-dir" in _one_line(r)


def test_client_mode_gives_up_on_a_missing_router_after_retry_for(tmp_path: Path) -> None:
    router = f"tcp/127.0.0.1:{free_port()}"
    r = _serve(["--port", str(free_port()), "--data-dir", str(tmp_path / "d"), "--zenoh-mode", "client",
                "--zenoh-connect", router, "--zenoh-retry-for", "1"])
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 3, r.stderr
    assert all("retrying in" in line for line in lines[:-1]) and len(lines) >= 2, r.stderr
    assert router in lines[-1] and "--zenoh-connect" in lines[-1] and "Traceback" not in r.stderr


def test_client_mode_waits_for_a_router_started_after_it(tmp_path: Path) -> None:
    zport, port = free_port(), free_port()
    log = tmp_path / "serve.log"
    env = {k: v for k, v in os.environ.items() if not k.startswith("ARTGRID_")}
    with log.open("wb") as out:
        service = subprocess.Popen(
            [*SERVE, "--port", str(port), "--data-dir", str(tmp_path / "d"), "--zenoh-mode", "client",
             "--zenoh-connect", f"tcp/127.0.0.1:{zport}"], stdout=out, stderr=subprocess.STDOUT, env=env,
        )
    router: subprocess.Popen[str] | None = None
    try:
        deadline = time.monotonic() + 60
        while log.read_text().count("retrying in") < 2:
            assert service.poll() is None, log.read_text()
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.1)
        router = subprocess.Popen(
            [sys.executable, "-m", "client.cli", "router", "--listen", f"tcp/127.0.0.1:{zport}"],
            stdout=subprocess.PIPE, text=True,
        )
        assert router.stdout is not None and router.stdout.readline().strip() == "ready"
        ready = False
        while not ready and time.monotonic() < deadline + 60:
            assert service.poll() is None, log.read_text()
            try:
                ready = httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=2).status_code == 200
            except httpx.TransportError:
                time.sleep(0.2)
        assert ready, log.read_text()
        assert "Traceback" not in log.read_text()
    finally:
        service.terminate()
        service.wait(30)
        if router is not None:
            router.terminate()
            router.wait(30)
            if router.stdout is not None:
                router.stdout.close()
    assert service.returncode == 0, log.read_text()
