"""One cell's live memory: a double-buffered ARTgrid network with one writer and lock-free readers.

Concurrency design (decided): recognitions must never wait behind a learning event, and learning events of a
cell must be applied one at a time in arrival order. The cell keeps **two copies** of its network:

- the *front* serves readers (recognize, category views, exports);
- the *back* takes the next learning event, under the cell's single writer lock.

After the event is applied to the back and committed to the store, the two swap: new readers see the new
memory at once, readers still running on the old front finish undisturbed. The old front (now the back) is
then brought level as soon as its last reader has left, in a background catch-up, and at the latest before
the next event: not by learning the event again, but by copying what it changed
(:meth:`ARTgrid.level_with`): a learn event changes only the Ga1 and Ga2 categories its result names (learned
or created) and the counters, so the catch-up copies those rows (weights, bounds, MTO, sequence, count) and
whatever grew. Both copies stay equal attribute for attribute (a property test compares them, and a network
that learned the same events itself, array for array).

Measured at 140 categories per level (200 x 200 grid): a learn event takes 5-10 ms, the catch-up's copy
0.4-0.8 ms (a doubling of a level's capacity moves the weights' mapping in place in both copies, see
:mod:`service.artgrid.level`; the smaller per-category arrays are copied by their filled rows), a full
``ARTgrid.copy()`` about 100 ms. Learning the event a second time, the earlier catch-up, doubled the CPU per
event, and the CPU, not the fsync, bounds how many learns a second the service takes: with 16 clients on one
cell (``artgrid bench service``, 100 categories at the start, shared machine) 79.7 learns/s and 12.7 ms of the
server's CPU per learn against 55.1 and 17.5 ms with the second learn.

Copy-on-write (``ARTgrid.copy()`` per event) was the alternative: a copy grows with the memory, while a
learn's cost is dominated by the search. The price of double buffering is twice the memory.

Group commit: learning events that queue up behind the writer are taken together (:meth:`Cell.learn_batch`):
applied to the back copy in arrival order, committed in one transaction, then published at once; each is
answered only after that commit, so durability is as with one event per transaction. An event the network
refuses changes nothing and is answered alone; the others of its batch go on.

Readers only count themselves in and out on the event-loop thread (no locks); the network calls run in worker
threads, except a read that runs to its end on the event-loop thread itself (:meth:`Cell.read_here`, which the hub
uses for a recognition answered alone): nothing can swap the copies before it returns. A checkpoint, written
after the events it covers are answered, takes its state from the front copy as a reader
(:meth:`Cell.read_counted`), with the copy's last log id and number of events: the copy cannot change while it is
read, so the state is exactly the memory after that log row.
"""

from __future__ import annotations

import asyncio
import contextvars
import itertools
import logging
from collections import deque
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeVar

import numpy as np
import numpy.typing as npt

import schemas
from service.artgrid import ARTgrid, ARTgridResult, ObjectTuple

if TYPE_CHECKING:
    from service.perception.objects import Scene
    from service.store import LoggedObject

__all__ = ["Cell", "LearnEvent", "QueuedLearn"]

log = logging.getLogger(__name__)
T = TypeVar("T")
#: Memory generations: a new cell, and a cell whose memory is replaced, get the next number.
_generations = itertools.count(1)


@dataclass(frozen=True)
class LearnEvent:
    """A learning event as the network takes it."""

    grid: npt.NDArray[np.float32]
    objects: tuple[ObjectTuple, ...]
    sequence: tuple[int, ...] | None


@dataclass
class QueuedLearn:
    """A learning event waiting on its cell's queue for the writer (``CellHub._learn``), and its reply's future."""

    scene: Scene
    objs: tuple[ObjectTuple, ...]
    sequence: tuple[int, ...] | None
    source: str
    logged: list[LoggedObject]
    seen: list[schemas.SeenObject]
    disappeared: list[schemas.SeenObject]
    created: bool
    reply: asyncio.Future[schemas.ObserveReply]
    context: contextvars.Context
    #: the scene rendered on a grid of ``shape`` while it waited (None: not rendered, the writer renders it)
    grid: npt.NDArray[np.float32] | None = None
    shape: tuple[int, int] | None = None


class _Buffer:
    __slots__ = ("last_id", "net", "readers")

    def __init__(self, net: ARTgrid, last_id: int) -> None:
        self.net = net
        self.readers = 0
        #: id of the last log row applied to this copy
        self.last_id = last_id


