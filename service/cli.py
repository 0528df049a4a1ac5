"""``artgrid serve`` and ``artgrid replay``.

``serve`` refuses to reach beyond the host without a token unless ``--insecure`` is given: a non-loopback REST
address, and with Zenoh on a non-loopback listen or connect locator, a peer listening on every interface or
multicast scouting. ``replay`` works on the
data folder directly: the folder's lock refuses it while a server runs there (stop the server first).
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from service.settings import Settings

__all__ = ["replay", "serve"]


def _is_loopback(host: str) -> bool:
    if host in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _locator_is_loopback(locator: str) -> bool:
    """Whether a Zenoh locator (``tcp/127.0.0.1:7447``, ``udp/[::1]:7447``, ``unixsock-stream/path``) stays on
    this host. A host name other than ``localhost`` counts as the network: what it resolves to can change."""
    proto, sep, rest = locator.partition("/")
    if not sep:
        return False
    if proto.startswith("unixsock") or proto == "unixpipe":
        return True
    address = rest.split("?", 1)[0].split("#", 1)[0]
    host = address.rsplit(":", 1)[0] if address.count(":") == 1 or address.startswith("[") else address
    return _is_loopback(host)


def _network_exposure(settings: Settings) -> str | None:
    """What of this server reaches beyond the host (as "listen on ..." / "connect to ..."), or None.

    The REST address, and with Zenoh on every listen and connect locator: a write over Zenoh changes memory as
    much as one over REST. A peer or router with no listen locator listens on every interface (Zenoh's default),
    and multicast scouting announces the session to the whole network.
    """
    if not _is_loopback(settings.host):
        return f"listen on non-loopback address {settings.host}"
    if not settings.zenoh_enabled:
        return None
    if settings.zenoh_mode != "client":
        if not settings.zenoh_listen:
            return f"listen for Zenoh on every interface (a {settings.zenoh_mode} with no --zenoh-listen)"
        for locator in settings.zenoh_listen:
            if not _locator_is_loopback(locator):
                return f"listen for Zenoh on non-loopback endpoint {locator}"
    for locator in settings.zenoh_connect:
        if not _locator_is_loopback(locator):
            return f"connect Zenoh to non-loopback endpoint {locator}"
    if settings.zenoh_scouting:
        return "announce the Zenoh session by multicast scouting"
    return None


def serve(argv: list[str]) -> int:
    """Run the service until SIGINT/SIGTERM (a clean stop checkpoints every cell)."""
    from pydantic import ValidationError

    from service.settings import Settings
    from service.store import (
        DataDirInUse,
        DataDirLock,
        DataDirUnusable,
        StoreError,
        is_postgres,
        open_store,
        sqlite_folder,
    )

    try:
        settings = Settings.from_env_and_args(argv)
        token = settings.token()
    except (ValidationError, ValueError) as exc:
        print(f"artgrid serve: {exc}", file=sys.stderr)
        return 2
    exposed = _network_exposure(settings)
    if exposed is not None and token is None and not settings.insecure:
        print(
            f"artgrid serve: refusing to {exposed} without a token; "
            "set ARTGRID_API_TOKEN or --token-file, or pass --insecure",
            file=sys.stderr,
        )
        return 2
    # An SQLite data folder's lock is held for the whole life of the server (the store re-enters it).
    folder: DataDirLock | None = None
    try:
        address = settings.store_address()
        if folder is None and not is_postgres(address):
            folder = DataDirLock(sqlite_folder(address)).acquire()
        open_store(address).close()  # a store that cannot be used is one line, not a traceback
    except (DataDirInUse, DataDirUnusable, StoreError, OSError) as exc:
        if folder is not None:
            folder.release()
        print(f"artgrid serve: {exc}", file=sys.stderr)
        return 2
    try:
        return _serve_locked(settings)
    finally:
        if folder is not None:
            folder.release()


def _serve_locked(settings: Settings) -> int:
    import uvicorn

    from service.api.app import create_app
    from service.api.server import guarded_protocol, raise_open_file_limit

    conflict = _ownership_preflight(settings)
    if conflict is not None:
        print(f"artgrid serve: refusing to start: {conflict}", file=sys.stderr)
        return 2
    logging.basicConfig(level=settings.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    app = create_app(settings)
    # A browser holding the page's event stream would otherwise keep a SIGTERM'd server waiting forever.
    # Room for every allowed connection plus the store, Zenoh and the rest of the process.
    raise_open_file_limit(settings.max_connections + 256)
    uvicorn.run(
        app,
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        access_log=False,
        timeout_graceful_shutdown=5,
        http=guarded_protocol(
            max_connections=settings.max_connections, max_client_connections=settings.max_client_connections,
            header_timeout=settings.header_timeout,
        ),
    )
    return 0


def _ownership_preflight(settings: Settings) -> str | None:
    """Why another live instance's cells forbid this one to start, or None.

    Only for instances that join a Zenoh network (``--zenoh-connect``). It runs before the server starts so that
    the operator reads one clear line instead of a failed start-up; the Zenoh endpoint repeats the check, with its
    own tokens declared first, when it claims the cells.
    """
    if not settings.zenoh_enabled or not settings.zenoh_connect:
        return None
    import zenoh

    from service.bus.ownership import find_conflict, live_owners

    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps(settings.zenoh_connect))
    config.insert_json5("scouting/multicast/enabled", "false")
    zenoh.init_log_from_env_or("error")
    try:
        session = zenoh.open(config)
    except zenoh.ZError:
        return None  # not reachable yet: the endpoint reports it, and checks again when it claims
    try:
        return find_conflict(settings.cells, live_owners(session, timeout=5.0))
    finally:
        session.close()  # type: ignore[no-untyped-call]


def _value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def replay(argv: list[str]) -> int:
    """Rebuild a cell's memory from its observation log, optionally with other parameters or into a new cell."""
    from service.artgrid import ARTgrid, ARTgridConfig
    from service.core.replay import replay as replay_rows
    from service.perception.catalog import Catalog
    from service.settings import Settings
    from service.store import SQLiteStore, StoreError, encode

    p = argparse.ArgumentParser(
        prog="artgrid replay",
        description="Rebuild a cell's memory from its observation log: a fresh network + the log in order. "
        "With --set the network takes other parameters; with --into the result becomes a new cell (its log a "
        "copy of the source's), otherwise it replaces the cell's memory and configuration.",
    )
    p.add_argument("cell", help="cell whose log is replayed")
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="parameter override, repeatable: rho1, rho2, beta1, beta2, ga2.vigilance, registration, ...",
    )
    p.add_argument("--into", metavar="NEWCELL", help="write the result as a new cell")
    p.add_argument("--data-dir", type=Path, help="data folder [ARTGRID_DATA_DIR, ./artgrid-data]")
    args = p.parse_args(argv)

    data_dir = args.data_dir if args.data_dir is not None else Settings().data_dir
    if not (data_dir / "artgrid.sqlite3").exists():
        print(f"artgrid replay: no memory file in {data_dir}", file=sys.stderr)
        return 2
    overrides: dict[str, Any] = {}
    for item in args.overrides:
        key, sep, val = item.partition("=")
        if not sep or not key:
            print(f"artgrid replay: --set expects KEY=VALUE, got {item!r}", file=sys.stderr)
            return 2
        overrides[key.strip()] = _value(val.strip())
    try:
        store = SQLiteStore(data_dir)
    except StoreError as exc:
        print(f"artgrid replay: {exc}", file=sys.stderr)
        return 2
    try:
        configs = dict(store.cells())
        if args.cell not in configs:
            print(f"artgrid replay: no cell named {args.cell!r} in {data_dir}", file=sys.stderr)
            return 2
        target = args.into or args.cell
        if args.into and args.into in configs:
            print(f"artgrid replay: cell {args.into!r} exists already", file=sys.stderr)
            return 2
        try:
            config = ARTgridConfig.from_dict(configs[args.cell]).with_overrides(overrides)
        except ValueError as exc:
            print(f"artgrid replay: {exc}", file=sys.stderr)
            return 2
        rows = list(store.log(args.cell))
        net = ARTgrid(config)
        events, _ = replay_rows(net, rows, Catalog.default())
        store.replace_cell(target, config.to_dict(), rows, encode(net.state_dict()))
        print(
            f"replayed {events} learning events of {args.cell!r} into {target!r}: "
            f"{net.n_ga1} Ga1 and {net.n_ga2} Ga2 categories"
        )
        if overrides:
            print("with " + ", ".join(f"{k}={v!r}" for k, v in overrides.items()))
    finally:
        store.close()
    return 0
