"""The README's exit-code table, command by command: each command is run into each code the table gives it, and
the table lists exactly the commands tested here for each code (0 and 2 for every command there is)."""

from __future__ import annotations

import importlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import pytest
from servers import ServiceProcess, free_port

from client.cli import COMMANDS

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
CLIENT = ("observe", "learn", "recognize", "demonstrate", "categories", "cells", "create-cell", "delete-cell",
          "export", "import")
TOKEN = "exit-code-token"
TOWER = [{"type": "beam", "x": 100, "y": 120}, {"type": "cube", "x": 100, "y": 100}]
ORDER = {
    "cell": "c", "order_id": "o-1",
    "assembly_sequence": [{"step": 1, "mto_index": 0, "type": 100, "x": 100, "y": 100, "rotation": 0,
                           "x_obs": 100, "y_obs": 100}],
    "parts": [{"type": "cube", "x": 170, "y": 20, "rotation": 0}],
}


def _readme_codes() -> dict[int, set[str]]:
    section = README.split("## Command-line conventions", 1)[1].split("\n## ", 1)[0]
    out: dict[int, set[str]] = {}
    for code, who in re.findall(r"^\| (\d+) \| .+? \| (.+?) \|$", section, flags=re.M):
        names = set(re.findall(r"`([a-z-]+)`", who))
        if "every command" in who:
            names |= set(COMMANDS)
        if "the client commands" in who:
            names |= set(CLIENT)
        out[int(code)] = names
    return out


def _call(name: str, argv: list[str]) -> int:
    module, _, attr = COMMANDS[name][0].partition(":")
    try:
        return int(getattr(importlib.import_module(module), attr)(argv))
    except SystemExit as exc:  # a command that leaves argparse's own exit alone
        return int(exc.code) if isinstance(exc.code, int) else 2


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("inputs")
    files = {"tower.json": json.dumps(TOWER), "order.json": json.dumps(ORDER), "snapshot.npz": "not a snapshot"}
    for name, text in files.items():
        (d / name).write_text(text)
    (d / "a-file").write_text("x")
    return {name: d / name for name in [*files, "a-file"]} | {"dir": d}


def _client_argv(name: str, files: dict[str, Path]) -> list[str]:
    """Arguments a client command accepts as valid, so that only the service decides the outcome."""
    return {
        "observe": [str(files["tower.json"])], "learn": [str(files["tower.json"])],
        "recognize": [str(files["tower.json"])], "demonstrate": [str(files["tower.json"])],
        "categories": [], "cells": [], "create-cell": ["--cell", "x"], "delete-cell": ["--cell", "x"],
        "export": [str(files["dir"] / "out.npz")], "import": ["--cell", "x", str(files["snapshot.npz"])],
    }[name]


