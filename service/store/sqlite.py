"""Durable memory of every cell: one SQLite file in WAL mode with ``synchronous=FULL``.

Design (decided): writing every category's weights on every learning event would cost up to
1000 categories x 200 x 200 float32 per level per event, so a cell's memory is persisted as
**log + checkpoints**:

- ``observations`` is the append-only log of learning events: the resolved objects (after detection for
  images, so a replay needs no image), the assembly sequence, the mode, a timestamp and the source
  (``rest``, ``zenoh``, ``import``, ...). Recognitions change nothing and are not logged.
- ``checkpoints`` keeps, per cell, the latest whole network state (an ``.npz`` blob, see
  :mod:`service.store.snapshot`) together with the id of the last log row it includes.
- Each learning event is **one transaction** (its log row; a group commit puts several in one); the service
  replies only after the commit returns. Every ``checkpoint_every`` events the hub writes a new checkpoint in a
  transaction of its own, afterwards and off the learning path, with :meth:`SQLiteStore.offer_checkpoint`, which
  keeps it only while the log row it covers is still the cell's. A clean shutdown writes a checkpoint of every
  cell.
- On start a cell is the latest checkpoint plus the log rows after it, applied in order. The network is
  deterministic, so the loaded memory equals a replay of the whole log by construction (and a test kills the
  server with SIGKILL to check it).

Reset and delete remove a cell's log and checkpoint in one transaction (they are explicit requests to forget).
Import writes the imported log and state as the cell's new log and checkpoint, also in one transaction.

All methods are synchronous and serialised by one lock: the hub calls them from worker threads. A refusal of
SQLite (full disk, I/O error, a lock held too long) is raised as
:class:`~service.store.base.StoreUnavailableError`, chained to the ``sqlite3`` error.
"""

from __future__ import annotations

import contextlib
import json
import os
import sqlite3
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from service.store.base import (
    Append,
    Checkpoint,
    LoggedObject,
    LogRow,
    Store,
    StoreError,
    StoreUnavailableError,
    dump_objects,
    load_objects,
)
from service.store.lock import DataDirInUse, DataDirLock, DataDirUnusable

__all__ = ["DB_NAME", "SCHEMA_VERSION", "SQLiteStore"]

