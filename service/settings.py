"""Settings of one service instance, from ``ARTGRID_*`` environment variables and ``artgrid serve`` flags.

Flags win over the environment, the environment wins over the defaults. Lists (``zenoh_listen``,
``zenoh_connect``, ``cells``) are JSON in the environment (``ARTGRID_CELLS='["line-*"]'``) and repeatable
flags on the command line.
"""

from __future__ import annotations

import argparse
import math
import socket
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings", "build_parser"]

MiB = 1024 * 1024


class Settings(BaseSettings):
    """Everything an instance needs to know to run.

    Parameters
    ----------
    host, port
        Where the REST API listens.
    data_dir
        Folder of the SQLite memory file (``artgrid.sqlite3``); created when missing.
    store
        Where the memory lives when not in ``data_dir``: ``sqlite:<folder>`` or ``postgresql://user@host/db``
        (see :func:`service.store.open_store`). Unset: the SQLite file in ``data_dir``.
    api_token, token_file
        Bearer token required for every request that changes memory; ``token_file`` holds it on its first
        line (a file keeps it out of ``ps`` and shell history). ``api_token`` wins when both are given.
    insecure
        Allow listening on a non-loopback address without a token.
    protect_reads
        Also require the token for reads and recognize (health, readiness and metrics stay open).
    zenoh_*
        The Zenoh endpoint: enabled, session mode, listen and connect locators, multicast scouting.
    max_body_bytes, max_image_pixels
        Request body limit (413 above it) and the largest image (width x height) that is decoded.
    max_import_bytes, max_import_events
        The largest inflated size of an imported snapshot and the longest log it may carry (an import replays
        its log to check it against the memory, costing about as much CPU as learning those events).
    max_grid_side
        The largest grid side (rows or columns) a cell's configuration may have.
    header_timeout, body_timeout
        Seconds a client may take to send a request's headers (the connection is closed) and its body (408).
    max_connections, max_client_connections
        Open connections at most, in all and from one client address; a connection over a cap is closed at once
        (see :mod:`service.api.server`).
    allowed_hosts, allowed_origins
        Host names the service answers to besides the loopback names and its bind address (a non-loopback bind
        with none set answers to any), and web origins whose pages may change memory besides the service's own (see
        :mod:`service.api.guard`).
    instance_name
        Name reported as ``served_by`` and ``owner``; defaults to ``<hostname>:<port>``.
    cells
        fnmatch patterns of the cell names this instance owns; other names are refused with 404.
    checkpoint_every
        Learning events between two checkpoints of a cell's whole network in the store.
    build_area
        ``X,Y[,ROT]`` (workspace units, degrees): where a build order for a category id puts the structure when
        the request gives no origin (default the grid centre, ``100,100,0``).
    """

    model_config = SettingsConfigDict(env_prefix="ARTGRID_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    data_dir: Path = Path("artgrid-data")
    store: str | None = None
    api_token: str | None = None
    token_file: Path | None = None
    insecure: bool = False
    protect_reads: bool = False
    zenoh_enabled: bool = True
    zenoh_mode: Literal["peer", "client", "router"] = "peer"
    zenoh_listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    zenoh_connect: list[str] = Field(default_factory=list)
    zenoh_scouting: bool = False
    max_body_bytes: int = Field(default=25 * MiB, ge=1024)
    max_image_pixels: int = Field(default=4096 * 4096, ge=1)
    max_import_bytes: int = Field(default=256 * MiB, ge=1 * MiB)
    max_import_events: int = Field(default=10_000, ge=0)
    max_grid_side: int = Field(default=512, ge=8, le=4096)
    allowed_hosts: list[str] = Field(default_factory=list)
    header_timeout: float = Field(default=10.0, gt=0, le=3600, allow_inf_nan=False)
    body_timeout: float = Field(default=60.0, gt=0, le=3600, allow_inf_nan=False)
    max_connections: int = Field(default=512, ge=4)
    max_client_connections: int = Field(default=256, ge=1)
    allowed_origins: list[str] = Field(default_factory=list)
    # ASCII only: the name travels in HTTP headers (X-ARTgrid-Served-By) and Zenoh key expressions.
    instance_name: str = Field(default="", pattern=r"^$|^[A-Za-z0-9][A-Za-z0-9_.:@-]{0,127}$")
    cells: list[str] = Field(default_factory=lambda: ["*"])
    checkpoint_every: int = Field(default=100, ge=1)
    build_area: str = "100,100,0"
    log_level: Literal["critical", "error", "warning", "info", "debug"] = "info"

    @model_validator(mode="after")
    def _default_instance_name(self) -> Settings:
        if not self.instance_name:
            self.instance_name = f"{socket.gethostname()}:{self.port}"[:128]
        return self

    def store_address(self) -> str:
        """The store to open: ``store`` when set, else the SQLite file in ``data_dir``."""
        return self.store or f"sqlite:{self.data_dir}"

    def token(self) -> str | None:
        """The configured bearer token: ``api_token``, else the first line of ``token_file``, else None.

        Raises
        ------
        ValueError
            When the token file cannot be read or is empty.
        """
        if self.api_token:
            return self.api_token
        if self.token_file is None:
            return None
        try:
            text = self.token_file.read_text(encoding="utf-8")
        except OSError as exc:
            raise ValueError(f"cannot read token file {self.token_file}: {exc.strerror}") from None
        lines = text.strip().splitlines()
        if not lines or not lines[0].strip():
            raise ValueError(f"token file {self.token_file} is empty")
        return lines[0].strip()

    @field_validator("build_area")
    @classmethod
    def _check_build_area(cls, value: str) -> str:
        parse_build_area(value)
        return value

    def build_origin(self) -> tuple[float, float, float]:
        """``build_area`` as (x, y, rotation)."""
        return parse_build_area(self.build_area)

    @classmethod
    def from_env_and_args(cls, argv: list[str] | None = None) -> Settings:
        """Settings from the environment, overridden by the ``artgrid serve`` flags in ``argv``."""
        args = build_parser().parse_args(argv or [])
        given: dict[str, Any] = {k: v for k, v in vars(args).items() if v is not None}
        if given.pop("no_zenoh", False):
            given["zenoh_enabled"] = False
        return cls(**given)


def parse_build_area(text: str) -> tuple[float, float, float]:
    """``"X,Y"`` or ``"X,Y,ROT"`` as three finite numbers; ValueError naming the problem otherwise."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (2, 3) or not all(math.isfinite(v) and abs(v) <= 10_000 for v in values):
        raise ValueError(f"build area {text!r}: expected X,Y or X,Y,ROT (finite numbers, workspace units and degrees)")
    x, y, *rot = values
    return x, y, (rot[0] if rot else 0.0)


def build_parser() -> argparse.ArgumentParser:
    """The flags of ``artgrid serve``; each has an ``ARTGRID_<NAME>`` environment variable."""
    p = argparse.ArgumentParser(
        prog="artgrid serve",
        description="Run the ARTgrid service: REST API (and the Zenoh endpoint) over durable per-cell memories.",
    )
    p.add_argument("--host", help="address to listen on [ARTGRID_HOST, default 127.0.0.1]")
    p.add_argument("--port", type=int, help="TCP port [ARTGRID_PORT, default 8000]")
    p.add_argument("--data-dir", dest="data_dir", type=Path, help="data folder [ARTGRID_DATA_DIR, ./artgrid-data]")
    p.add_argument(
        "--store", metavar="ADDRESS",
        help="sqlite:<folder> or postgresql://user@host/db [ARTGRID_STORE, default the SQLite file in --data-dir]",
    )
    p.add_argument("--token-file", dest="token_file", type=Path, help="file holding the bearer token")
    p.add_argument(
        "--insecure", action="store_true", default=None, help="allow a non-loopback address without a token"
    )
    p.add_argument(
        "--protect-reads", dest="protect_reads", action="store_true", default=None,
        help="require the token for reads and recognize too",
    )
    p.add_argument("--no-zenoh", dest="no_zenoh", action="store_true", default=None, help="disable the Zenoh endpoint")
    p.add_argument(
        "--zenoh-listen", dest="zenoh_listen", action="append", metavar="LOCATOR",
        help="Zenoh listen locator, repeatable [default tcp/127.0.0.1:7447]",
    )
    p.add_argument(
        "--zenoh-connect", dest="zenoh_connect", action="append", metavar="LOCATOR",
        help="Zenoh locator to connect to, repeatable",
    )
    p.add_argument("--zenoh-mode", dest="zenoh_mode", choices=["peer", "client", "router"])
    p.add_argument("--cells", action="append", metavar="PATTERN", help="cell name pattern this instance owns")
    p.add_argument("--instance-name", dest="instance_name")
    p.add_argument("--checkpoint-every", dest="checkpoint_every", type=int, metavar="N")
    p.add_argument("--max-body-bytes", dest="max_body_bytes", type=int, metavar="N")
    p.add_argument(
        "--max-import-bytes", dest="max_import_bytes", type=int, metavar="N",
        help="largest inflated size of an imported snapshot [ARTGRID_MAX_IMPORT_BYTES, default 256 MiB]",
    )
    p.add_argument(
        "--max-import-events", dest="max_import_events", type=int, metavar="N",
        help="longest log an imported snapshot may carry [ARTGRID_MAX_IMPORT_EVENTS, default 10000]",
    )
    p.add_argument(
        "--max-grid-side", dest="max_grid_side", type=int, metavar="N",
        help="largest grid side of a cell's configuration [ARTGRID_MAX_GRID_SIDE, default 512]",
    )
    p.add_argument(
        "--build-area", dest="build_area", metavar="X,Y[,ROT]",
        help="where build orders for a category id go without an origin [ARTGRID_BUILD_AREA, default 100,100,0]",
    )
    p.add_argument(
        "--allowed-host", dest="allowed_hosts", action="append", metavar="NAME",
        help="host name the service answers to besides loopback names, repeatable [ARTGRID_ALLOWED_HOSTS, "
        "default none; a non-loopback bind without any answers to every name]",
    )
    p.add_argument(
        "--allowed-origin", dest="allowed_origins", action="append", metavar="ORIGIN",
        help="web origin whose pages may change memory, repeatable [ARTGRID_ALLOWED_ORIGINS, default none but "
        "the service's own]",
    )
    p.add_argument(
        "--header-timeout", dest="header_timeout", type=float, metavar="SECONDS",
        help="time a client has to send a request's headers [ARTGRID_HEADER_TIMEOUT, default 10]",
    )
    p.add_argument(
        "--body-timeout", dest="body_timeout", type=float, metavar="SECONDS",
        help="time a client has to send a request's body, else 408 [ARTGRID_BODY_TIMEOUT, default 60]",
    )
    p.add_argument(
        "--max-connections", dest="max_connections", type=int, metavar="N",
        help="open connections at most [ARTGRID_MAX_CONNECTIONS, default 512]",
    )
    p.add_argument(
        "--max-client-connections", dest="max_client_connections", type=int, metavar="N",
        help="open connections from one client address at most [ARTGRID_MAX_CLIENT_CONNECTIONS, default 256]",
    )
    p.add_argument("--log-level", dest="log_level", choices=["critical", "error", "warning", "info", "debug"])
    return p
