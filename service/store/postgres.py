"""Durable memory in a PostgreSQL database that instances on several hosts share (psycopg 3 with its pool).

The tables are those of the SQLite store in spirit (:mod:`service.store.sqlite`): ``cells``, the append-only
``observations`` log, ``checkpoints`` (the state as ``bytea``) and ``cameras``; each learning event is committed
in one transaction (a group commit puts several in one), and the service acknowledges it only after the commit
returns. Two more tables:

- ``artgrid_schema`` holds the schema version. An empty database gets the current schema when first opened; a
  database of an *older* version is refused until ``artgrid store migrate`` upgrades it, one of a *newer* version
  (written by a later ARTgrid) is refused with one line.
- ``leases``: which instance owns which cells. An instance that opens the store for serving :meth:`claims
  <PostgresStore.claim>` its ``--cells`` patterns: one row per pattern with the instance name, a random session id
  and an expiry on the *database's* clock, renewed by a background thread every third of the lease time, and at
  least every ``RENEW_MAX`` seconds (so that after a database restart the lease is tied to the new run of the
  server within seconds, and an owner that dies after the restart is noticed at once, not at expiry). The
  claim runs under a table lock; it first deletes expired rows, then refuses (or, as a standby, waits) while a
  live row of another session has an overlapping pattern. Every write transaction begins by checking, with a
  shared row lock, that this session's lease is still live (a fence): a takeover deletes a lease only once no
  write holding it is in flight, and an instance whose lease is gone can never write again. So two instances
  never write one cell, whatever the Zenoh network sees, and a cell whose owner died can be taken over by any
  instance whose patterns match, from the database alone, once the lease has expired.

  An instance also keeps one connection of its own for the lease: it claims and renews over it, and on it holds
  a session-level advisory lock under a random key recorded in its lease rows (``lock_key``), with the run of the
  server it holds it on (``locked_on``, ``pg_postmaster_start_time()``; each renewal takes the lock again and
  writes the run anew). When its process dies (SIGKILL, a crash, the OOM killer) its host closes that connection,
  the server ends the backend, and the lock is gone at once. A lease recorded as locked on *this* run of the server
  whose lock nobody holds has lost its holder, and ends then and there as if expired: a waiting standby takes it
  over within a poll (``CLAIM_POLL``), and an instance started afterwards is not refused. If the holder still lives
  (its lease connection alone was cut), the fence keeps its writes out and its next renewal finds the lease gone.
  A lost host, a frozen process or a network split close no connection (until the server's TCP keepalive gives
  up on it): their leases end by expiry, and so does every lease after a database restart (every lock is gone,
  nobody died) until its holder renews it.

Where the password comes from, in order: the ``password_file`` (``--store-password-file``, first line), the
address itself, then libpq's own sources (``PGPASSWORD``, ``PGPASSFILE`` / ``~/.pgpass``); the other libpq
variables (``PGHOST``, ``PGSSLMODE``, ...) apply as usual.

A failure of the database (connection lost, server restarting, pool exhausted for ``pool_timeout`` seconds) is
raised as :class:`~service.store.base.StoreUnavailableError`; the pool checks each connection before lending it
and reconnects, so the service recovers by itself when the database returns.
"""

from __future__ import annotations

import contextlib
import json
import logging
import re
import secrets
import threading
import time
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Final

import psycopg
from psycopg.rows import dict_row
from psycopg_pool import ConnectionPool

from service.patterns import patterns_overlap
from service.store.base import (
    Append,
    Checkpoint,
    LeaseConflict,
    LeaseLost,
    LoggedObject,
    LogRow,
    Store,
    StoreError,
    StoreUnavailableError,
    dump_objects,
    load_objects,
)

__all__ = ["SCHEMA_VERSION", "PostgresStore", "schema_version"]

log = logging.getLogger(__name__)

