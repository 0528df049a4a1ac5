"""Group commit: learning events of any cells, committed together in one transaction per group.

Each cell's writer hands its batch of accepted events (see :meth:`Cell.learn_batch`) to :class:`GroupCommit`.
While one transaction runs (its fsync is the slow part), the batches that arrive meanwhile gather; when it
ends they go to the store together in the next one (:meth:`Store.append_many`). A caller's ``commit`` returns
only after the transaction holding its rows has committed, so an acknowledged event is durable exactly as
with one transaction per event; an idle store commits a lone event at once, without waiting for company.

All or nothing per transaction: if it fails, every batch in it gets the error and none of them is applied. One
exception: a checkpoint is only a shortcut for replaying the log, so when a transaction carrying checkpoints
fails on a full disk it is tried once more without them (:func:`append_deferring`): the learning events still
commit if their log rows fit, and the callers are told their checkpoints were deferred.
"""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

from service.store import Append, Store, StoreUnavailableError

__all__ = ["MAX_GROUP_ROWS", "Committed", "GroupCommit", "append_deferring"]

#: Rows per transaction at most; the rest waits for the next one (bounds the time one commit holds the store).
MAX_GROUP_ROWS = 256


class Committed(NamedTuple):
    """The log ids of committed entries, and whether the checkpoints among them were written."""

    ids: list[int]
    checkpointed: bool


def append_deferring(store: Store, entries: Sequence[Append]) -> Committed:
    """``store.append_many(entries)``; on a full disk, once more without the entries' checkpoints (synchronous)."""
    try:
        return Committed(store.append_many(entries), True)
    except StoreUnavailableError as exc:
        if not exc.disk_full or all(e.checkpoint is None for e in entries):
            raise
    return Committed(store.append_many([dataclasses.replace(e, checkpoint=None) for e in entries]), False)


class GroupCommit:
    """Commits batches of learning events of a store, several batches per transaction."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self._waiting: list[tuple[list[Append], asyncio.Future[Committed]]] = []
        self._runner: asyncio.Task[None] | None = None
        #: transactions committed and the rows they held (for metrics and tests)
        self.transactions = 0
        self.rows = 0

    async def commit(self, entries: Sequence[Append]) -> Committed:
        """Commit ``entries`` (in order) with whatever else is waiting; returns their log ids after the commit.

        Raises the store's error (e.g. ``StoreUnavailableError``) if the transaction failed.
        """
        fut: asyncio.Future[Committed] = asyncio.get_running_loop().create_future()
        self._waiting.append((list(entries), fut))
        if self._runner is None or self._runner.done():
            self._runner = asyncio.get_running_loop().create_task(self._run())
        return await fut

    async def _run(self) -> None:
        while self._waiting:
            group: list[tuple[list[Append], asyncio.Future[Committed]]] = []
            rows = 0
            while self._waiting and (not group or rows + len(self._waiting[0][0]) <= MAX_GROUP_ROWS):
                item = self._waiting.pop(0)
                group.append(item)
                rows += len(item[0])
            flat = [e for entries, _ in group for e in entries]
            try:
                ids, checkpointed = await asyncio.to_thread(append_deferring, self.store, flat)
            except BaseException as exc:
                for _, fut in group:
                    if not fut.done():
                        fut.set_exception(exc)
                if not isinstance(exc, Exception):
                    raise
                continue
            self.transactions += 1
            self.rows += len(flat)
            pos = 0
            for entries, fut in group:
                if not fut.done():
                    fut.set_result(Committed(ids[pos:pos + len(entries)], checkpointed))
                pos += len(entries)