DB_NAME = "artgrid.sqlite3"
#: The schema version, kept in SQLite's ``user_version``; a file of a newer version is refused.
SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS cells (
    name    TEXT PRIMARY KEY,
    config  TEXT NOT NULL,
    created REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS observations (
    id       INTEGER PRIMARY KEY AUTOINCREMENT,
    cell     TEXT NOT NULL,
    ts       REAL NOT NULL,
    source   TEXT NOT NULL,
    mode     TEXT NOT NULL,
    objects  TEXT NOT NULL,
    sequence TEXT
);
CREATE INDEX IF NOT EXISTS observations_cell ON observations (cell, id);
CREATE TABLE IF NOT EXISTS cameras (
    cell  TEXT PRIMARY KEY,
    setup BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS checkpoints (
    cell     TEXT PRIMARY KEY,
    event_id INTEGER NOT NULL,
    events   INTEGER NOT NULL,
    ts       REAL NOT NULL,
    state    BLOB NOT NULL
);
"""

#: The columns each table must have; a file whose tables lack them belongs to something else.
_COLUMNS = {
    "cells": {"name", "config", "created"},
    "observations": {"id", "cell", "ts", "source", "mode", "objects", "sequence"},
    "checkpoints": {"cell", "event_id", "events", "ts", "state"},
    "cameras": {"cell", "setup"},
}


def _writable(folder: Path) -> bool:
    """Whether a file can be created in ``folder`` (tried, not guessed from mode bits, which root ignores)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".artgrid-probe-", dir=folder)
    except OSError:
        return False
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(name)
    return True


def _row(r: sqlite3.Row) -> LogRow:
    try:
        seq = None if r["sequence"] is None else tuple(int(i) for i in json.loads(r["sequence"]))
        return LogRow(r["id"], r["cell"], r["ts"], r["source"], r["mode"], load_objects(r["objects"]), seq)
    except (ValueError, TypeError, IndexError, KeyError) as exc:  # json.JSONDecodeError is a ValueError
        raise ValueError(f"log row {r['id']} is malformed ({exc})") from None


class SQLiteStore(Store):
    """The SQLite file ``<data_dir>/artgrid.sqlite3``.

    Parameters
    ----------
    data_dir : Path
        Created when missing.
    reader : bool
        Open the file read-only beside the process that owns the folder (no folder lock, nothing written): the
        recognize worker processes follow the log this way (:mod:`service.core.readers`). The file must exist.
    """

    def __init__(self, data_dir: Path, *, reader: bool = False) -> None:
        self.path = data_dir / DB_NAME
        self._lock = threading.Lock()
        self._folder: DataDirLock | None = None
        if reader:
            try:
                # mode=ro: a reader can neither write nor create the file; WAL lets it read beside the writer.
                self._db = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True, check_same_thread=False,
                                           isolation_level=None, timeout=30.0)
                self._db.row_factory = sqlite3.Row
                self._db.execute("PRAGMA busy_timeout=30000")
            except sqlite3.Error as exc:
                raise StoreError(f"cannot read {self.path} ({exc})") from None
            return
        # The folder's lock first: a second process on one memory file would lose acknowledged learns.
        self._folder = DataDirLock(data_dir)
        try:
            self._folder.acquire()
        except (DataDirInUse, DataDirUnusable) as exc:
            raise StoreError(str(exc)) from None
        try:
            # isolation_level=None: transactions are explicit (BEGIN IMMEDIATE ... COMMIT) so one learning event
            # is exactly one transaction.
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, timeout=30.0)
        except sqlite3.Error as exc:
            self._folder.release()
            raise StoreError(f"cannot open {self.path} ({exc})") from None
        try:
            self._open()
        except BaseException:
            self._db.close()
            self._folder.release()
            raise

    def _open(self) -> None:
        db = self._db
        db.row_factory = sqlite3.Row
        try:
            mode = db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
            if str(mode).lower() != "wal":
                raise StoreError(f"SQLite refused WAL mode for {self.path} (got {mode})")
            db.execute("PRAGMA synchronous=FULL")
            db.execute("PRAGMA busy_timeout=30000")
            version = int(db.execute("PRAGMA user_version").fetchone()[0])
            if version > SCHEMA_VERSION:
                raise StoreError(
                    f"{self.path} has schema version {version}, newer than this ARTgrid's {SCHEMA_VERSION}: "
                    "upgrade ARTgrid to use it"
                )
            db.executescript(_SCHEMA)
            for table, wanted in _COLUMNS.items():
                have = {r["name"] for r in db.execute(f"PRAGMA table_info({table})")}
                if not wanted <= have:
                    raise StoreError(
                        f"{self.path} is not an ARTgrid memory file: its table {table!r} lacks the columns "
                        f"{sorted(wanted - have)} (move it away or choose another data folder)"
                    )
            # A file the system will not let us write opens read-only without a word: find out now (a write
            # rolled back), not at the first learn.
            db.execute("BEGIN IMMEDIATE")
            try:
                db.execute(f"PRAGMA user_version={version}")
            finally:
                self._rollback()
            if version < SCHEMA_VERSION:
                # Files from before versioning (0) have exactly the tables of version 1: stamp them.
                db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
        except sqlite3.DatabaseError as exc:
            raise StoreError(self._unusable(exc)) from None

    def _unusable(self, exc: sqlite3.DatabaseError) -> str:
        """Why the file cannot be opened, as what it is: not ours, or a file or folder that cannot be written."""
        name = getattr(exc, "sqlite_errorname", "")
        if name.startswith(("SQLITE_READONLY", "SQLITE_CANTOPEN", "SQLITE_PERM", "SQLITE_AUTH")):
            folder = self.path.parent
            if not _writable(folder):
                return (f"the data folder {folder} is read-only: SQLite must create its journal files beside "
                        f"{DB_NAME} ({exc}); make the folder writable or choose another data folder")
            return (f"{self.path} cannot be written ({exc}): make the file writable by this user or choose "
                    "another data folder")
        if name.startswith(("SQLITE_NOTADB", "SQLITE_CORRUPT", "SQLITE_FORMAT")):
            return f"{self.path} is not an ARTgrid memory file ({exc}); move it away or choose another data folder"
        return f"cannot open {self.path} ({exc})"

    # -- plumbing -------------------------------------------------------------------------------------------------

    @property
    def location(self) -> str:
        return str(self.path)

    @contextmanager
    def _read(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            try:
                yield self._db
            except sqlite3.Error as exc:
                raise StoreUnavailableError(f"SQLite refused a read of {self.path}: {exc}") from exc

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        """One transaction (``BEGIN IMMEDIATE`` ... ``COMMIT``) under the lock; rolled back on any error."""
        with self._lock:
            db = self._db
            try:
                db.execute("BEGIN IMMEDIATE")
                try:
                    yield db
                except BaseException:
                    self._rollback()
                    raise
                try:
                    db.execute("COMMIT")
                except BaseException:
                    # A COMMIT that fails (a deferred constraint, a full disk, I/O) may leave the transaction
                    # open: every later BEGIN would then fail and reads would see the refused rows.
                    self._rollback()
                    raise
            except sqlite3.Error as exc:
                full = getattr(exc, "sqlite_errorname", "").startswith("SQLITE_FULL")
                raise StoreUnavailableError(f"SQLite refused the change ({exc})", disk_full=full) from exc

    def _rollback(self) -> None:
        # SQLite may have rolled back already (SQLITE_FULL, SQLITE_IOERR); a second ROLLBACK would then raise
        # "no transaction is active" and hide the error that matters.
        if self._db.in_transaction:
            self._db.execute("ROLLBACK")

    def close(self) -> None:
        """Close the file (checkpointing the WAL into the main database)."""
        with self._lock:
            self._db.close()
            if self._folder is not None:
                self._folder.release()

    # -- cells ----------------------------------------------------------------------------------------------------

    def cells(self) -> list[tuple[str, dict[str, Any]]]:
        """Every stored cell with its network configuration (``ARTgridConfig.to_dict()``)."""
        with self._read() as db:
            rows = db.execute("SELECT name, config FROM cells ORDER BY name").fetchall()
        return [(r["name"], json.loads(r["config"])) for r in rows]

    def create_cell(self, name: str, config: dict[str, Any]) -> bool:
        """Insert a cell; False if it exists already."""
        with self._tx() as db:
            cur = db.execute(
                "INSERT OR IGNORE INTO cells (name, config, created) VALUES (?, ?, ?)",
                (name, json.dumps(config, allow_nan=False), time.time()),
            )
            return cur.rowcount == 1

    def delete_cell(self, name: str) -> None:
        """Remove a cell, its log and its checkpoint."""
        with self._tx() as db:
            db.execute("DELETE FROM observations WHERE cell = ?", (name,))
            db.execute("DELETE FROM checkpoints WHERE cell = ?", (name,))
            db.execute("DELETE FROM cameras WHERE cell = ?", (name,))
            db.execute("DELETE FROM cells WHERE name = ?", (name,))

    def reset_cell(self, name: str) -> None:
        """Forget a cell's memory (log and checkpoint); its configuration stays."""
        with self._tx() as db:
            db.execute("DELETE FROM observations WHERE cell = ?", (name,))
            db.execute("DELETE FROM checkpoints WHERE cell = ?", (name,))

    def replace_cell(
        self,
        name: str,
        config: dict[str, Any],
        log: Sequence[LogRow],
        state: bytes,
    ) -> int:
        """Make ``name`` exactly (config, log, state) in one transaction; returns the id of its last log row.

        The log rows get new ids (in their order); the checkpoint covers all of them.
        """
        with self._tx() as db:
            db.execute("DELETE FROM observations WHERE cell = ?", (name,))
            db.execute("DELETE FROM checkpoints WHERE cell = ?", (name,))
            db.execute("DELETE FROM cells WHERE name = ?", (name,))
            db.execute(
                "INSERT INTO cells (name, config, created) VALUES (?, ?, ?)",
                (name, json.dumps(config, allow_nan=False), time.time()),
            )
            last = 0
            for row in log:
                last = self._insert(db, name, row.objects, row.sequence, row.source, row.ts, row.mode)
            db.execute(
                "INSERT INTO checkpoints (cell, event_id, events, ts, state) VALUES (?, ?, ?, ?, ?)",
                (name, last, len(log), time.time(), state),
            )
            return last

    # -- the log --------------------------------------------------------------------------------------------------

    @staticmethod
    def _insert(
        db: sqlite3.Connection,
        cell: str,
        objects: Sequence[LoggedObject],
        sequence: Sequence[int] | None,
        source: str,
        ts: float,
        mode: str,
    ) -> int:
        cur = db.execute(
            "INSERT INTO observations (cell, ts, source, mode, objects, sequence) VALUES (?, ?, ?, ?, ?, ?)",
            (
                cell,
                ts,
                source,
                mode,
                dump_objects(objects),
                None if sequence is None else json.dumps(list(sequence)),
            ),
        )
        assert cur.lastrowid is not None
        return int(cur.lastrowid)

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
        """Commit one learning event; returns its log id.

        ``checkpoint`` is None or the state bytes *after* this event: the checkpoint row and the log row it
        covers are committed in the same transaction. ``events`` is the cell's number of events including this
        one.
        """
        with self._tx() as db:
            oid = self._insert(db, cell, objects, sequence, source, time.time() if ts is None else ts, "learn")
            if checkpoint is not None:
                db.execute(
                    "INSERT OR REPLACE INTO checkpoints (cell, event_id, events, ts, state) VALUES (?, ?, ?, ?, ?)",
                    (cell, oid, events, time.time(), checkpoint),
                )
            return oid

    def camera(self, cell: str) -> bytes | None:
        with self._read() as db:
            row = db.execute("SELECT setup FROM cameras WHERE cell = ?", (cell,)).fetchone()
        return None if row is None else bytes(row["setup"])

    def set_camera(self, cell: str, setup: bytes) -> None:
        with self._tx() as db:
            db.execute("INSERT OR REPLACE INTO cameras (cell, setup) VALUES (?, ?)", (cell, setup))

    def append_many(self, entries: Sequence[Append]) -> list[int]:
        """Commit several learning events in one transaction (one fsync), in order; returns their log ids."""
        ids: list[int] = []
        with self._tx() as db:
            for e in entries:
                oid = self._insert(db, e.cell, e.objects, e.sequence, e.source,
                                   time.time() if e.ts is None else e.ts, "learn")
                if e.checkpoint is not None:
                    db.execute(
                        "INSERT OR REPLACE INTO checkpoints (cell, event_id, events, ts, state) VALUES (?, ?, ?, ?, ?)",
                        (e.cell, oid, e.events, time.time(), e.checkpoint),
                    )
                ids.append(oid)
        return ids

    def write_checkpoint(self, cell: str, event_id: int, events: int, state: bytes) -> None:
        """Store the state of ``cell`` covering log rows up to ``event_id``."""
        with self._tx() as db:
            db.execute(
                "INSERT OR REPLACE INTO checkpoints (cell, event_id, events, ts, state) VALUES (?, ?, ?, ?, ?)",
                (cell, event_id, events, time.time(), state),
            )

    def offer_checkpoint(self, cell: str, event_id: int, events: int, state: bytes) -> bool:
        """Store the checkpoint if row ``event_id`` is still the cell's ``events``-th (see :class:`Store`)."""
        with self._tx() as db:
            # BEGIN IMMEDIATE: no other write (a reset, an import) can come between this check and the write.
            own = db.execute("SELECT 1 FROM observations WHERE id = ? AND cell = ?", (event_id, cell)).fetchone()
            if own is None:
                return False
            count = db.execute(
                "SELECT count(*) FROM observations WHERE cell = ? AND id <= ?", (cell, event_id)
            ).fetchone()[0]
            if int(count) != events:
                return False
            cur = db.execute(
                "INSERT INTO checkpoints (cell, event_id, events, ts, state) VALUES (?, ?, ?, ?, ?) "
                "ON CONFLICT (cell) DO UPDATE SET event_id = excluded.event_id, events = excluded.events, "
                "ts = excluded.ts, state = excluded.state WHERE excluded.event_id > checkpoints.event_id",
                (cell, event_id, events, time.time(), state),
            )
            return cur.rowcount == 1

    def checkpoint(self, cell: str) -> Checkpoint | None:
        """The latest checkpoint of ``cell``, or None."""
        with self._read() as db:
            r = db.execute(
                "SELECT event_id, events, state FROM checkpoints WHERE cell = ?", (cell,)
            ).fetchone()
        return None if r is None else Checkpoint(int(r["event_id"]), int(r["events"]), bytes(r["state"]))

    def log(self, cell: str, after: int = 0) -> Iterator[LogRow]:
        """The learning events of ``cell`` with id > ``after``, in order (read in pages, lock held per page)."""
        last = after
        while True:
            with self._read() as db:
                rows = db.execute(
                    "SELECT * FROM observations WHERE cell = ? AND id > ? ORDER BY id LIMIT 500", (cell, last)
                ).fetchall()
            if not rows:
                return
            for r in rows:
                yield _row(r)
            last = int(rows[-1]["id"])

    def last_id(self, cell: str) -> int:
        """Id of the latest log row of ``cell`` (0 when empty)."""
        with self._read() as db:
            r = db.execute("SELECT MAX(id) FROM observations WHERE cell = ?", (cell,)).fetchone()[0]
        return 0 if r is None else int(r)