#: What the tests below run each command into; the README's table must say exactly this.
TESTED: dict[int, set[str]] = {
    0: set(COMMANDS),
    1: {*CLIENT, "replay", "bridge", "demo"},
    2: set(COMMANDS),
    3: {*CLIENT, "serve", "bridge"},
    4: {"serve", "sim-arm", "router", "replay"},
    130: set(CLIENT),
}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_0_help_is_success(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert _call(name, ["--help"]) == 0
    assert capsys.readouterr().out.startswith("usage: artgrid")


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_2_an_unknown_option_is_usage(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert _call(name, ["--no-such-option"]) == 2
    assert "error:" in capsys.readouterr().err


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServiceProcess]:
    """A service that wants the token even for reads: a request without it is refused (401)."""
    d = tmp_path_factory.mktemp("guarded")
    (d / "token").write_text(TOKEN)
    server = ServiceProcess(d / "data", d / "log", extra_args=("--protect-reads", "--token-file", str(d / "token")))
    with server.running():
        yield server


@pytest.mark.parametrize("name", CLIENT)
def test_1_the_service_refuses(name: str, guarded: ServiceProcess, inputs: dict[str, Path],
                               monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("ARTGRID_API_TOKEN", raising=False)
    monkeypatch.delenv("ARTGRID_TOKEN_FILE", raising=False)
    assert _call(name, [*_client_argv(name, inputs), "--url", guarded.url]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "401" in err[0], err


@pytest.mark.parametrize("name", CLIENT)
def test_3_the_service_is_unreachable(name: str, inputs: dict[str, Path], monkeypatch: pytest.MonkeyPatch,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    url = f"http://127.0.0.1:{free_port()}"
    assert _call(name, [*_client_argv(name, inputs), "--url", url, "--timeout", "2", "--token", "t"]) == 3
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


#: ``python -m client.cli`` with Ctrl-C handled as Python handles it in a terminal, also where the suite itself was
#: started with SIGINT ignored (a background job of a non-interactive shell), which its children would inherit.
_WITH_CTRL_C = ("import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
                "sys.argv = sys.argv[1:]; runpy.run_module('client.cli', run_name='__main__', alter_sys=True)")


def test_130_ctrl_c_interrupts_every_client_command(inputs: dict[str, Path]) -> None:
    """Each client command waits on a service that accepts the connection and never answers; SIGINT stops it.

    Every command has a silent listener of its own, so the signal goes to each only once its own connection is
    there (it is then waiting for a reply), however slowly the commands start on a loaded machine.
    """
    env = {k: v for k, v in os.environ.items() if not k.startswith("ARTGRID_")}
    silent = [socket.socket() for _ in CLIENT]
    procs: list[subprocess.Popen[str]] = []
    held: list[socket.socket] = []
    try:
        for sock in silent:
            sock.bind(("127.0.0.1", 0))
            sock.listen(8)
            sock.settimeout(120)
        for name, sock in zip(CLIENT, silent, strict=True):
            url = f"http://127.0.0.1:{sock.getsockname()[1]}"
            argv = ["artgrid", name, *_client_argv(name, inputs), "--url", url, "--token", "t"]
            procs.append(subprocess.Popen([sys.executable, "-c", _WITH_CTRL_C, *argv], stdout=subprocess.DEVNULL,
                                          stderr=subprocess.PIPE, text=True, env=env))
        for sock in silent:  # each command's own connection: it is now waiting for a reply
            held.append(sock.accept()[0])
        for p in procs:
            p.send_signal(signal.SIGINT)
        for name, p in zip(CLIENT, procs, strict=True):
            _, err = p.communicate(timeout=60)
            assert p.returncode == 130, (name, err)
            assert err.strip().endswith("interrupted") and "Traceback" not in err, (name, err)
    finally:
        for conn in [*held, *silent]:
            conn.close()
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.communicate()  # closes its pipe, whichever way the test ends


def test_1_replay_bridge_and_demo_on_unusable_inputs(inputs: dict[str, Path], tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    assert _call("replay", ["--cell", "c", "--data-dir", str(tmp_path / "empty")]) == 1  # no memory there
    assert _call("bridge", ["--order", str(tmp_path / "no-such-order.json")]) == 1
    assert _call("demo", ["--data-dir", str(inputs["a-file"])]) == 1  # a file where the data folder should be
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 3 and all(line.startswith(("artgrid replay", "artgrid bridge", "artgrid demo"))
                                    for line in errors), errors


def test_3_serve_and_bridge_cannot_reach_their_router_or_arm(inputs: dict[str, Path], tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    router = f"tcp/127.0.0.1:{free_port()}"
    assert _call("serve", ["--port", str(free_port()), "--data-dir", str(tmp_path / "d"), "--zenoh-mode", "client",
                           "--zenoh-connect", router, "--zenoh-retry-for", "1"]) == 3
    assert router in capsys.readouterr().err.strip().splitlines()[-1]
    assert _call("bridge", ["--order", str(inputs["order.json"]), "--arm-port", str(free_port()), "--quiet"]) == 3
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["status"] == "failed" and report["arm_unreachable"] is True
    assert _call("bridge", ["--connect", router]) == 3  # serving orders from Zenoh needs the router
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert router in line and "--connect" in line, line


def _busy() -> Callable[[], socket.socket]:
    def make() -> socket.socket:
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        s.listen()
        return s

    return make


def test_4_ports_in_use_and_a_data_folder_held_by_a_server(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with _busy()() as taken:
        port = str(taken.getsockname()[1])
        assert _call("serve", ["--port", port, "--no-zenoh", "--data-dir", str(tmp_path / "a")]) == 4
        assert _call("sim-arm", ["--port", port]) == 4
        assert _call("router", ["--listen", f"tcp/127.0.0.1:{port}"]) == 4
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3 and all(port in line for line in lines), lines
    # replay beside a running server: refused, in place (with other parameters) and into a new cell alike
    data = tmp_path / "served"
    with ServiceProcess(data, tmp_path / "log").running() as server, httpx.Client(base_url=server.url) as c:
        assert c.post("/observe", json={"cell": "c", "objects": TOWER}).status_code == 200
        before = c.get("/cells/c").json()
        for argv in (["--cell", "c", "--set", "rho2=0.9"], ["c", "--into", "c2"]):
            assert _call("replay", [*argv, "--data-dir", str(data)]) == 4
            (line,) = capsys.readouterr().err.strip().splitlines()
            assert "in use" in line and str(data) in line, line
        assert c.get("/cells/c").json() == before
        assert "c2" not in {cell["name"] for cell in c.get("/cells").json()}


def test_the_readme_table_lists_exactly_what_is_tested() -> None:
    """Every code of the table, and the commands it names for it, are what the tests above run."""
    assert _readme_codes() == TESTED
