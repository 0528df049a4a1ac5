"""Real ``artgrid serve`` processes for tests: a free loopback port, a data folder, a log, and a clean stop."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import httpx

ARTGRID = str(Path(sys.executable).with_name("artgrid"))


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@dataclass
class ServiceProcess:
    """One ``artgrid serve`` subprocess.

    Zenoh is off unless ``zenoh_port`` (a peer listening there) or ``zenoh_router`` (a client of that router) is
    given.
    """

    data_dir: Path
    log: Path
    port: int = field(default_factory=free_port)
    zenoh_port: int | None = None
    zenoh_router: str | None = None
    extra_args: tuple[str, ...] = ()
    process: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def zenoh_endpoint(self) -> str:
        assert self.zenoh_port is not None
        return f"tcp/127.0.0.1:{self.zenoh_port}"

    def start(self) -> ServiceProcess:
        cmd = [ARTGRID, "serve", "--host", "127.0.0.1", "--port", str(self.port), "--data-dir", str(self.data_dir)]
        if self.zenoh_port is not None:
            cmd += ["--zenoh-listen", self.zenoh_endpoint]
        elif self.zenoh_router is not None:
            cmd += ["--zenoh-mode", "client", "--zenoh-connect", self.zenoh_router]
        else:
            cmd += ["--no-zenoh"]
        cmd += list(self.extra_args)
        env = {k: v for k, v in os.environ.items() if not k.startswith("ARTGRID_")}
        with self.log.open("ab") as log:
            self.process = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
        return self

    def wait_ready(self, limit: float = 90.0) -> ServiceProcess:
        assert self.process is not None
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"artgrid serve exited with {self.process.returncode}:\n{self.log.read_text()}")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1.0).status_code == 200:
                    return self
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

    def start_ready(self, limit: float = 90.0) -> ServiceProcess:
        """Start and wait until ready; on a port another process took meanwhile (the server exits naming it in use),
        start again on fresh ports."""
        for attempt in range(5):
            seen = self.log.stat().st_size if self.log.exists() else 0
            self.start()
            try:
                return self.wait_ready(limit)
            except RuntimeError:
                with self.log.open("rb") as fh:
                    fh.seek(seen)
                    said = fh.read().decode(errors="replace")
                lost = any(f"port {port} on 127.0.0.1 is in use" in said for port in (self.port, self.zenoh_port))
                if self.process is None or self.process.poll() is None or not lost or attempt == 4:
                    raise
            self.port = free_port()
            if self.zenoh_port is not None:
                self.zenoh_port = free_port()
        raise AssertionError("unreachable")

    @contextmanager
    def running(self) -> Iterator[ServiceProcess]:
        """Start, wait until ready, and stop at the end of the ``with`` block, whatever happens in it."""
        try:
            yield self.start_ready()
        finally:
            self.stop()


@dataclass
class Processes:
    """The helper processes of a test (router, simulated arm, bridge, ...): each logs to ``<root>/<name>.log``;
    :meth:`stop` ends them newest first and waits (SIGKILL for one that hangs)."""

    root: Path
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)
    named: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)

    def spawn(self, name: str, cmd: list[str], stdout: Path | None = None) -> subprocess.Popen[bytes]:
        """Start ``cmd``; its stderr (and its stdout, unless ``stdout`` names another file) goes to the log."""
        log_path = self.root / f"{name}.log"
        with log_path.open("ab") as log, (stdout or log_path).open("ab") as out:
            proc = subprocess.Popen(cmd, stdout=out, stderr=log)
        self.procs.append(proc)
        self.named[name] = proc
        return proc

    def wait_for(self, name: str, pattern: str, limit: float = 60.0) -> re.Match[str]:
        """Wait until the log of the newest process called ``name`` holds a line matching ``pattern`` (a process
        that says it is ready, e.g. which port it took); fail naming the log if the process ends or time runs out."""
        log_path = self.root / f"{name}.log"
        proc = self.named[name]
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:
            said = log_path.read_text(errors="replace") if log_path.exists() else ""
            found = re.search(pattern, said, re.MULTILINE)
            if found:
                return found
            if proc.poll() is not None:
                raise AssertionError(f"{name} exited with {proc.returncode} before saying {pattern!r}:\n{said}")
            time.sleep(0.05)
        raise AssertionError(f"{name} did not say {pattern!r} within {limit} s")

    def sim_arm(self, *args: str) -> int:
        """Start ``artgrid sim-arm`` on a port the OS picks (no race with other tests) and return that port once
        it listens."""
        self.spawn("arm", [ARTGRID, "sim-arm", "--port", "0", *args])
        return int(self.wait_for("arm", r"^sim-arm listening on [^:]+:(\d+)$").group(1))

    def stop(self) -> None:
        for proc in reversed(self.procs):
            proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


class Router:
    """A Zenoh router process (``artgrid router``) on a free loopback port (another port if it lost the race)."""

    def __init__(self) -> None:
        for _ in range(5):
            self.endpoint = f"tcp/127.0.0.1:{free_port()}"
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "client.cli", "router", "--listen", self.endpoint],
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            )
            assert self.proc.stdout is not None
            line = self.proc.stdout.readline()
            if line.strip() == b"ready":
                return
            self.proc.wait(30)
            self.proc.stdout.close()
            if self.proc.returncode != 4:  # 4: the port was taken meanwhile; anything else is a failure
                break
        raise AssertionError(f"the router did not start: {line!r}")

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        finally:
            if self.proc.stdout is not None:
                self.proc.stdout.close()


class CellStack:
    """A cell's deployed topology on one machine, every piece a real process (as docker/compose.yaml wires them):
    a Zenoh router, the simulated arm loaded with ``parts`` (``{type, x, y, rz}`` in workspace units, its world in
    ``<root>/world.json``), ``artgrid bridge`` for ``cell`` and ``artgrid serve`` as a client of the router, each
    started once the one before is ready. :meth:`stop` ends them all, also when starting one of them fails."""

    def __init__(
        self, root: Path, parts: list[dict[str, float]], cell: str, service_args: tuple[str, ...] = ()
    ) -> None:
        self.root = root
        self.world = root / "world.json"
        self.zenoh_router = Router()
        self.router = self.zenoh_router.endpoint
        self.procs = Processes(root)
        self.service = ServiceProcess(
            data_dir=root / "data", log=root / "serve.log", zenoh_router=self.router, extra_args=service_args
        )
        try:
            (root / "parts.json").write_text(json.dumps(parts))
            self.arm_port = self.procs.sim_arm(
                "--time-scale", "20", "--parts", str(root / "parts.json"), "--parts-units", "workspace",
                "--world", str(self.world),
            )  # fmt: skip
            self.procs.spawn("bridge", [ARTGRID, "bridge", "--connect", self.router, "--arm-port", str(self.arm_port),
                                        "--cell", cell, "--log", str(root / "bridge.jsonl")])  # fmt: skip
            self.procs.wait_for("bridge", r"^bridge: serving ")
            self.started()
            self.service.start_ready()
        except BaseException:
            self.stop()
            raise

    def started(self) -> None:
        """Hook for more processes, started after the bridge and before the service."""

    def stop(self) -> None:
        self.service.stop()
        self.procs.stop()
        self.zenoh_router.stop()