#: The schema this code reads and writes.
SCHEMA_VERSION: Final = 3
#: The steps from one version to the next: ``_MIGRATIONS[v]`` turns version v - 1 into v.
_MIGRATIONS: Final[dict[int, tuple[str, ...]]] = {
    1: (
        """CREATE TABLE cells (
            name    text PRIMARY KEY,
            config  text NOT NULL,
            created double precision NOT NULL
        )""",
        """CREATE TABLE observations (
            id       bigint GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
            cell     text NOT NULL,
            ts       double precision NOT NULL,
            source   text NOT NULL,
            mode     text NOT NULL,
            objects  text NOT NULL,
            sequence text
        )""",
        "CREATE INDEX observations_cell ON observations (cell, id)",
        """CREATE TABLE checkpoints (
            cell     text PRIMARY KEY,
            event_id bigint NOT NULL,
            events   bigint NOT NULL,
            ts       double precision NOT NULL,
            state    bytea NOT NULL
        )""",
        "CREATE TABLE cameras (cell text PRIMARY KEY, setup bytea NOT NULL)",
    ),
    2: (
        """CREATE TABLE leases (
            pattern  text NOT NULL,
            instance text NOT NULL,
            session  uuid NOT NULL,
            expires  timestamptz NOT NULL,
            PRIMARY KEY (session, pattern)
        )""",
    ),
    3: (
        "ALTER TABLE leases ADD COLUMN lock_key integer",
        "ALTER TABLE leases ADD COLUMN locked_on timestamptz",
    ),
}
#: Key of the advisory lock that serialises schema creation and migration between instances.
_SCHEMA_LOCK: Final = 0x61727467  # "artg"
#: First key of the advisory locks that lease connections hold (the second one is the lease's ``lock_key``).
_LEASE_LOCK: Final = 0x61726C73  # "arls"


def _locked_on(key: str) -> str:
    """SQL: take the lease lock ``key`` (a no-op while this connection holds it) and give the run of the server it
    is held on; NULL when another backend holds that key (an old connection of ours the server has not ended yet, a
    clash of random keys): that lease then ends by expiry only."""
    return f"CASE WHEN pg_try_advisory_lock({_LEASE_LOCK}, {key}) THEN pg_postmaster_start_time() END"


#: SQL, of a lease row ``l``: its holder took its lock on this run of the server, and nobody holds it now, so the
#: holder's lease connection has closed (its process died, or its host closed it).
_GONE: Final = (
    "(l.locked_on = pg_postmaster_start_time() AND NOT EXISTS (SELECT 1 FROM pg_locks k "
    f"WHERE k.locktype = 'advisory' AND k.classid = {_LEASE_LOCK} AND k.objid = l.lock_key::oid "
    "AND k.objsubid = 2 AND k.granted "
    "AND k.database = (SELECT oid FROM pg_database WHERE datname = current_database())))"
)
#: Seconds between two looks of a waiting claim at the leases that block it (at most; it also wakes at expiry).
CLAIM_POLL: Final = 0.1
#: Longest time between two renewals of a lease, whatever the lease time (one short UPDATE each).
RENEW_MAX: Final = 5.0
_PASSWORD_IN_URL = re.compile(r"(://[^:/@]*):[^@/]*@")


def _hide_password(url: str) -> str:
    return _PASSWORD_IN_URL.sub(r"\1:***@", url)


def _read_password(path: Path) -> str:
    try:
        lines = path.read_text(encoding="utf-8").strip().splitlines()
    except OSError as exc:
        raise StoreError(f"cannot read the store password file {path}: {exc.strerror}") from None
    if not lines or not lines[0].strip():
        raise StoreError(f"the store password file {path} is empty")
    return lines[0].strip()


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def schema_version(conn: psycopg.Connection[Any]) -> int | None:
    """The version recorded in the database; 0 for an empty one, None for one with other tables of these names."""
    have = {
        r[0]
        for r in conn.execute(
            "SELECT table_name FROM information_schema.tables WHERE table_schema = current_schema()"
        ).fetchall()
    }
    if "artgrid_schema" in have:
        row = conn.execute("SELECT max(version) FROM artgrid_schema").fetchone()
        return int(row[0]) if row and row[0] is not None else 0
    if have & {"cells", "observations", "checkpoints", "leases"}:
        return None
    return 0


def _upgrade(conn: psycopg.Connection[Any], current: int, target: int) -> None:
    if current == 0:
        conn.execute("CREATE TABLE artgrid_schema (version integer NOT NULL)")
        conn.execute("INSERT INTO artgrid_schema (version) VALUES (0)")
    for version in range(current + 1, target + 1):
        for statement in _MIGRATIONS[version]:
            conn.execute(statement)
    conn.execute("UPDATE artgrid_schema SET version = %s", (target,))


