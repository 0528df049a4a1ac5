"""The store interface: what the service core needs from a durable memory, whatever database holds it.

A store keeps, per cell, its configuration, the append-only log of its learning events and the latest
checkpoint of its whole network (see :mod:`service.store.sqlite` for the design). Two implementations:
:class:`~service.store.sqlite.SQLiteStore` (one embedded file, the default) and
:class:`~service.store.postgres.PostgresStore` (a PostgreSQL database several hosts share).

Contract of every implementation:

- each learning event (:meth:`Store.append`) is one transaction; the method returns only after the commit;
  :meth:`Store.append_many` commits several events (of one cell or many, in order) in one transaction, so
  one fsync serves them all (group commit); it too returns only after the commit;
- a failure of the database while reading or writing raises :class:`StoreUnavailableError` (the change was not
  made, or its outcome is unknown when the connection broke during the commit: see :meth:`Store.last_id`);
- a database that cannot be used at all (not ours, a newer schema) raises :class:`StoreError` when opened;
- methods are synchronous and thread-safe: the hub calls them from worker threads.

Stores that several instances share (``shared``) also hold the ownership leases of cells (:meth:`Store.claim`);
for the embedded store they are no-ops, since one file has one host.
"""

from __future__ import annotations

import json
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = [
    "Append",
    "Checkpoint",
    "LeaseConflict",
    "LeaseLost",
    "LogRow",
    "LoggedObject",
    "Store",
    "StoreError",
    "StoreUnavailableError",
    "dump_objects",
    "load_objects",
]


class StoreError(RuntimeError):
    """The store cannot be used (not an ARTgrid memory, another program's database, a newer schema, ...)."""


class StoreUnavailableError(RuntimeError):
    """The database refused or failed a read or write (full disk, I/O, lost connection); try again later.

    ``disk_full`` says the database had no room for the change: a smaller one (a log row without the checkpoint
    due with it) may still fit.
    """

    def __init__(self, message: str, *, disk_full: bool = False) -> None:
        super().__init__(message)
        self.disk_full = disk_full


class LeaseConflict(RuntimeError):
    """Another live instance holds a database lease on cells this instance was asked to own."""


class LeaseLost(StoreUnavailableError):
    """This instance's lease expired or was taken over: it may no longer write its cells."""


#: A resolved object of the log: (type id, x, y, rotation, scale).
LoggedObject = tuple[int, float, float, float, float]


@dataclass(frozen=True)
class LogRow:
    """One learning event of the observation log."""

    id: int
    cell: str
    ts: float
    source: str
    mode: str
    objects: tuple[LoggedObject, ...]
    sequence: tuple[int, ...] | None

    def to_json(self) -> dict[str, Any]:
        """JSON-able form (used in exports)."""
        return {
            "id": self.id,
            "ts": self.ts,
            "source": self.source,
            "mode": self.mode,
            "objects": [list(o) for o in self.objects],
            "sequence": None if self.sequence is None else list(self.sequence),
        }


@dataclass(frozen=True)
class Checkpoint:
    """The latest stored network state of a cell, including log rows up to ``event_id``."""

    event_id: int
    events: int
    state: bytes


@dataclass(frozen=True)
class Append:
    """One learning event to commit with :meth:`Store.append_many` (the arguments of :meth:`Store.append`)."""

    cell: str
    objects: Sequence[LoggedObject]
    sequence: Sequence[int] | None
    source: str
    events: int
    checkpoint: bytes | None = None
    ts: float | None = None


def dump_objects(objects: Sequence[LoggedObject]) -> str:
    """The JSON text of a log row's objects."""
    return json.dumps([list(o) for o in objects], allow_nan=False)


def load_objects(text: str) -> tuple[LoggedObject, ...]:
    """The objects of a log row from their JSON text."""
    return tuple((int(o[0]), float(o[1]), float(o[2]), float(o[3]), float(o[4])) for o in json.loads(text))