class Cell:
    """The live memory of one cell.

    Parameters
    ----------
    name : str
        Cell name.
    net : ARTgrid
        The memory as loaded (checkpoint + log).
    events : int
        Number of learning events in its log.
    last_id : int
        Id of the last log row included in ``net``.
    """

    def __init__(self, name: str, net: ARTgrid, events: int, last_id: int) -> None:
        self.name = name
        #: changes when the memory is replaced (reset, import): a copy kept elsewhere (a recognize worker
        #: process) may follow the log from its own state only within one generation
        self.generation = next(_generations)
        self._front = _Buffer(net, last_id)
        self._back = _Buffer(net.copy(), last_id)
        self.events = events
        self.events_since_checkpoint = 0
        #: events beyond ``checkpoint_every`` before the next checkpoint is tried, after one was deferred for
        #: want of disk space (0: none deferred)
        self.checkpoint_deferred = 0
        #: the background task writing this cell's checkpoint (``CellHub._checkpoint``), at most one at a time
        self.checkpointer: asyncio.Task[None] | None = None
        self.writer = asyncio.Lock()
        self._left = asyncio.Condition()
        #: what the back copy lacks of the front: the categories the front's last batch changed, and the id of
        #: its last log row (None: nothing)
        self._pending: tuple[frozenset[int], int] | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self.deleted = False
        self.recent: deque[schemas.ObserveReply] = deque(maxlen=100)
        #: learning events waiting for the writer, in arrival order (see ``CellHub._learn_queued``)
        self.queue: list[QueuedLearn] = []

    # -- readers --------------------------------------------------------------------------------------------------

    @property
    def front(self) -> ARTgrid:
        """The network readers see (do not mutate)."""
        return self._front.net

    @property
    def front_last_id(self) -> int:
        """Id of the last log row included in the front copy."""
        return self._front.last_id

    async def read(self, fn: Callable[[ARTgrid], T]) -> T:
        """Run ``fn(front network)`` in a worker thread; the copy stays unchanged until it returns."""
        return (await self.read_counted(fn))[0]

    def read_here(self, fn: Callable[[ARTgrid], T]) -> T:
        """Run ``fn(front network)`` on the calling (event-loop) thread: nothing can swap or change the copy before
        it returns, so no reader count is needed and no writer waits for it."""
        return fn(self._front.net)

    async def read_with_id(self, fn: Callable[[ARTgrid], T]) -> tuple[T, int]:
        """Like :meth:`read`, also giving the id of the last log row that copy includes."""
        got, last, _ = await self.read_counted(fn)
        return got, last

    async def read_counted(self, fn: Callable[[ARTgrid], T]) -> tuple[T, int, int]:
        """Like :meth:`read`, also giving the id of the last log row and the number of events that copy includes
        (taken with the copy, so they describe exactly the network ``fn`` saw). The copy is held as every reader
        holds it: the writer does not change a copy while it has readers."""
        buf = self._front
        last, events = buf.last_id, self.events
        buf.readers += 1
        try:
            return await asyncio.to_thread(fn, buf.net), last, events
        finally:
            buf.readers -= 1
            async with self._left:
                self._left.notify_all()

    # -- the writer -----------------------------------------------------------------------------------------------

    async def learn_batch(
        self, events: Sequence[LearnEvent], commit: Callable[[ARTgrid, list[int]], Awaitable[list[int]]]
    ) -> list[tuple[ARTgridResult, int] | ValueError]:
        """Apply ``events`` in order to the back copy, commit the accepted ones at once, then publish them.

        ``commit(back, accepted)`` gets the positions of the events the network accepted and returns their log
        ids, after the commit; each accepted event's place holds (result, log id). A refused event
        (ValueError, the memory unchanged) is returned in its place. If
        the commit fails, the back copy is rebuilt from the front and the error raised: nothing was applied.
        The caller holds :attr:`writer`.
        """
        await self.catch_up()
        back = self._back
        try:
            outcomes = await asyncio.to_thread(_learn_all, back.net, events)
            accepted = [i for i, o in enumerate(outcomes) if not isinstance(o, ValueError)]
            ids = await commit(back.net, accepted) if accepted else []
        except BaseException:
            back.net = await asyncio.to_thread(self._front.net.copy)
            raise
        answers: list[tuple[ARTgridResult, int] | ValueError] = []
        for o in outcomes:
            answers.append(o if isinstance(o, ValueError) else (o, 0))
        for i, oid in zip(accepted, ids, strict=True):
            result = outcomes[i]
            assert not isinstance(result, ValueError)
            answers[i] = (result, oid)
        if accepted:
            back.last_id = ids[-1]
            self._front, self._back = back, self._front
            changed = (ARTgrid.changed_by(a[0]) for a in answers if not isinstance(a, ValueError))
            self._pending = (frozenset(c for cats in changed for c in cats), ids[-1])
            self.events += len(accepted)
            self._schedule_catch_up()
        return answers

    def replace(self, net: ARTgrid, events: int, last_id: int) -> None:
        """Swap in a new memory (reset, import); the caller holds :attr:`writer`.

        Readers of the old copies keep them (they are never mutated again).
        """
        self._pending = None
        self.generation = next(_generations)
        self._front = _Buffer(net, last_id)
        self._back = _Buffer(net.copy(), last_id)
        self.events = events
        self.events_since_checkpoint = 0
        self.checkpoint_deferred = 0

    def _schedule_catch_up(self) -> None:
        async def run() -> None:
            async with self.writer:
                await self.catch_up()

        task = asyncio.get_running_loop().create_task(run())
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def catch_up(self) -> None:
        """Bring the back copy level with the front: wait for its readers, then copy what the front's last batch
        changed (:meth:`ARTgrid.level_with`: the categories it learned or created, the counters).

        The caller holds :attr:`writer`.
        """
        if self._pending is None:
            return
        changed, oid = self._pending
        back, front = self._back, self._front
        async with self._left:
            await self._left.wait_for(lambda: back.readers == 0)
        try:
            await asyncio.to_thread(back.net.level_with, front.net, changed)
        except ValueError:
            # The change did not describe the difference (a fault of this code, never of the input): the
            # front copy is the memory, so take it whole.
            log.exception("cell %s: the back copy could not follow the front's changes; copied whole", self.name)
            back.net = front.net.copy()
        except BaseException:
            # Only a resource failure (memory, a cancelled task) gets here, and it may leave the back copy
            # half-changed: copy the front whole. Synchronously, since this may run under cancellation.
            back.net = front.net.copy()
            raise
        finally:
            back.last_id = oid
            self._pending = None

    async def settle(self) -> None:
        """Finish any background catch-up (used before checkpoints and shutdown)."""
        async with self.writer:
            await self.catch_up()


def _learn_all(net: ARTgrid, events: Sequence[LearnEvent]) -> list[ARTgridResult | ValueError]:
    out: list[ARTgridResult | ValueError] = []
    for event in events:
        try:
            out.append(net.learn(event.grid, event.objects, event.sequence))
        except ValueError as exc:  # refused: the network is unchanged
            out.append(exc)
    return out

