"""``artgrid serve``, ``artgrid router``, ``artgrid replay`` and ``artgrid store``.

``serve`` refuses to reach beyond the host without a token unless ``--insecure`` is given: a non-loopback REST
address, and with Zenoh on a non-loopback listen or connect locator, a peer listening on every interface or
multicast scouting. ``router`` (a Zenoh router for instances sharded over one host or a few) checks no token at
all, so it refuses a non-loopback locator unless ``--insecure`` is given.

``replay`` works on the data folder directly: the folder's lock refuses it (exit 4) while a
server runs there (stop the server first).
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import json
import logging
import os
import re
import signal
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from schemas.cli import CommandError, Exit, add_cell, cell_of, doc, one_line, parser, run

if TYPE_CHECKING:
    from service.settings import Settings

__all__ = ["replay", "router", "serve", "store"]

#: Where ``artgrid router`` listens unless told (``--listen``, ``$ARTGRID_ROUTER_LISTEN``).
DEFAULT_ROUTER_LISTEN = "tcp/127.0.0.1:7447"


def _is_loopback(host: str) -> bool:
    if host in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _split_locator(locator: str) -> tuple[str, str, str] | None:
    """(protocol, host, port) of a Zenoh locator such as ``tcp/127.0.0.1:7447`` or ``udp/[::1]:7447`` (the host
    without brackets; port ``""`` when none can be read; its ``?`` and ``#`` parts dropped), None if it names no
    protocol. The one reader of locators here: the exposure checks and the listen-port checks both use it."""
    proto, sep, rest = locator.partition("/")
    if not sep:
        return None
    address = rest.split("?", 1)[0].split("#", 1)[0]
    if address.startswith("["):
        host, _, tail = address[1:].partition("]")
        return proto, host, tail[1:] if tail.startswith(":") else ""
    if address.count(":") == 1:
        host, _, port = address.partition(":")
        return proto, host, port
    return proto, address, ""


def _locator_is_loopback(locator: str) -> bool:
    """Whether a Zenoh locator (``tcp/127.0.0.1:7447``, ``udp/[::1]:7447``, ``unixsock-stream/path``) stays on
    this host. A host name other than ``localhost`` counts as the network: what it resolves to can change."""
    parts = _split_locator(locator)
    if parts is None:
        return False
    proto, host, _ = parts
    return proto.startswith("unixsock") or proto == "unixpipe" or _is_loopback(host)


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
    """Run the service until SIGINT/SIGTERM (a clean stop checkpoints every cell).

    Every reason it cannot start is one line on stderr naming the flag or variable to change, and an exit code
    of :class:`schemas.cli.Exit`: 2 for a bad setting, 4 when this machine cannot host it (a port in use, the
    data folder unusable or held by another process, its cells owned by another live instance), 3 when a
    client-mode instance gave up on its router (``--zenoh-retry-for``).
    """
    return run("artgrid serve", lambda: _serve(argv))


def _serve(argv: list[str]) -> int:
    from service.settings import SettingError, Settings

    try:
        settings = Settings.from_env_and_args(argv)
    except SettingError as exc:
        raise CommandError(str(exc), Exit.USAGE) from None
    try:
        token = settings.token()
    except ValueError as exc:
        raise CommandError(f"{exc}; fix --token-file (ARTGRID_TOKEN_FILE)", Exit.USAGE) from None
    _check_zenoh_locators(settings)
    exposed = _network_exposure(settings)
    if exposed is not None and token is None and not settings.insecure:
        raise CommandError(
            f"refusing to {exposed} without a token; "
            "set ARTGRID_API_TOKEN or --token-file, or pass --insecure",
            Exit.USAGE,
        )
    if settings.zenoh_enabled and settings.zenoh_mode == "client" and not settings.zenoh_connect:
        raise CommandError(
            "--zenoh-mode client needs a router to connect to: give --zenoh-connect (ARTGRID_ZENOH_CONNECT)",
            Exit.USAGE,
        )
    with _data_folder(settings):
        _check_store(settings)
        rest = _bind_rest(settings)
        try:
            _zenoh_preflight(settings)
            return _run_server(settings, rest)
        finally:
            rest.close()


@contextlib.contextmanager
def _data_folder(settings: Settings) -> Iterator[None]:
    """Hold an SQLite data folder's lock for the whole life of the server (the store re-enters it); a folder
    that another process holds, or that cannot be used, is one line and exit 4."""
    from service.store import DataDirInUse, DataDirLock, DataDirUnusable, is_postgres, sqlite_folder

    address = settings.store_address()
    if is_postgres(address):
        yield
        return
    try:
        folder = DataDirLock(sqlite_folder(address)).acquire()
    except (DataDirInUse, DataDirUnusable) as exc:
        where = "--store (ARTGRID_STORE)" if settings.store else "--data-dir (ARTGRID_DATA_DIR)"
        raise CommandError(f"{exc}; or change {where}", Exit.CANNOT_START) from None
    try:
        yield
    finally:
        folder.release()


def _check_store(settings: Settings) -> None:
    """A store that cannot be used is one line, not a traceback; so is a live database lease of another instance
    on overlapping cells (unless this one is a ``--standby``, which waits for it)."""
    from service.store import open_store

    try:
        opened = open_store(settings.store_address(), **settings.store_options())
        try:
            leased = None if settings.standby else opened.conflict(settings.cells)
        finally:
            opened.close()
    except (RuntimeError, OSError) as exc:  # StoreError and the folder's refusals are RuntimeErrors
        where = "--store (ARTGRID_STORE)" if settings.store else "--data-dir (ARTGRID_DATA_DIR)"
        text = f"{exc.strerror}: {exc.filename}" if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise CommandError(f"cannot use the memory at {settings.store_address()}: {text}; change {where}",
                           Exit.CANNOT_START) from None
    if leased is not None:
        raise CommandError(f"refusing to start: {leased}", Exit.CANNOT_START)


def _bind_rest(settings: Settings) -> socket.socket:
    """The REST listening socket, bound now so that a port in use is one clear line."""
    return _bind(settings.host, settings.port, "--port (ARTGRID_PORT) or --host (ARTGRID_HOST)")


def _bind(host: str, port: int, change: str, kind: int = socket.SOCK_STREAM) -> socket.socket:
    try:
        infos = socket.getaddrinfo(host.strip("[]"), port, type=kind, flags=socket.AI_PASSIVE)
    except socket.gaierror as exc:
        raise CommandError(f"cannot listen on {host}: {exc.strerror}; change {change}", Exit.CANNOT_START) from None
    family, socktype, proto, _, address = infos[0]
    sock = socket.socket(family, socktype, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
    except OSError as exc:
        sock.close()
        why = "is in use" if exc.errno == errno.EADDRINUSE else f"cannot be used ({exc.strerror})"
        raise CommandError(f"port {port} on {host} {why}; change {change}", Exit.CANNOT_START) from None
    return sock


def _zenoh_listeners(settings: Settings) -> list[tuple[str, str, int, int]]:
    """The TCP/UDP listen locators as (locator, host, port, socket type); others are left to Zenoh."""
    return _listeners(settings.zenoh_listen if settings.zenoh_mode != "client" else [])


def _listeners(locators: list[str]) -> list[tuple[str, str, int, int]]:
    out: list[tuple[str, str, int, int]] = []
    for locator in locators:
        parts = _split_locator(locator)
        if parts is not None and parts[0] in ("tcp", "udp") and parts[2].isdigit():
            proto, host, port = parts
            out.append((locator, host, int(port), socket.SOCK_STREAM if proto == "tcp" else socket.SOCK_DGRAM))
    return out


def _zenoh_text(exc: BaseException) -> str:
    """A Zenoh error without its Rust source locations."""
    text = re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(exc))
    inner = re.search(r'msg: "(.*?)"', text)
    return one_line(inner.group(1) if inner else text)


def _check_zenoh_locators(settings: Settings) -> None:
    if not settings.zenoh_enabled:
        return
    import zenoh

    from service.bus.zenoh_bus import zenoh_config

    zenoh.init_log_from_env_or("error")
    try:
        zenoh_config(settings)
    except zenoh.ZError as exc:
        raise CommandError(
            f"bad Zenoh locator: {_zenoh_text(exc)}; fix --zenoh-listen (ARTGRID_ZENOH_LISTEN) or --zenoh-connect "
            "(ARTGRID_ZENOH_CONNECT)",
            Exit.USAGE,
        ) from None


def _zenoh_preflight(settings: Settings) -> None:
    """Check, before the server starts, what would make the Zenoh endpoint fail: malformed locators, a listen
    port in use, no router (client mode: retried with backoff), another live instance owning our cells."""
    if not settings.zenoh_enabled:
        return
    for locator, host, port, kind in _zenoh_listeners(settings):
        _bind(host, port, f"--zenoh-listen (ARTGRID_ZENOH_LISTEN, now {locator}) or pass --no-zenoh", kind).close()
    if not settings.zenoh_connect or settings.standby:
        # A standby waits for the database lease first; the owner it replaces has left the network by then.
        return
    session = _connect_zenoh(settings)
    if session is None:
        return
    from service.bus.ownership import find_conflict, live_owners

    try:
        conflict = find_conflict(settings.cells, live_owners(session, timeout=5.0))
    finally:
        session.close()
    if conflict is not None:
        raise CommandError(f"refusing to start: {conflict}; change --cells (ARTGRID_CELLS)", Exit.CANNOT_START)


def _connect_zenoh(settings: Settings) -> Any:
    """A client session to the ``--zenoh-connect`` locators, for the ownership check.

    A peer that cannot reach them yet starts anyway (its session keeps trying; None is returned). A client-mode
    instance needs its router: it retries with exponential backoff (0.5 s doubling to 10 s), one line per try
    on stderr, for ``--zenoh-retry-for`` seconds (0: as long as it takes), then gives up with exit code 3.
    """
    import zenoh

    from schemas.session import zenoh_config

    config = zenoh_config("client", settings.zenoh_connect)
    where = ", ".join(settings.zenoh_connect)
    started, delay, tries = time.monotonic(), 0.5, 0
    while True:
        tries += 1
        try:
            return zenoh.open(config)
        except zenoh.ZError as exc:
            if settings.zenoh_mode != "client":
                return None  # not reachable yet: the endpoint's own session keeps trying and checks again
            reason = _zenoh_text(exc)
        waited = time.monotonic() - started
        if settings.zenoh_retry_for and waited + delay > settings.zenoh_retry_for:
            raise CommandError(
                f"no Zenoh router at {where} after {tries} tries in {waited:.0f} s ({reason}); start it or change "
                "--zenoh-connect (ARTGRID_ZENOH_CONNECT)",
                Exit.UNREACHABLE,
            )
        print(
            f"artgrid serve: Zenoh router at {where} not reachable (try {tries}); retrying in {delay:g} s",
            file=sys.stderr,
            flush=True,
        )
        time.sleep(delay)
        delay = min(delay * 2, 10.0)


def _run_server(settings: Settings, rest: socket.socket) -> int:
    import uvicorn

    from service.api.app import create_app
    from service.api.server import EVENT_LOOP, guarded_protocol, raise_open_file_limit

    logging.basicConfig(level=settings.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    app = create_app(settings)
    # Room for every allowed connection plus the store, Zenoh and the rest of the process.
    raise_open_file_limit(settings.max_connections + 256)

    class Server(uvicorn.Server):
        """Stops cleanly on SIGINT or SIGTERM and then exits 0, instead of raising the signal again after."""

        @contextlib.contextmanager
        def capture_signals(self) -> Iterator[None]:
            previous = {sig: signal.signal(sig, self.handle_exit) for sig in (signal.SIGINT, signal.SIGTERM)}
            try:
                yield
            finally:
                for sig, handler in previous.items():
                    signal.signal(sig, handler)

    # A browser holding the page's event stream would otherwise keep a SIGTERM'd server waiting forever.
    server = Server(
        uvicorn.Config(
            app,
            host=settings.host,
            port=settings.port,
            log_level=settings.log_level,
            access_log=False,
            timeout_graceful_shutdown=5,
            loop=EVENT_LOOP,
            http=guarded_protocol(
                max_connections=settings.max_connections, max_client_connections=settings.max_client_connections,
                header_timeout=settings.header_timeout,
            ),
        )
    )
    server.run(sockets=[rest])
    if not server.started:
        raise CommandError("the service did not start (see the log above)", Exit.CANNOT_START)
    return int(Exit.OK)


def _value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def replay(argv: list[str]) -> int:
    """Rebuild a cell's memory from its observation log, optionally with other parameters or into a new cell.

    It works on the data folder directly, so it is refused (exit 4) while a server holds that folder: stop the
    server first. A missing memory file or cell, or an ``--into`` cell that exists, exits 1; a malformed
    ``--set`` exits 2.
    """
    p = parser(
        "artgrid replay",
        "Rebuild a cell's memory from its observation log: a fresh network + the log in order. With --set the\n"
        "network takes other parameters; with --into the result becomes a new cell (its log a copy of the\n"
        "source's), otherwise it replaces the cell's memory and configuration. The data folder must not be in\n"
        "use by a running server.",
    )
    add_cell(p, required=True, positional=True, what=" whose log is replayed")
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help=doc("parameter override, repeatable: rho1, rho2, beta1, beta2, ga2.vigilance, registration, ...",
                 default="none"),
    )
    p.add_argument("--into", metavar="NEWCELL", help=doc("write the result as a new cell", default="the cell itself"))
    p.add_argument(
        "--data-dir", type=Path, metavar="DIR", help=doc("data folder", env="ARTGRID_DATA_DIR", default="artgrid-data")
    )

    def body() -> int:
        args = p.parse_args(argv)
        return _replay(cell_of(p, args), args.overrides, args.into, args.data_dir)

    return run("artgrid replay", body)


def _replay(cell: str, override_args: list[str], into: str | None, data_dir: Path | None) -> int:
    from service.artgrid import ARTgrid, ARTgridConfig
    from service.core.replay import replay as replay_rows
    from service.perception.catalog import Catalog
    from service.store import SQLiteStore, encode

    overrides: dict[str, Any] = {}
    for item in override_args:
        key, sep, val = item.partition("=")
        if not sep or not key:
            raise CommandError(f"--set expects KEY=VALUE, got {item!r}", Exit.USAGE)
        overrides[key.strip()] = _value(val.strip())
    if data_dir is None:
        data_dir = Path(os.environ.get("ARTGRID_DATA_DIR") or "artgrid-data")
    if not (data_dir / "artgrid.sqlite3").exists():
        raise CommandError(f"no memory file in {data_dir}; give the data folder with --data-dir (ARTGRID_DATA_DIR)")
    try:
        store = SQLiteStore(data_dir)
    except (RuntimeError, OSError) as exc:  # StoreError and the folder's refusals are RuntimeErrors
        raise CommandError(str(exc), Exit.CANNOT_START) from None
    try:
        configs = dict(store.cells())
        if cell not in configs:
            raise CommandError(f"no cell named {cell!r} in {data_dir}")
        target = into or cell
        if into and into in configs:
            raise CommandError(f"cell {into!r} exists already; choose another --into")
        try:
            config = ARTgridConfig.from_dict(configs[cell]).with_overrides(overrides)
        except ValueError as exc:
            raise CommandError(f"--set: {exc}", Exit.USAGE) from None
        rows = list(store.log(cell))
        net = ARTgrid(config)
        events, _ = replay_rows(net, rows, Catalog.default())
        store.replace_cell(target, config.to_dict(), rows, encode(net.state_dict()))
        print(
            f"replayed {events} learning events of {cell!r} into {target!r}: "
            f"{net.n_ga1} Ga1 and {net.n_ga2} Ga2 categories"
        )
        if overrides:
            print("with " + ", ".join(f"{k}={v!r}" for k, v in overrides.items()))
    finally:
        store.close()
    return int(Exit.OK)


def store(argv: list[str]) -> int:
    """``artgrid store migrate|copy|leases``: administer a memory store (SQLite folder or PostgreSQL database).

    A store that cannot be used or a copy that is refused exits 1; a database that fails mid-way exits 3.
    """
    return run("artgrid store", lambda: _store(argv))


def _store(argv: list[str]) -> int:
    from service.settings import Settings

    p = parser(
        "artgrid store",
        "Administer a memory store: an SQLite data folder (sqlite:<folder>) or a PostgreSQL database "
        "(postgresql://user@host/db; password from --password-file, PGPASSWORD or ~/.pgpass).",
    )
    sub = p.add_subparsers(dest="action", required=True)
    ck = sub.add_parser(
        "check", help="load every cell of a data folder as the server would and list the cells that fail "
        "(the folder must not be in use by a running server)",
    )
    ck.add_argument(
        "--data-dir", type=Path, metavar="DIR", help=doc("data folder", env="ARTGRID_DATA_DIR", default="artgrid-data")
    )
    ck.add_argument(
        "--max-grid-side", type=int, metavar="N",
        help=doc("largest grid side accepted", env="ARTGRID_MAX_GRID_SIDE", default="512"),
    )
    store_help = doc("store address", env="ARTGRID_STORE", default="sqlite:<ARTGRID_DATA_DIR>")
    secret_help = doc("file whose first line is the PostgreSQL password", env="ARTGRID_STORE_PASSWORD_FILE",
                      default="PGPASSWORD or ~/.pgpass")  # fmt: skip
    m = sub.add_parser("migrate", help="upgrade a store of an older schema version to this ARTgrid's")
    m.add_argument("--store", metavar="ADDRESS", help=store_help)
    m.add_argument("--password-file", type=Path, metavar="FILE", help=secret_help)
    c = sub.add_parser(
        "copy", help="copy every cell (configuration, log, checkpoint) into another store, verified by replay"
    )
    c.add_argument("--from", dest="source", required=True, metavar="ADDRESS", help="store to read (required)")
    c.add_argument("--to", dest="target", required=True, metavar="ADDRESS",
                   help="store to write; its cells must be new (required)")  # fmt: skip
    c.add_argument("--password-file", type=Path, metavar="FILE", help=secret_help)
    ls = sub.add_parser("leases", help="list the live cell leases of a PostgreSQL store")
    ls.add_argument("--store", metavar="ADDRESS", help=store_help)
    ls.add_argument("--password-file", type=Path, metavar="FILE", help=secret_help)
    args = p.parse_args(argv)
    if args.action == "check":
        return _store_check(args.data_dir, args.max_grid_side)
    settings = Settings()
    password = args.password_file or settings.store_password_file
    if args.action == "copy":
        return _store_copy(args.source, args.target, password)
    address = args.store or settings.store_address()
    if args.action == "migrate":
        return _store_migrate(address, password)
    return _store_leases(address, password)


def _open(address: str, password_file: Path | None, **options: Any) -> Any:
    """Open a store for ``artgrid store``; one that cannot be used is a CommandError (exit 1)."""
    from service.store import StoreError, is_postgres, open_store

    try:
        if is_postgres(address):
            return open_store(address, password_file=password_file, **options)
        return open_store(address)
    except StoreError as exc:
        raise CommandError(str(exc), Exit.FAILED) from None


def _store_migrate(address: str, password_file: Path | None) -> int:
    from service.store import is_postgres

    opened = _open(address, password_file, migrate=True) if is_postgres(address) else _open(address, None)
    try:
        before, after = getattr(opened, "migrated", (None, None))
        if before is not None and 0 < before < after:
            print(f"migrated {opened.location} from version {before} to {after}")
        else:
            print(f"{opened.location} is up to date")
    finally:
        opened.close()
    return 0


def _store_leases(address: str, password_file: Path | None) -> int:
    from service.store import StoreUnavailableError, is_postgres

    if not is_postgres(address):
        print(f"{address} is an SQLite store: it has no leases (one file, one host)")
        return 0
    opened = _open(address, password_file)
    try:
        for pattern, instance, left in opened.holders():
            print(f"{pattern}\t{instance}\t{left:.1f} s")
    except StoreUnavailableError as exc:
        raise CommandError(str(exc), Exit.UNREACHABLE) from None
    finally:
        opened.close()
    return 0


def _store_copy(source: str, target: str, password_file: Path | None) -> int:
    """Copy every cell of ``source`` into ``target``; each copied memory must equal a replay of its log."""
    from service.store import StoreUnavailableError

    src = _open(source, password_file)
    try:
        dst = _open(target, password_file)
        try:
            _copy_cells(src, dst)
        except StoreUnavailableError as exc:
            raise CommandError(str(exc), Exit.UNREACHABLE) from None
        finally:
            dst.close()
    finally:
        src.close()
    return 0


def _copy_cells(src: Any, dst: Any) -> None:
    from service.artgrid import ARTgrid, ARTgridConfig
    from service.core.replay import load, replay, same_state
    from service.perception.catalog import Catalog
    from service.store import encode

    catalog = Catalog.default()
    cells = src.cells()
    clash = sorted({name for name, _ in dst.cells()} & {name for name, _ in cells})
    if clash:
        raise CommandError(f"{dst.location} has the cells {clash} already; nothing was copied")
    leased = dst.conflict([name for name, _ in cells])
    if leased is not None:
        raise CommandError(f"{leased}; stop the instances first")
    events = 0
    for name, config in cells:
        rows = list(src.log(name))
        replayed = ARTgrid(ARTgridConfig.from_dict(config))
        replay(replayed, rows, catalog)
        stored, _, _ = load(src, name, config, catalog)
        if not same_state(stored.state_dict(), replayed.state_dict()):
            raise CommandError(f"cell {name!r} of {src.location} differs from a replay of its log; nothing more "
                               "was copied (run 'artgrid replay' on it first)")  # fmt: skip
        dst.replace_cell(name, config, rows, encode(replayed.state_dict()))
        copied, count, _ = load(dst, name, config, catalog)
        moved = list(dst.log(name))
        if (
            count != len(rows)
            or [(r.ts, r.source, r.mode, r.objects, r.sequence) for r in moved]
            != [(r.ts, r.source, r.mode, r.objects, r.sequence) for r in rows]
            or not same_state(copied.state_dict(), replayed.state_dict())
        ):
            raise CommandError(f"cell {name!r} does not read back equal in {dst.location}")
        events += len(rows)
        print(f"{name}: {len(rows)} learning events, {replayed.n_ga1} Ga1 / {replayed.n_ga2} Ga2 categories")
    print(f"copied {len(cells)} cells ({events} learning events) from {src.location} to {dst.location}; "
          "each equals a replay of its log")  # fmt: skip


def _store_check(data_dir: Path | None, max_grid_side: int | None) -> int:
    from service.core.replay import Unloadable, load
    from service.perception.catalog import Catalog
    from service.store import SQLiteStore

    if data_dir is None:
        data_dir = Path(os.environ.get("ARTGRID_DATA_DIR") or "artgrid-data")
    side = max_grid_side or int(os.environ.get("ARTGRID_MAX_GRID_SIDE") or 512)
    if not (data_dir / "artgrid.sqlite3").exists():
        raise CommandError(f"no memory file in {data_dir}; give the data folder with --data-dir (ARTGRID_DATA_DIR)")
    try:
        folder = SQLiteStore(data_dir)
    except (RuntimeError, OSError) as exc:
        raise CommandError(str(exc), Exit.CANNOT_START) from None
    problems = 0
    catalog = Catalog.default()
    try:
        cells = folder.cells()
        for name, config in cells:
            try:
                _, events, _ = load(folder, name, config, catalog, max_grid_side=side)
            except Unloadable as exc:
                problems += 1
                print(f"{name}: QUARANTINED: {exc}")
            else:
                print(f"{name}: ok ({events} learning events)")
    finally:
        folder.close()
    print(f"{len(cells)} cell(s), {problems} with problems")
    return int(Exit.FAILED if problems else Exit.OK)


def router(argv: list[str]) -> int:
    """``artgrid router``: a Zenoh router in one process, for instances sharded behind it (see the README's
    "Several instances"). It prints ``ready`` once it listens and routes until SIGINT or SIGTERM (exit 0).

    It is Zenoh's own router engine, through the Python package, so nothing else needs installing. It checks no
    token (each instance checks its own), so a listen or connect locator beyond this host is refused unless
    ``--insecure`` is given: every instance behind the router is then as reachable as the router is. A bad
    locator exits 2, a listen port in use 4.
    """
    return run("artgrid router", lambda: _router(argv))


def _router(argv: list[str]) -> int:
    p = parser(
        "artgrid router",
        "Run a Zenoh router for ARTgrid instances sharded behind it: it prints 'ready' once it listens and routes "
        "until SIGINT or SIGTERM. It checks no token (each instance checks its own), so a locator beyond this "
        "host needs --insecure.",
    )
    p.add_argument("--listen", action="append", metavar="LOCATOR",
                   help=doc("where to listen, repeatable", env="ARTGRID_ROUTER_LISTEN",
                            default=DEFAULT_ROUTER_LISTEN))  # fmt: skip
    p.add_argument("--connect", action="append", default=[], metavar="LOCATOR",
                   help=doc("another router of the mesh, repeatable", default="none"))  # fmt: skip
    p.add_argument("--insecure", action="store_true",
                   help=doc("allow locators beyond this host (the router checks no token)"))  # fmt: skip
    args = p.parse_args(argv)
    listen: list[str] = args.listen or [
        v.strip() for v in (os.environ.get("ARTGRID_ROUTER_LISTEN") or DEFAULT_ROUTER_LISTEN).split(",") if v.strip()
    ]
    if not listen:
        raise CommandError("ARTGRID_ROUTER_LISTEN names no locator; give one or more, comma-separated", Exit.USAGE)
    import zenoh

    from schemas.session import zenoh_config

    zenoh.init_log_from_env_or("error")
    try:
        config = zenoh_config("router", args.connect, listen)
    except zenoh.ZError as exc:
        raise CommandError(f"bad Zenoh locator: {_zenoh_text(exc)}; fix --listen or --connect", Exit.USAGE) from None
    if not args.insecure:
        for flag, locators in (("listen on", listen), ("connect to", args.connect)):
            for locator in locators:
                if not _locator_is_loopback(locator):
                    raise CommandError(
                        f"refusing to {flag} non-loopback endpoint {locator}: the router checks no token, so every "
                        "instance behind it would be reachable from the network; pass --insecure to mean it",
                        Exit.USAGE,
                    )
    for locator, host, port, kind in _listeners(listen):
        _bind(host, port, f"--listen (now {locator})", kind).close()
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        raise CommandError(
            f"cannot listen on {', '.join(listen)}: {_zenoh_text(exc)}; change --listen", Exit.CANNOT_START
        ) from None
    try:
        print("ready", flush=True)
        print(f"artgrid router: listening on {', '.join(listen)}", file=sys.stderr, flush=True)
        # Woken twice a second: Python runs a signal's handler on the main thread, but the kernel may deliver
        # SIGTERM to one of Zenoh's threads, and a wait without a timeout would then never return to run it (a
        # router that ignored SIGTERM now and then).
        while not stop.wait(0.5):
            pass
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return int(Exit.OK)