class Store(ABC):
    """A durable memory of cells: configuration, observation log and checkpoint of each."""

    #: Several instances (possibly on several hosts) use this store: cells are leased (:meth:`claim`) and each
    #: instance loads only the cells its patterns match.
    shared: bool = False
    #: Called (from a background thread) with a message when a shared store finds this instance's lease gone.
    on_lost: Callable[[str], None] | None = None

    @property
    @abstractmethod
    def location(self) -> str:
        """Where the memory lives, for messages (a path, or a URL without its password)."""

    @abstractmethod
    def close(self) -> None:
        """Release the database (and any lease)."""

    # -- cells ----------------------------------------------------------------------------------------------------

    @abstractmethod
    def cells(self) -> list[tuple[str, dict[str, Any]]]:
        """Every stored cell with its network configuration (``ARTgridConfig.to_dict()``), by name."""

    @abstractmethod
    def create_cell(self, name: str, config: dict[str, Any]) -> bool:
        """Insert a cell; False if it exists already."""

    @abstractmethod
    def delete_cell(self, name: str) -> None:
        """Remove a cell, its log and its checkpoint (one transaction)."""

    @abstractmethod
    def reset_cell(self, name: str) -> None:
        """Forget a cell's memory (log and checkpoint); its configuration stays."""

    @abstractmethod
    def replace_cell(self, name: str, config: dict[str, Any], log: Sequence[LogRow], state: bytes) -> int:
        """Make ``name`` exactly (config, log, state) in one transaction; returns the id of its last log row.

        The log rows get new ids (in their order); the checkpoint covers all of them.
        """

    # -- the log --------------------------------------------------------------------------------------------------

    @abstractmethod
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

    def append_many(self, entries: Sequence[Append]) -> list[int]:
        """Commit several learning events in one transaction, in order; returns their log ids.

        All or nothing: if any row fails, none is committed. Rows of one cell must come in the order of its
        events (``events`` counting up). This default commits them one by one (correct, without the saving);
        a store overrides it with one transaction.
        """
        return [
            self.append(e.cell, e.objects, e.sequence, source=e.source, events=e.events, checkpoint=e.checkpoint,
                        ts=e.ts)
            for e in entries
        ]

    @abstractmethod
    def write_checkpoint(self, cell: str, event_id: int, events: int, state: bytes) -> None:
        """Store the state of ``cell`` covering log rows up to ``event_id``."""

    @abstractmethod
    def offer_checkpoint(self, cell: str, event_id: int, events: int, state: bytes) -> bool:
        """Store the state of ``cell`` covering log rows up to ``event_id`` if it still describes the log; True if
        stored.

        Checked in the transaction that writes it: log row ``event_id`` is still ``cell``'s and the cell has
        exactly ``events`` rows up to it (a reset, delete or import since removed that row, and ids are never
        reused), and no stored checkpoint of the cell covers a later row. A checkpoint taken before such a
        change is dropped, so it can never bring an old memory back. The hub writes its checkpoints this way,
        after the learning events they cover have been committed and answered.
        """

    @abstractmethod
    def checkpoint(self, cell: str) -> Checkpoint | None:
        """The latest checkpoint of ``cell``, or None."""

    @abstractmethod
    def log(self, cell: str, after: int = 0) -> Iterator[LogRow]:
        """The learning events of ``cell`` with id > ``after``, in order (read in pages)."""

    @abstractmethod
    def last_id(self, cell: str) -> int:
        """Id of the latest log row of ``cell`` (0 when empty)."""

    # -- the camera -----------------------------------------------------------------------------------------------

    @abstractmethod
    def camera(self, cell: str) -> bytes | None:
        """The cell's camera setup (calibration, empty-table image, confidence threshold) as stored, or None."""

    @abstractmethod
    def set_camera(self, cell: str, setup: bytes) -> None:
        """Store the cell's camera setup (opaque bytes, written by the hub); it goes with the cell on delete
        and stays through reset and import (the camera is not memory)."""

    # -- ownership ------------------------------------------------------------------------------------------------

    def claim(self, instance: str, patterns: Sequence[str], *, wait: float = 0.0) -> None:
        """Take the lease on ``patterns`` for ``instance``, waiting up to ``wait`` seconds for a live one to end.

        Raises :class:`LeaseConflict` naming the holder when another live instance's patterns overlap. The
        embedded store has no leases (nothing to do).
        """
        return None

    def conflict(self, patterns: Sequence[str]) -> str | None:
        """Why another live instance's lease forbids ``patterns`` (one line), or None; takes nothing."""
        return None

    def release(self) -> None:
        """Give the lease up (a clean stop); the cells are free for another instance at once."""
        return None
