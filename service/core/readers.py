"""Recognize worker processes: recognitions of every cell on several cores (``--recognize-workers N``).

A recognition only reads the memory, but most of its time holds the interpreter lock, so threads of one process
recognize one at a time however many cores the host has (measured: 1, 2 and 4 threads give the same
recognitions per second). With ``N`` workers the hub sends each recognition to one of ``N`` processes instead.

Each worker keeps its own copy of the memory of every cell it has served, read from the store the way a standby
follows it (:func:`service.core.replay.follow`): the SQLite file opened read-only beside the owner
(:func:`service.store.open_reader`), or the same PostgreSQL database. A request carries the cell's memory
generation (:attr:`Cell.generation`, which changes when the memory is replaced) and the id of the last log row
its front copy includes; a worker whose copy is not at that row first replays the rows after its own (or loads
the cell afresh in a new generation). The hub's front copy includes only committed rows, so the row is always
in the store, and the worker answers from exactly the memory an in-process reader would have used, or a later
one: a recognition that follows an acknowledged learn sees it. Workers never write, so the writer never waits
for them, nor they for it (WAL readers).

The price: every worker replays every learning event of the cells it serves (CPU, the second time the event is
learned per worker), and holds one more copy of each of those memories. A worker that fails (a crash, a row it
cannot load) costs nothing but time: the hub answers that recognition in its own process, logs it, and starts
a fresh pool.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from service.artgrid import ARTgridResult
from service.core.replay import Loaded, follow, grid_for, net_objects
from service.perception.catalog import Catalog
from service.perception.objects import Scene, SceneObject
from service.store import Store, open_reader

__all__ = ["ReaderPool", "WorkerFailed"]

log = logging.getLogger(__name__)


class WorkerFailed(RuntimeError):
    """A worker could not bring its copy of the cell up to date (the hub recognizes in process instead)."""


class _Worker:
    """The state of one worker process."""

    def __init__(self, address: str, options: dict[str, Any], catalog: Catalog, max_grid_side: int | None) -> None:
        self.store: Store = open_reader(address, **options)
        self.catalog = catalog
        self.max_grid_side = max_grid_side
        #: cell -> (generation, memory)
        self.cells: dict[str, tuple[int, Loaded]] = {}

    def memory(self, name: str, generation: int, last: int) -> Loaded:
        known = self.cells.get(name)
        if known is not None and known[0] == generation and known[1].last == last:
            return known[1]
        config = dict(self.store.cells()).get(name)
        if config is None:
            raise WorkerFailed(f"cell {name} is not in the store")
        base = known[1] if known is not None and known[0] == generation else None
        got = follow(self.store, name, config, self.catalog, base, max_grid_side=self.max_grid_side)
        self.cells[name] = (generation, got)
        return got


_worker: _Worker | None = None


def _start(address: str, options: dict[str, Any], catalog: Catalog, max_grid_side: int | None) -> None:
    global _worker
    _worker = _Worker(address, options, catalog, max_grid_side)


def _warm(cells: list[tuple[str, int, int]]) -> int:
    """Load the given cells (name, generation, last id) ahead of the first recognitions; returns how many."""
    assert _worker is not None
    for name, generation, last in cells:
        try:
            _worker.memory(name, generation, last)
        except Exception:  # loaded on its first recognition instead, where a failure is answered
            log.debug("worker: cannot preload cell %s", name, exc_info=True)
    return len(cells)


def _recognize(name: str, generation: int, last: int, scene: list[tuple[int, float, float, float, float]]) -> Any:
    assert _worker is not None
    try:
        net = _worker.memory(name, generation, last).net
    except WorkerFailed:
        raise
    except Exception as exc:  # a store that cannot be read, a row it cannot load: the hub answers itself
        raise WorkerFailed(f"cell {name}: {type(exc).__name__}: {exc}") from None
    objects: Scene = [SceneObject(t, x, y, r, s) for t, x, y, r, s in scene]
    return net.recognize(grid_for(objects, net.config.shape, _worker.catalog), net_objects(objects))


class ReaderPool:
    """``workers`` processes that recognize from their own copies of the cells (see the module docstring).

    Parameters
    ----------
    workers : int
        Processes (at least 1).
    address, options
        The store, as :func:`service.store.open_store` takes it.
    catalog : Catalog
        Object types (the hub's).
    max_grid_side : int, optional
        As the hub loads cells.
    """

    def __init__(
        self, workers: int, address: str, options: dict[str, Any], catalog: Catalog, max_grid_side: int | None
    ) -> None:
        self.workers = workers
        self._args = (address, options, catalog, max_grid_side)
        self._pool = self._new_pool()
        #: recognitions a worker failed and the hub answered itself (for tests and the log)
        self.failures = 0

    def _new_pool(self) -> ProcessPoolExecutor:
        # spawn, not fork: the service has threads (the store, Zenoh) a forked child would inherit half-held.
        return ProcessPoolExecutor(
            self.workers, mp_context=multiprocessing.get_context("spawn"), initializer=_start, initargs=self._args
        )

    async def warm(self, cells: list[tuple[str, int, int]]) -> None:
        """Start every worker and load ``cells`` (name, generation, last id) in each, as far as the tasks spread."""
        loop = asyncio.get_running_loop()
        pool = self._pool
        try:
            await asyncio.gather(*(loop.run_in_executor(pool, _warm, cells) for _ in range(2 * self.workers)))
        except BrokenProcessPool as exc:
            raise RuntimeError(f"the recognize workers did not start ({exc})") from None

    async def recognize(self, name: str, generation: int, last: int, scene: Scene) -> ARTgridResult:
        """Recognize ``scene`` on cell ``name`` at (``generation``, log row ``last``) in a worker.

        Raises
        ------
        ValueError
            The network refuses the observation (as in process).
        WorkerFailed
            No worker could answer (the pool is replaced); the caller recognizes in process.
        """
        pool = self._pool
        rows = [(int(o.type), float(o.x), float(o.y), float(o.rotation), float(o.scale)) for o in scene]
        try:
            result: ARTgridResult = await asyncio.get_running_loop().run_in_executor(
                pool, _recognize, name, generation, last, rows
            )
            return result
        except WorkerFailed as exc:
            self.failures += 1
            log.warning("recognize worker: %s; answered in process", exc)
            raise
        except BrokenProcessPool as exc:
            self.failures += 1
            if self._pool is pool:
                log.error("a recognize worker died (%s); starting a fresh pool", exc)
                self._pool = self._new_pool()
                pool.shutdown(wait=False, cancel_futures=True)
            raise WorkerFailed(str(exc)) from None

    def close(self) -> None:
        """Stop the workers (waits for the recognitions they are running)."""
        self._pool.shutdown(wait=True, cancel_futures=True)
