"""A throwaway PostgreSQL server for tests: ``initdb`` in a temporary folder, ``postgres`` on a free port.

The binaries are looked up on PATH, then under ``/usr/lib/postgresql/<version>/bin`` (Debian's ``postgresql``
package, which ``.ci/run`` installs where missing). PostgreSQL refuses to run as root, so as root the server runs
as the unprivileged user ``nobody`` (the folder is handed to it). Connections over TCP need the password
(``scram-sha-256``), so the tests exercise the same authentication a deployment uses.
"""

from __future__ import annotations

import contextlib
import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["PASSWORD", "USER", "PostgresServer", "find_binaries"]

USER = "artgrid"
PASSWORD = "artgrid-test-secret"


def find_binaries() -> Path | None:
    """The folder holding ``initdb``, ``pg_ctl`` and ``postgres``, or None when PostgreSQL is not installed."""
    found = shutil.which("initdb")
    if found and shutil.which("pg_ctl") and shutil.which("postgres"):
        return Path(found).resolve().parent
    def version(folder: str) -> int:
        name = Path(folder).parent.name
        return int(name) if name.isdigit() else 0

    candidates = sorted(glob.glob("/usr/lib/postgresql/*/bin"), key=version)
    for folder in reversed(candidates):
        if all((Path(folder) / b).exists() for b in ("initdb", "pg_ctl", "postgres")):
            return Path(folder)
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class PostgresServer:
    """One server: :meth:`start`, :meth:`database` per test, :meth:`stop` / :meth:`restart` at will."""

    bindir: Path
    root: Path = field(default_factory=lambda: Path(tempfile.mkdtemp(prefix="artgrid-pg-")))
    port: int = 0
    _user: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.data = self.root / "data"
        self.log = self.root / "server.log"
        if os.geteuid() == 0:
            nobody = pwd.getpwnam("nobody")
            self._user = {"user": nobody.pw_uid, "group": nobody.pw_gid, "extra_groups": []}
            os.chown(self.root, nobody.pw_uid, nobody.pw_gid)
        self.root.chmod(0o700)

    def _run(self, *args: str, check: bool = True, timeout: float = 120) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [str(self.bindir / args[0]), *args[1:]], capture_output=True, text=True, check=check, timeout=timeout,
            cwd=self.root, env={**os.environ, "LC_ALL": "C"}, **self._user,
        )

    def init(self) -> None:
        pwfile = self.root / "pw"
        pwfile.write_text(PASSWORD + "\n")
        if self._user:
            os.chown(pwfile, self._user["user"], self._user["group"])
        self._run("initdb", "-D", str(self.data), "-U", USER, "--pwfile", str(pwfile), "--auth-local=trust",
                  "--auth-host=scram-sha-256", "-E", "UTF8", "--no-instructions")  # fmt: skip
        pwfile.unlink()

    def start(self, tries: int = 5) -> None:
        """Start on a free port, retrying on a lost race; after a :meth:`stop`, on the same port again (its clients
        know it), retried for up to a minute should another process hold it for a moment."""
        again = bool(self.port)
        for attempt in range(60 if again else tries):
            port = self.port or _free_port()
            opts = f"-p {port} -c listen_addresses=127.0.0.1 -k {self.root} -c max_connections=100"
            done = self._run("pg_ctl", "-D", str(self.data), "-l", str(self.log), "-o", opts, "-w", "-t", "60",
                             "start", check=False)  # fmt: skip
            if done.returncode == 0:
                self.port = port
                return
            if attempt == (60 if again else tries) - 1:
                raise RuntimeError(f"postgres did not start: {done.stderr}\n{self.log.read_text()[-2000:]}")
            time.sleep(1.0 if again else 0.2)

    def stop(self, mode: str = "fast") -> None:
        self._run("pg_ctl", "-D", str(self.data), "-m", mode, "-w", "stop", check=False)

    def restart(self) -> None:
        self.stop()
        self.start()

    def url(self, dbname: str = "postgres", *, password: bool = False) -> str:
        secret = f":{PASSWORD}" if password else ""
        return f"postgresql://{USER}{secret}@127.0.0.1:{self.port}/{dbname}"

    def psql(self, sql: str, dbname: str = "postgres") -> str:
        done = self._run("psql", "-h", str(self.root), "-p", str(self.port), "-U", USER, "-d", dbname, "-At",
                         "-v", "ON_ERROR_STOP=1", "-c", sql)  # fmt: skip
        return done.stdout.strip()

    def database(self) -> str:
        """A fresh, empty database; returns its URL (without the password)."""
        name = "t_" + uuid.uuid4().hex[:12]
        self.psql(f"CREATE DATABASE {name}")
        return self.url(name)

    def cleanup(self) -> None:
        self.stop("immediate")
        shutil.rmtree(self.root, ignore_errors=True)


@contextlib.contextmanager
def running(bindir: Path) -> Iterator[PostgresServer]:
    server = PostgresServer(bindir)
    try:
        server.init()
        server.start()
        yield server
    finally:
        server.cleanup()
