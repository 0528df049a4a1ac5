"""Durable memory: the store interface, its SQLite and PostgreSQL implementations, and the state archive format.

:func:`open_store` picks the implementation from a store address:

- ``sqlite:<folder>`` or a plain folder path: the embedded SQLite file ``<folder>/artgrid.sqlite3`` (the default,
  with the folder of ``--data-dir``);
- ``postgresql://user@host:port/dbname`` (or ``postgres://``): a PostgreSQL database several hosts share, with
  leases for cell ownership; see :mod:`service.store.postgres` for where the password comes from.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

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
)
from service.store.lock import DataDirInUse, DataDirLock, DataDirUnusable
from service.store.snapshot import Snapshot, SnapshotError, decode, encode
from service.store.sqlite import DB_NAME, SQLiteStore

__all__ = [
    "DB_NAME",
    "Append",
    "Checkpoint",
    "DataDirInUse",
    "DataDirLock",
    "DataDirUnusable",
    "LeaseConflict",
    "LeaseLost",
    "LogRow",
    "LoggedObject",
    "SQLiteStore",
    "Snapshot",
    "SnapshotError",
    "Store",
    "StoreError",
    "StoreUnavailableError",
    "decode",
    "encode",
    "is_postgres",
    "open_reader",
    "open_store",
    "sqlite_folder",
]

_PG_SCHEMES = ("postgresql://", "postgres://")


def is_postgres(spec: str) -> bool:
    """Whether the store address names a PostgreSQL database."""
    return spec.startswith(_PG_SCHEMES)


def sqlite_folder(spec: str | Path) -> Path:
    """The data folder of an SQLite store address (``sqlite:./data``, ``sqlite://./data`` or a plain path)."""
    text = str(spec)
    for prefix in ("sqlite://", "sqlite:"):
        if text.startswith(prefix):
            text = text[len(prefix) :]
            break
    if not text:
        raise StoreError("an SQLite store address needs a folder: sqlite:./artgrid-data")
    return Path(text)


def open_store(spec: str | Path, **options: Any) -> Store:
    """Open the store at ``spec`` (see the module docstring); ``options`` go to the PostgreSQL store.

    Raises
    ------
    StoreError
        The address or the database cannot be used; the message is one line naming the problem.
    """
    if isinstance(spec, str) and is_postgres(spec):
        from service.store.postgres import PostgresStore

        return PostgresStore(spec, **options)
    if isinstance(spec, str) and "://" in spec and not spec.startswith("sqlite://"):
        raise StoreError(f"unknown store address {spec!r}: use sqlite:<folder> or postgresql://user@host/db")
    return SQLiteStore(sqlite_folder(spec))


def open_reader(spec: str | Path, **options: Any) -> Store:
    """Open the store at ``spec`` to read it beside its owner: an SQLite file read-only and without the folder
    lock (it must exist), a PostgreSQL database as :func:`open_store` does (reading claims no lease)."""
    if isinstance(spec, str) and is_postgres(spec):
        return open_store(spec, **options)
    if isinstance(spec, str) and "://" in spec and not spec.startswith("sqlite://"):
        raise StoreError(f"unknown store address {spec!r}: use sqlite:<folder> or postgresql://user@host/db")
    return SQLiteStore(sqlite_folder(spec), reader=True)
