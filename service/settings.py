"""Settings of one service instance, from ``ARTGRID_*`` environment variables and ``artgrid serve`` flags.

Flags win over the environment, the environment wins over the defaults. Lists (``zenoh_listen``,
``zenoh_connect``, ``cells``) are repeatable flags on the command line and, in the environment, a JSON list
(``ARTGRID_CELLS='["line-*"]'``) or a comma-separated one (``ARTGRID_ZENOH_LISTEN=tcp/0.0.0.0:7447``, what a
compose file says). A bad value is a :class:`SettingError` naming the flag, else the variable, it came from.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from schemas.cli import doc, parser
from schemas.files import read_token_file

__all__ = ["SettingError", "Settings", "build_parser", "env_name", "split_list"]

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
    store_password_file
        File whose first line is the PostgreSQL password (else the address, ``PGPASSWORD`` or ``~/.pgpass``).
    lease_seconds
        PostgreSQL store: how long this instance's lease on its cells lives without renewal (renewed every third
        of it, and at least every 5 s); a standby takes the cells of an owner whose process died over at once (its
        lease connection closed), those of a lost or cut-off owner at most this long after its last renewal.
    standby
        PostgreSQL store: when a live instance holds a lease on overlapping cells, wait for it to end (then take
        the cells over) instead of refusing to start.
    api_token, token_file
        Bearer token required for every request that changes memory; ``token_file`` holds it on its first
        line (a file keeps it out of ``ps`` and shell history). ``api_token`` wins when both are given.
    insecure
        Allow listening on a non-loopback address without a token.
    protect_reads
        Also require the token for reads and recognize (health, readiness and metrics stay open).
    zenoh_*
        The Zenoh endpoint: enabled, session mode, listen and connect locators, multicast scouting; and how long
        a client-mode instance retries its router at start (``zenoh_retry_for`` seconds, 0 for as long as it
        takes), logging each try.
    max_body_bytes, max_image_pixels
        Request body limit (413 above it) and the largest image (width x height) that is decoded.
    max_image_frames, image_cpu_seconds, max_decodes, max_decode_waiting
        Image budgets: images in one demonstration, CPU seconds that decoding the images of one request may take
        (checked after each image; 413 above), images decoded at once, and requests that may wait for a decoding
        slot (429 ``images_busy`` beyond).
    max_import_bytes, max_import_events
        The largest inflated size of an imported snapshot and the longest log it may carry (an import replays
        its log to check it against the memory, costing about as much CPU as learning those events).
    max_grid_side
        The largest grid side (rows or columns) a cell's configuration may have.
    max_cells, cell_creations_per_minute
        The most cells this instance holds, and how many new cells one client may create per minute (a burst of
        that many, refilled evenly); REST clients are told apart by address, Zenoh puts share one allowance.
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
    learn_batch
        Learning events of one cell learned and committed together at most (group commit: events queued behind
        a cell's writer share one transaction, and so do the batches of all cells waiting for the store); 1
        commits every event in a transaction of its own.
    recognize_workers
        Processes that answer recognitions, each from its own copy of the memory that follows the log
        (:mod:`service.core.readers`), so recognitions use several cores; 0 recognizes in the service's own
        process (threads, one recognition at a time in effect).
    build_area
        ``X,Y[,ROT]`` (workspace units, degrees): where a build order for a category id puts the structure when
        the request gives no origin (default the grid centre, ``100,100,0``).
    """

    model_config = SettingsConfigDict(env_prefix="ARTGRID_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    data_dir: Path = Path("artgrid-data")
    store: str | None = None
    store_password_file: Path | None = None
    lease_seconds: float = Field(default=10.0, gt=0, le=3600)
    standby: bool = False
    api_token: str | None = None
    token_file: Path | None = None
    insecure: bool = False
    protect_reads: bool = False
    zenoh_enabled: bool = True
    zenoh_mode: Literal["peer", "client", "router"] = "peer"
    zenoh_listen: Annotated[list[str], NoDecode] = Field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    zenoh_connect: Annotated[list[str], NoDecode] = Field(default_factory=list)
    zenoh_scouting: bool = False
    zenoh_retry_for: float = Field(default=0.0, ge=0, allow_inf_nan=False)
    max_body_bytes: int = Field(default=25 * MiB, ge=1024)
    max_image_pixels: int = Field(default=2048 * 2048, ge=1)
    max_image_frames: int = Field(default=16, ge=1)
    image_cpu_seconds: float = Field(default=20.0, gt=0, allow_inf_nan=False)
    max_decodes: int = Field(default=2, ge=1)
    max_decode_waiting: int = Field(default=8, ge=0)
    max_import_bytes: int = Field(default=256 * MiB, ge=1 * MiB)
    max_import_events: int = Field(default=10_000, ge=0)
    max_grid_side: int = Field(default=512, ge=8, le=4096)
    allowed_hosts: Annotated[list[str], NoDecode] = Field(default_factory=list)
    max_cells: int = Field(default=256, ge=1)
    cell_creations_per_minute: float = Field(default=30.0, gt=0, allow_inf_nan=False)
    header_timeout: float = Field(default=10.0, gt=0, le=3600, allow_inf_nan=False)
    body_timeout: float = Field(default=60.0, gt=0, le=3600, allow_inf_nan=False)
    max_connections: int = Field(default=512, ge=4)
    max_client_connections: int = Field(default=256, ge=1)
    allowed_origins: Annotated[list[str], NoDecode] = Field(default_factory=list)
    # ASCII only: the name travels in HTTP headers (X-ARTgrid-Served-By) and Zenoh key expressions.
    instance_name: str = Field(default="", pattern=r"^$|^[A-Za-z0-9][A-Za-z0-9_.:@-]{0,127}$")
    cells: Annotated[list[str], NoDecode] = Field(default_factory=lambda: ["*"])
    checkpoint_every: int = Field(default=100, ge=1)
    learn_batch: int = Field(default=64, ge=1, le=4096)
    recognize_workers: int = Field(default=0, ge=0, le=64)
    build_area: str = "100,100,0"
    log_level: Literal["critical", "error", "warning", "info", "debug"] = "info"

    @field_validator("zenoh_listen", "zenoh_connect", "cells", "allowed_hosts", "allowed_origins", mode="before")
    @classmethod
    def _lists(cls, value: Any) -> Any:
        return split_list(value)

    @model_validator(mode="after")
    def _default_instance_name(self) -> Settings:
        if not self.instance_name:
            self.instance_name = f"{socket.gethostname()}:{self.port}"[:128]
        return self

    def store_address(self) -> str:
        """The store to open: ``store`` when set, else the SQLite file in ``data_dir``."""
        return self.store or f"sqlite:{self.data_dir}"

    def store_options(self) -> dict[str, Any]:
        """The keyword options of :func:`service.store.open_store` for this instance's store."""
        from service.store import is_postgres

        if not is_postgres(self.store_address()):
            return {}
        return {"password_file": self.store_password_file, "lease_seconds": self.lease_seconds}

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
        return read_token_file(self.token_file)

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
        """Settings from the environment, overridden by the ``artgrid serve`` flags in ``argv``.

        Raises
        ------
        SettingError
            A value that is not valid, named by the flag it came from, else by its environment variable.
        """
        args = build_parser().parse_args(argv or [])
        given: dict[str, Any] = {k: v for k, v in vars(args).items() if v is not None}
        if given.pop("no_zenoh", False):
            given["zenoh_enabled"] = False
        try:
            return cls(**given)
        except ValidationError as exc:
            raise SettingError.from_validation(exc, set(given)) from None


class SettingError(ValueError):
    """A setting with a bad value; the message names the flag or ``ARTGRID_*`` variable to change."""

    @classmethod
    def from_validation(cls, exc: ValidationError, from_flags: set[str] | None = None) -> SettingError:
        first = exc.errors()[0]
        name = str(first["loc"][0]) if first["loc"] else ""
        message = first["msg"].removeprefix("Value error, ")
        if name in (from_flags or set()):
            where = FLAGS.get(name, "--" + name.replace("_", "-"))
        elif name:
            where = env_name(name)
        else:
            where = "settings"
        got = first.get("input")
        shown = f"={got!r}" if isinstance(got, (str, int, float)) and not isinstance(got, bool) else ""
        return cls(f"{where}{shown}: {message[:1].lower()}{message[1:]}")


def env_name(field: str) -> str:
    """The environment variable of a setting: ``ARTGRID_<FIELD>``."""
    return "ARTGRID_" + field.upper()


def split_list(value: Any) -> Any:
    """A list setting from the environment: a JSON list (``["a", "b"]``) or a comma-separated list (``a,b``)."""
    if not isinstance(value, str):
        return value
    text = value.strip()
    if text.startswith("["):
        try:
            parsed = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"not a JSON list: {exc.msg}") from None
        if not isinstance(parsed, list) or not all(isinstance(v, str) for v in parsed):
            raise ValueError("a JSON list of strings is expected")
        return parsed
    return [part.strip() for part in text.split(",") if part.strip()]