class PostgresStore(Store):
    """A PostgreSQL database as the memory of cells.

    Parameters
    ----------
    url
        ``postgresql://user@host:port/dbname`` (any libpq connection string works).
    password_file
        File whose first line is the password (keeps it out of the address, ``ps`` and the environment).
    lease_seconds
        How long a lease lives without renewal: a standby takes a dead owner's cells over after at most this.
    pool_size
        Most connections this instance opens.
    pool_timeout
        Seconds a call waits for a connection before it fails as unavailable.
    migrate
        Bring an older schema up to date instead of refusing it (``artgrid store migrate``).
    """

    shared = True

    def __init__(
        self,
        url: str,
        *,
        password_file: Path | None = None,
        lease_seconds: float = 10.0,
        pool_size: int = 4,
        pool_timeout: float = 5.0,
        connect_timeout: float = 5.0,
        migrate: bool = False,
    ) -> None:
        if not lease_seconds > 0:
            raise StoreError(f"the lease time must be positive, got {lease_seconds}")
        self.url = url
        self.lease_seconds = float(lease_seconds)
        kwargs: dict[str, Any] = {"connect_timeout": max(1, round(connect_timeout))}
        if password_file is not None:
            kwargs["password"] = _read_password(password_file)
        self._kwargs = kwargs
        try:
            with psycopg.connect(url, **kwargs) as conn:  # the real reason of a refusal, in one line
                self.migrated = self._prepare(conn, migrate)
        except psycopg.Error as exc:
            raise StoreError(f"cannot use the PostgreSQL store {self.location}: {_one_line(exc)}") from None
        # A short reconnect_timeout: the pool gives a failed reconnection up after 2 s and starts afresh on the next
        # request, so the service is back within seconds of the database (the pool's backoff would grow instead).
        self._pool: ConnectionPool[psycopg.Connection[Any]] = ConnectionPool(
            url,
            min_size=1,
            max_size=max(1, pool_size),
            kwargs=kwargs,
            open=False,
            timeout=pool_timeout,
            check=ConnectionPool.check_connection,
            reconnect_timeout=2.0,
            name="artgrid-store",
        )
        try:
            self._pool.open(wait=True, timeout=max(connect_timeout, 1.0))
        except psycopg.Error as exc:
            self._pool.close()
            raise StoreError(f"cannot use the PostgreSQL store {self.location}: {_one_line(exc)}") from None
        self._session: uuid.UUID | None = None
        self._instance = ""
        self._patterns: list[str] = []
        self._renewer: threading.Thread | None = None
        self._stop = threading.Event()
        self.lost = False
        #: this instance's own connection for the lease: claims and renewals run on it, and it holds the advisory
        #: lock that tells the others this instance is still connected (see the module's text)
        self._lease_conn: psycopg.Connection[Any] | None = None
        self._lease_mutex = threading.Lock()
        self._announced = ""

    # -- schema ---------------------------------------------------------------------------------------------------

    def _prepare(self, conn: psycopg.Connection[Any], migrate: bool) -> tuple[int, int]:
        with conn.transaction():
            conn.execute("SELECT pg_advisory_xact_lock(%s)", (_SCHEMA_LOCK,))
            version = schema_version(conn)
            if version is None:
                raise StoreError(
                    f"{self.location} is not an ARTgrid database: it has tables named like ours but no "
                    "artgrid_schema table (choose another database)"
                )
            if version > SCHEMA_VERSION:
                raise StoreError(
                    f"the PostgreSQL store {self.location} has schema version {version}, newer than this "
                    f"ARTgrid's {SCHEMA_VERSION}: upgrade ARTgrid to use it"
                )
            if 0 < version < SCHEMA_VERSION and not migrate:
                raise StoreError(
                    f"the PostgreSQL store {self.location} has schema version {version}, older than this ARTgrid's "
                    f"{SCHEMA_VERSION}: run 'artgrid store migrate --store <address>' first"
                )
            if version < SCHEMA_VERSION:
                _upgrade(conn, version, SCHEMA_VERSION)
            return version, SCHEMA_VERSION

    @property
    def location(self) -> str:
        return _hide_password(self.url)

    # -- plumbing -------------------------------------------------------------------------------------------------

    @contextmanager
    def _conn(self) -> Iterator[psycopg.Connection[Any]]:
        """A pooled connection inside one transaction (committed on success); database failures become 503s."""
        try:
            with self._pool.connection() as conn, conn.transaction():
                yield conn
        except StoreError:
            raise
        except psycopg.Error as exc:
            full = isinstance(exc, psycopg.errors.DiskFull)  # SQLSTATE 53100: the server's disk is full
            raise StoreUnavailableError(f"the PostgreSQL store failed ({_one_line(exc)})", disk_full=full) from exc

    @contextmanager
    def _tx(self) -> Iterator[psycopg.Connection[Any]]:
        """A write transaction that first checks, and holds, this instance's lease (when it claimed one)."""
        with self._conn() as conn:
            if self._session is not None:
                row = conn.execute(
                    "SELECT 1 FROM leases WHERE session = %s AND expires > now() LIMIT 1 FOR SHARE",
                    (self._session,),
                ).fetchone()
                if row is None:
                    raise LeaseLost(
                        f"the lease of instance {self._instance!r} on the database expired or was taken over; "
                        "it may no longer write these cells"
                    )
            yield conn

    def close(self) -> None:
        self.release()
        self._pool.close()

    # -- cells ----------------------------------------------------------------------------------------------------

    def cells(self) -> list[tuple[str, dict[str, Any]]]:
        with self._conn() as conn:
            rows = conn.execute("SELECT name, config FROM cells ORDER BY name").fetchall()
        return [(r[0], json.loads(r[1])) for r in rows]

    def create_cell(self, name: str, config: dict[str, Any]) -> bool:
        with self._tx() as conn:
            cur = conn.execute(
                "INSERT INTO cells (name, config, created) VALUES (%s, %s, %s) ON CONFLICT (name) DO NOTHING",
                (name, json.dumps(config, allow_nan=False), time.time()),
            )
            return cur.rowcount == 1

    def delete_cell(self, name: str) -> None:
        with self._tx() as conn:
            self._forget(conn, name)
            conn.execute("DELETE FROM cameras WHERE cell = %s", (name,))
            conn.execute("DELETE FROM cells WHERE name = %s", (name,))

    @staticmethod
    def _forget(conn: psycopg.Connection[Any], name: str) -> None:
        conn.execute("DELETE FROM observations WHERE cell = %s", (name,))
        conn.execute("DELETE FROM checkpoints WHERE cell = %s", (name,))

    def reset_cell(self, name: str) -> None:
        with self._tx() as conn:
            self._forget(conn, name)

    def replace_cell(self, name: str, config: dict[str, Any], log: Sequence[LogRow], state: bytes) -> int:
        with self._tx() as conn:
            self._forget(conn, name)
            conn.execute("DELETE FROM cells WHERE name = %s", (name,))
            conn.execute(
                "INSERT INTO cells (name, config, created) VALUES (%s, %s, %s)",
                (name, json.dumps(config, allow_nan=False), time.time()),
            )
            last = 0
            for row in log:
                last = self._insert(conn, name, row.objects, row.sequence, row.source, row.ts, row.mode)
            self._put_checkpoint(conn, name, last, len(log), state)
            return last

    # -- the log --------------------------------------------------------------------------------------------------

    @staticmethod
    def _insert(
        conn: psycopg.Connection[Any],
        cell: str,
        objects: Sequence[LoggedObject],
        sequence: Sequence[int] | None,
        source: str,
        ts: float,
        mode: str,
    ) -> int:
        row = conn.execute(
            "INSERT INTO observations (cell, ts, source, mode, objects, sequence) "
            "VALUES (%s, %s, %s, %s, %s, %s) RETURNING id",
            (cell, ts, source, mode, dump_objects(objects), None if sequence is None else json.dumps(list(sequence))),
        ).fetchone()
        assert row is not None
        return int(row[0])

    @staticmethod
    def _put_checkpoint(conn: psycopg.Connection[Any], cell: str, event_id: int, events: int, state: bytes) -> None:
        conn.execute(
            "INSERT INTO checkpoints (cell, event_id, events, ts, state) VALUES (%s, %s, %s, %s, %s) "
            "ON CONFLICT (cell) DO UPDATE SET event_id = EXCLUDED.event_id, events = EXCLUDED.events, "
            "ts = EXCLUDED.ts, state = EXCLUDED.state",
            (cell, event_id, events, time.time(), state),
        )

    def append(
        self,
        cell: str,
        objects: Sequence[LoggedObject],
        sequence: Sequence[int] | None,
        *,
        source: str,
        events: int,
        checkpoint: bytes | None = None,
        ts: float | None = None,
    ) -> int:
        with self._tx() as conn:
            oid = self._insert(conn, cell, objects, sequence, source, time.time() if ts is None else ts, "learn")
            if checkpoint is not None:
                self._put_checkpoint(conn, cell, oid, events, checkpoint)
            return oid

    def append_many(self, entries: Sequence[Append]) -> list[int]:
        """Commit several learning events in one transaction, in order; returns their log ids."""
        ids: list[int] = []
        with self._tx() as conn:
            for e in entries:
                oid = self._insert(conn, e.cell, e.objects, e.sequence, e.source,
                                   time.time() if e.ts is None else e.ts, "learn")  # fmt: skip
                if e.checkpoint is not None:
                    self._put_checkpoint(conn, e.cell, oid, e.events, e.checkpoint)
                ids.append(oid)
        return ids

    def write_checkpoint(self, cell: str, event_id: int, events: int, state: bytes) -> None:
        with self._tx() as conn:
            self._put_checkpoint(conn, cell, event_id, events, state)

    def offer_checkpoint(self, cell: str, event_id: int, events: int, state: bytes) -> bool:
        """Store the checkpoint if row ``event_id`` is still the cell's ``events``-th (see :class:`Store`)."""
        with self._tx() as conn:
            # FOR SHARE: a reset, delete or import deletes this row first, so it waits for this transaction (and
            # then deletes the checkpoint too), or this one waits for it and finds the row gone.
            own = conn.execute(
                "SELECT 1 FROM observations WHERE id = %s AND cell = %s FOR SHARE", (event_id, cell)
            ).fetchone()
            if own is None:
                return False
            row = conn.execute(
                "SELECT count(*) FROM observations WHERE cell = %s AND id <= %s", (cell, event_id)
            ).fetchone()
            if row is None or int(row[0]) != events:
                return False
            cur = conn.execute(
                "INSERT INTO checkpoints (cell, event_id, events, ts, state) VALUES (%s, %s, %s, %s, %s) "
                "ON CONFLICT (cell) DO UPDATE SET event_id = EXCLUDED.event_id, events = EXCLUDED.events, "
                "ts = EXCLUDED.ts, state = EXCLUDED.state WHERE EXCLUDED.event_id > checkpoints.event_id",
                (cell, event_id, events, time.time(), state),
            )
            return cur.rowcount == 1

    def checkpoint(self, cell: str) -> Checkpoint | None:
        with self._conn() as conn:
            r = conn.execute("SELECT event_id, events, state FROM checkpoints WHERE cell = %s", (cell,)).fetchone()
        return None if r is None else Checkpoint(int(r[0]), int(r[1]), bytes(r[2]))

    def log(self, cell: str, after: int = 0) -> Iterator[LogRow]:
        last = after
        while True:
            with self._conn() as conn, conn.cursor(row_factory=dict_row) as cur:
                rows = cur.execute(
                    "SELECT * FROM observations WHERE cell = %s AND id > %s ORDER BY id LIMIT 500", (cell, last)
                ).fetchall()
            if not rows:
                return
            for r in rows:
                seq = None if r["sequence"] is None else tuple(int(i) for i in json.loads(r["sequence"]))
                yield LogRow(int(r["id"]), r["cell"], r["ts"], r["source"], r["mode"], load_objects(r["objects"]), seq)
            last = int(rows[-1]["id"])

    def last_id(self, cell: str) -> int:
        with self._conn() as conn:
            row = conn.execute("SELECT max(id) FROM observations WHERE cell = %s", (cell,)).fetchone()
        return 0 if row is None or row[0] is None else int(row[0])

    # -- the camera -----------------------------------------------------------------------------------------------

    def camera(self, cell: str) -> bytes | None:
        with self._conn() as conn:
            row = conn.execute("SELECT setup FROM cameras WHERE cell = %s", (cell,)).fetchone()
        return None if row is None else bytes(row[0])

    def set_camera(self, cell: str, setup: bytes) -> None:
        with self._tx() as conn:
            conn.execute(
                "INSERT INTO cameras (cell, setup) VALUES (%s, %s) "
                "ON CONFLICT (cell) DO UPDATE SET setup = EXCLUDED.setup",
                (cell, setup),
            )

    # -- leases ---------------------------------------------------------------------------------------------------

    def holders(self) -> list[tuple[str, str, float]]:
        """The live leases: (pattern, instance, seconds left), by instance; a lease whose holder is gone from the
        database (see the module's text) is not live, however long it has left."""
        with self._conn() as conn:
            rows = conn.execute(
                "SELECT pattern, instance, extract(epoch FROM expires - now()) FROM leases l "
                f"WHERE expires > now() AND NOT {_GONE} ORDER BY instance, pattern"
            ).fetchall()
        return [(r[0], r[1], float(r[2])) for r in rows]

    def conflict(self, patterns: Sequence[str]) -> str | None:
        """Why a live lease of another instance forbids ``patterns``, or None (reads only; nothing is taken)."""
        for pattern, instance, left in self.holders():
            for mine in patterns:
                if patterns_overlap(mine, pattern):
                    return (
                        f"cells {mine!r} overlap cells {pattern!r} leased in the database to the instance "
                        f"{instance!r} for {max(left, 0.0):.1f} s more; one writer per cell: stop that instance, "
                        "choose other --cells, or start this one with --standby to take over when its lease ends"
                    )
        return None

    def claim(self, instance: str, patterns: Sequence[str], *, wait: float = 0.0) -> None:
        if self._session is not None:
            raise RuntimeError("this store has claimed its cells already")
        deadline = time.monotonic() + max(0.0, wait)
        with self._lease_mutex:
            try:
                while True:
                    session = uuid.uuid4()
                    blocking = self._try_claim(instance, patterns, session)
                    if not blocking:
                        break
                    pattern, holder, left = blocking[0]
                    message = (
                        f"cells {patterns[0] if len(patterns) == 1 else list(patterns)!r} overlap cells {pattern!r} "
                        f"leased in the database to the live instance {holder!r} ({left:.1f} s left)"
                    )
                    now = time.monotonic()
                    if now >= deadline:
                        raise LeaseConflict(
                            message + "; one writer per cell: stop that instance or choose other --cells"
                        )
                    if self._announced != holder:
                        log.warning("%s: waiting for the lease to end", message)
                        self._announced = holder
                    # Wake when the first blocking lease expires (on the database's clock), and meanwhile look
                    # often enough to see its holder's lease connection close.
                    soonest = min(left for _, _, left in blocking)
                    time.sleep(max(0.0, min(soonest, CLAIM_POLL, deadline - now)))
            except LeaseConflict:
                raise  # the lease connection stays open for the next try of a standby
            except BaseException:
                self._lease_close()
                raise
        self._session = session
        self._instance = instance
        self._patterns = list(patterns)
        self._stop.clear()
        self.lost = False
        self._renewer = threading.Thread(target=self._renew_loop, name="artgrid-lease", daemon=True)
        self._renewer.start()
        log.info("leased cells %s in %s for instance %r", list(patterns), self.location, instance)

    def _lease(self) -> psycopg.Connection[Any]:
        """This instance's own connection for the lease (opened again when it broke)."""
        conn = self._lease_conn
        if conn is not None and not conn.closed and not conn.broken:
            return conn
        self._lease_close()
        try:
            conn = psycopg.connect(self.url, autocommit=True, **self._kwargs)
            # An idle-session limit of the server would end it between two renewals: the owner would look gone.
            with contextlib.suppress(psycopg.errors.UndefinedObject):  # servers before 14 have no such limit
                conn.execute("SET idle_session_timeout = 0")
        except psycopg.Error as exc:
            raise StoreUnavailableError(f"the PostgreSQL store failed ({_one_line(exc)})") from exc
        self._lease_conn = conn
        return conn

    def _try_claim(self, instance: str, patterns: Sequence[str], session: uuid.UUID) -> list[tuple[str, str, float]]:
        """One attempt, on the lease connection: the leases that still block ``patterns`` (none: ours now)."""
        conn = self._lease()
        try:
            with conn.transaction():
                # SHARE ROW EXCLUSIVE conflicts with itself (one claim at a time) and with renewals. Deleting a
                # lease waits for every write transaction still holding it (they lock it FOR SHARE).
                conn.execute("LOCK TABLE leases IN SHARE ROW EXCLUSIVE MODE")
                ended = conn.execute(
                    f"DELETE FROM leases l WHERE expires <= now() OR {_GONE} "
                    "RETURNING instance, pattern, expires > now()"
                ).fetchall()
                live = conn.execute(
                    "SELECT pattern, instance, extract(epoch FROM expires - now()) FROM leases"
                ).fetchall()
                blocking = [(p, i, float(left)) for p, i, left in live if any(patterns_overlap(m, p) for m in patterns)]
                if not blocking:
                    key = secrets.randbelow(2**31)
                    conn.execute(
                        "INSERT INTO leases (pattern, instance, session, expires, lock_key, locked_on) "
                        f"SELECT p, %s, %s, now() + make_interval(secs => %s), %s, {_locked_on('%s::integer')} "
                        "FROM unnest(%s::text[]) AS p",
                        (instance, session, self.lease_seconds, key, key, list(dict.fromkeys(patterns))),
                    )
        except psycopg.Error as exc:
            self._lease_close()
            raise StoreUnavailableError(f"the PostgreSQL store failed ({_one_line(exc)})") from exc
        gone: dict[str, list[str]] = {}
        for holder, pattern, early in ended:
            if early:
                gone.setdefault(holder, []).append(pattern)
        for holder, held in gone.items():
            log.warning(
                "the instance %r holding cells %s is gone from the database (its lease connection closed): "
                "its lease is ended without waiting for it to expire",
                holder,
                sorted(held),
            )
        return blocking

    @property
    def lease_backend(self) -> int | None:
        """The server process id of this instance's lease connection (ending it ends the lease)."""
        conn = self._lease_conn
        return None if conn is None or conn.closed else int(conn.info.backend_pid)

    def _lease_close(self) -> None:
        conn, self._lease_conn = self._lease_conn, None
        if conn is not None:
            with contextlib.suppress(psycopg.Error):
                conn.close()  # ends the backend, and so its advisory lock

    def renew(self) -> bool:
        """Extend this session's lease by the lease time; False when it is gone (taken over)."""
        session = self._session
        if session is None:
            return False
        with self._lease_mutex:
            for attempt in (1, 2):  # a lease connection found broken is opened again at once
                try:
                    # The lock is taken again on every renewal (a no-op while held): after a database restart,
                    # or over a new connection, the lease is tied to this run of the server once more.
                    cur = self._lease().execute(
                        "UPDATE leases SET expires = now() + make_interval(secs => %s), "
                        f"locked_on = {_locked_on('lock_key')} WHERE session = %s",
                        (self.lease_seconds, session),
                    )
                    return cur.rowcount > 0
                except psycopg.Error as exc:
                    self._lease_close()
                    if attempt == 2:
                        raise StoreUnavailableError(f"the PostgreSQL store failed ({_one_line(exc)})") from exc
        raise AssertionError("unreachable")

    def _renew_loop(self) -> None:
        while not self._stop.wait(min(self.lease_seconds / 3, RENEW_MAX)):
            try:
                alive = self.renew()
            except StoreUnavailableError as exc:
                log.warning("cannot renew the lease (%s); writes stop if it expires", exc)
                continue
            if not alive:
                self.lost = True
                message = f"the database lease of instance {self._instance!r} was taken over by another instance"
                log.error("%s: this instance no longer writes its cells", message)
                if self.on_lost is not None:
                    self.on_lost(message)
                return

    def release(self) -> None:
        session, self._session = self._session, None
        self._stop.set()
        if self._renewer is not None and self._renewer is not threading.current_thread():
            self._renewer.join(timeout=10)
        self._renewer = None
        with self._lease_mutex:
            try:
                if session is not None:
                    with self._conn() as conn:
                        conn.execute("DELETE FROM leases WHERE session = %s", (session,))
            except StoreUnavailableError as exc:
                log.warning("could not give the lease back (%s); it expires in %.0f s", exc, self.lease_seconds)
            finally:
                self._lease_close()
