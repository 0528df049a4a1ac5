"""Durable memory: the SQLite observation log with checkpoints, and the state archive format."""

from service.store.snapshot import Snapshot, SnapshotError, decode, encode
from service.store.sqlite import DB_NAME, Checkpoint, LogRow, Store, StoreError

__all__ = ["DB_NAME", "Checkpoint", "LogRow", "Snapshot", "SnapshotError", "Store", "StoreError", "decode", "encode"]