#: The flag of each setting that has one and is not spelled ``--<field-with-dashes>``.
FLAGS = {"zenoh_enabled": "--no-zenoh", "allowed_hosts": "--allowed-host", "allowed_origins": "--allowed-origin"}


def _default_of(field: str) -> Any:
    info = Settings.model_fields[field]
    return info.get_default(call_default_factory=True)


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
    """The flags of ``artgrid serve``; each has an ``ARTGRID_<NAME>`` environment variable, and flags win."""
    p = parser(
        "artgrid serve",
        "Run the ARTgrid service: REST API (and the Zenoh endpoint) over durable per-cell memories.\n\n"
        "Every flag is also an environment variable ARTGRID_<NAME>; flags win over the environment. List\n"
        "settings take a repeated flag, or in the environment a JSON list or a comma-separated list.",
    )

    def add(field: str, text: str, *, default: str | None = None, **kwargs: Any) -> None:
        shown = default if default is not None else _shown_default(field)
        flag = FLAGS.get(field, "--" + field.replace("_", "-"))
        p.add_argument(flag, dest=field, default=None, help=doc(text, env=env_name(field), default=shown), **kwargs)

    add("host", "address to listen on")
    add("port", "TCP port of the REST API", type=int)
    add("data_dir", "data folder (created when missing)", type=Path, metavar="DIR")
    add(
        "store", "sqlite:<folder> or postgresql://user@host/db", metavar="ADDRESS",
        default="the SQLite file in --data-dir",
    )
    add(
        "store_password_file", "file whose first line is the PostgreSQL password", type=Path, metavar="FILE",
        default="PGPASSWORD or ~/.pgpass",
    )
    add("lease_seconds", "PostgreSQL store: lifetime of this instance's lease on its cells", type=float,
        metavar="S")
    add(
        "standby", "PostgreSQL store: wait for a live owner's lease on overlapping cells to end, then take them over",
        action="store_true", default="off",
    )
    add(
        "token_file", "file whose first line is the bearer token (ARTGRID_API_TOKEN gives the token itself)",
        type=Path, metavar="FILE", default="none: no token",
    )
    add("insecure", "allow a non-loopback address without a token", action="store_true", default="off")
    add("protect_reads", "require the token for reads and recognize too", action="store_true", default="off")
    p.add_argument(
        "--no-zenoh", dest="no_zenoh", action="store_true", default=None,
        help=doc("disable the Zenoh endpoint", env="ARTGRID_ZENOH_ENABLED=false", default="enabled"),
    )
    add("zenoh_mode", "Zenoh session mode", choices=["peer", "client", "router"])
    add("zenoh_listen", "Zenoh locator to listen on, repeatable (not in client mode)", action="append",
        metavar="LOCATOR")
    add("zenoh_connect", "Zenoh locator to connect to (a router), repeatable", action="append", metavar="LOCATOR")
    add("zenoh_scouting", "find Zenoh peers by multicast scouting", action="store_true", default="off")
    add(
        "zenoh_retry_for", "seconds a client-mode instance keeps retrying its router at start (0: forever)",
        type=float, metavar="S",
    )
    add("cells", "fnmatch pattern of the cells this instance owns, repeatable", action="append", metavar="PATTERN")
    add("instance_name", "name reported as served_by and owner", metavar="NAME", default="<hostname>:<port>")
    add("checkpoint_every", "learning events between two checkpoints of a cell", type=int, metavar="N")
    add("learn_batch", "learning events of a cell committed in one transaction at most (1: each alone)", type=int,
        metavar="N")
    add("recognize_workers", "processes answering recognitions from copies that follow the log (0: in process)",
        type=int, metavar="N")
    add("max_body_bytes", "largest request body", type=int, metavar="N")
    add("max_image_pixels", "largest image (width x height) that is decoded", type=int, metavar="N")
    add("max_image_frames", "most images in one demonstration", type=int, metavar="N")
    add("image_cpu_seconds", "CPU seconds decoding one request's images may take", type=float, metavar="S")
    add("max_decodes", "images decoded at once", type=int, metavar="N")
    add("max_decode_waiting", "requests that may wait for a decoding slot", type=int, metavar="N")
    add("max_import_bytes", "largest inflated size of an imported snapshot", type=int, metavar="N")
    add("max_import_events", "longest log an imported snapshot may carry", type=int, metavar="N")
    add("max_grid_side", "largest grid side of a cell's configuration", type=int, metavar="N")
    add("build_area", "where build orders for a category id go without an origin", metavar="X,Y[,ROT]")
    add(
        "allowed_hosts", "host name the service answers to besides loopback names, repeatable", action="append",
        metavar="NAME", default="none; a non-loopback bind without any answers to every name",
    )
    add(
        "allowed_origins", "web origin whose pages may change memory, repeatable", action="append",
        metavar="ORIGIN", default="none but the service's own",
    )
    add("max_cells", "most cells this instance holds", type=int, metavar="N")
    add("cell_creations_per_minute", "new cells one client may create per minute", type=float, metavar="N")
    add("header_timeout", "seconds a client has to send a request's headers", type=float, metavar="SECONDS")
    add("body_timeout", "seconds a client has to send a request's body, else 408", type=float, metavar="SECONDS")
    add("max_connections", "open connections at most", type=int, metavar="N")
    add("max_client_connections", "open connections from one client address at most", type=int, metavar="N")
    add("log_level", "log level", choices=["critical", "error", "warning", "info", "debug"])
    return p


def _shown_default(field: str) -> str:
    value = _default_of(field)
    if isinstance(value, list):
        return ",".join(value) if value else "none"
    return "none" if value is None else str(value)
