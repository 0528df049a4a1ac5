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

The hand-over (decided): each worker is one process with one pipe, and the event loop itself writes a request
into an idle worker's pipe and reads the answer when the pipe becomes readable (``loop.add_reader``). Every
worker holds at most one recognition; the others wait in one first-come, first-served queue of the hub. A
``concurrent.futures.ProcessPoolExecutor`` (the previous design) moves each request through a queue-management
thread and a feeder thread of the service's process and each answer back through the management thread: four
hand-overs of the interpreter lock, each of which can wait out a switch interval (5 ms) behind a busy event loop,
which showed as +3 ms on one client's recognize and as a long tail with many clients.

The price: every worker replays every learning event of the cells it serves (CPU, the second time the event is
learned per worker), and holds one more copy of each of those memories. A worker that fails (a crash, a row it
cannot load) costs nothing but time: the hub answers that recognition in its own process and logs it, and the
worker is replaced by a fresh one. While no worker is up (all of them being replaced) the hub recognizes in its
own process rather than wait for one to start.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import multiprocessing
import signal
from collections import deque
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any

from service.artgrid import ARTgridResult
from service.core.replay import Loaded, follow, grid_for, net_objects
from service.perception.catalog import Catalog
from service.perception.objects import Scene, SceneObject
from service.store import Store, open_reader

__all__ = ["ReaderPool", "WorkerFailed"]

log = logging.getLogger(__name__)

#: Seconds :meth:`ReaderPool.close` waits for a worker to leave before it is terminated.
_STOP_GRACE = 5.0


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

    def warm(self, cells: list[tuple[str, int, int]]) -> int:
        """Load the given cells (name, generation, last id) ahead of the first recognitions; returns how many."""
        for name, generation, last in cells:
            try:
                self.memory(name, generation, last)
            except Exception:  # loaded on its first recognition instead, where a failure is answered
                log.debug("worker: cannot preload cell %s", name, exc_info=True)
        return len(cells)

    def recognize(self, name: str, generation: int, last: int, scene: list[tuple[int, float, float, float, float]]
                  ) -> Any:  # fmt: skip
        try:
            net = self.memory(name, generation, last).net
        except WorkerFailed:
            raise
        except Exception as exc:  # a store that cannot be read, a row it cannot load: the hub answers itself
            raise WorkerFailed(f"cell {name}: {type(exc).__name__}: {exc}") from None
        objects: Scene = [SceneObject(t, x, y, r, s) for t, x, y, r, s in scene]
        return net.recognize(grid_for(objects, net.config.shape, self.catalog), net_objects(objects))


def _serve(
    conn: Connection, address: str, options: dict[str, Any], catalog: Catalog, max_grid_side: int | None
) -> None:
    """A worker process: one request at a time from ``conn``, each answered ``(True, value)`` or ``(False, exc)``.

    The first message says whether the worker is up: ``(True, "ready")`` or the reason it cannot serve.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the service decides when its workers stop
    try:
        worker = _Worker(address, options, catalog, max_grid_side)
    except Exception as exc:
        conn.send((False, WorkerFailed(f"cannot open the store: {type(exc).__name__}: {exc}")))
        return
    conn.send((True, "ready"))
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        kind, args = message
        reply: tuple[bool, Any]
        try:
            reply = (True, worker.warm(*args) if kind == "warm" else worker.recognize(*args))
        except Exception as exc:  # ValueError (the network refuses the observation), WorkerFailed, ...
            reply = (False, exc)
        try:
            conn.send(reply)
        except (BrokenPipeError, EOFError, OSError):
            return
        except Exception as exc:  # an answer that cannot be pickled: the hub answers itself
            conn.send((False, WorkerFailed(f"cannot send the answer: {type(exc).__name__}: {exc}")))


@dataclass(eq=False)
class _Job:
    message: tuple[str, tuple[Any, ...]]
    future: asyncio.Future[Any]


@dataclass(eq=False)
class _Proc:
    """One worker process as the hub sees it."""

    process: BaseProcess
    conn: Connection
    ready: bool = False
    job: _Job | None = None
    started: asyncio.Future[None] = field(default_factory=lambda: asyncio.get_running_loop().create_future())


class ReaderPool:
    """``workers`` processes that recognize from their own copies of the cells (see the module docstring).

    Every method runs on the event loop the pool was started on.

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
        self._procs: list[_Proc] = []
        self._waiting: deque[_Job] = deque()
        self._closed = False
        self._replacing: set[asyncio.Task[None]] = set()
        #: recognitions a worker failed and the hub answered itself (for tests and the log)
        self.failures = 0

    def pids(self) -> list[int]:
        """The process ids of the workers now running (for tests)."""
        return [p.process.pid for p in self._procs if p.process.pid is not None]

    async def _spawn(self) -> _Proc:
        # spawn, not fork: the service has threads (the store, Zenoh) a forked child would inherit half-held.
        ctx = multiprocessing.get_context("spawn")
        parent, child = ctx.Pipe(duplex=True)
        process = ctx.Process(target=_serve, args=(child, *self._args), name="artgrid-recognize", daemon=True)
        try:
            await asyncio.to_thread(process.start)
        finally:
            child.close()
        proc = _Proc(process, parent)
        self._procs.append(proc)
        asyncio.get_running_loop().add_reader(parent.fileno(), self._readable, proc)
        return proc

    async def warm(self, cells: list[tuple[str, int, int]]) -> None:
        """Start every worker and load ``cells`` (name, generation, last id) in each."""
        try:
            procs = [await self._spawn() for _ in range(self.workers)]
            await asyncio.gather(*(p.started for p in procs))
        except BaseException as exc:
            await self.close()
            if isinstance(exc, WorkerFailed):
                raise RuntimeError(f"the recognize workers did not start ({exc})") from None
            raise
        loaded = []
        for proc in procs:
            job = _Job(("warm", (cells,)), asyncio.get_running_loop().create_future())
            self._send(proc, job)
            loaded.append(job.future)
        try:
            await asyncio.gather(*loaded)
        except WorkerFailed as exc:
            await self.close()
            raise RuntimeError(f"the recognize workers did not start ({exc})") from None

    def _send(self, proc: _Proc, job: _Job) -> None:
        proc.job = job
        try:
            proc.conn.send(job.message)
        except (OSError, EOFError) as exc:  # the worker is gone; its pipe's end says so to _readable too
            self._lost(proc, f"cannot reach it ({exc})")

    def _readable(self, proc: _Proc) -> None:
        try:
            ok, value = proc.conn.recv()
        except (EOFError, OSError) as exc:
            self._lost(proc, f"its pipe closed ({type(exc).__name__})")
            return
        except Exception as exc:  # an answer that cannot be read: that worker is replaced
            self._lost(proc, f"unreadable answer ({type(exc).__name__}: {exc})")
            return
        if not proc.ready:
            if ok:
                proc.ready = True
                if not proc.started.done():
                    proc.started.set_result(None)
                self._dispatch()
            else:
                if not proc.started.done():
                    proc.started.set_exception(value)
                self._lost(proc, str(value))
            return
        job, proc.job = proc.job, None
        if job is not None and not job.future.done():
            if ok:
                job.future.set_result(value)
            else:
                job.future.set_exception(value)
        self._dispatch()

    def _dispatch(self) -> None:
        for proc in list(self._procs):  # a failed send removes its worker from the list
            if proc.ready and proc.job is None:
                while self._waiting and self._waiting[0].future.done():  # its caller went away meanwhile
                    self._waiting.popleft()
                if not self._waiting:
                    return
                self._send(proc, self._waiting.popleft())

    def _lost(self, proc: _Proc, why: str) -> None:
        """``proc`` died or cannot be used: fail its job (the hub answers it) and start another worker."""
        if proc not in self._procs:
            return
        self._procs.remove(proc)
        loop = asyncio.get_running_loop()
        loop.remove_reader(proc.conn.fileno())
        proc.conn.close()
        if proc.process.is_alive():
            proc.process.kill()
        if not proc.started.done():
            proc.started.set_exception(WorkerFailed(f"a recognize worker did not start: {why}"))
        job, proc.job = proc.job, None
        if job is not None and not job.future.done():
            job.future.set_exception(WorkerFailed(f"a recognize worker failed: {why}"))
        if self._closed:
            return
        if proc.ready:
            log.error("a recognize worker died (%s); starting another", why)
        if not any(p.ready for p in self._procs):
            while self._waiting:  # nobody to serve them soon: the hub answers them itself
                waiting = self._waiting.popleft()
                if not waiting.future.done():
                    waiting.future.set_exception(WorkerFailed("no recognize worker is up"))
        if proc.ready:  # a worker that never came up is not restarted in a loop
            task = loop.create_task(self._replace(proc))
            self._replacing.add(task)
            task.add_done_callback(self._replacing.discard)

    async def _replace(self, old: _Proc) -> None:
        await asyncio.to_thread(_join, [old.process])
        try:
            proc = await self._spawn()
            await proc.started
        except Exception as exc:
            log.error("cannot start a recognize worker: %s", exc)

    async def wait_ready(self) -> None:
        """Until every replacement started after a failure is up (for tests)."""
        while self._replacing:
            await asyncio.gather(*self._replacing, return_exceptions=True)

    async def recognize(self, name: str, generation: int, last: int, scene: Scene) -> ARTgridResult:
        """Recognize ``scene`` on cell ``name`` at (``generation``, log row ``last``) in a worker.

        Raises
        ------
        ValueError
            The network refuses the observation (as in process).
        WorkerFailed
            No worker could answer; the caller recognizes in process.
        """
        rows = [(int(o.type), float(o.x), float(o.y), float(o.rotation), float(o.scale)) for o in scene]
        job = _Job(("recognize", (name, generation, last, rows)), asyncio.get_running_loop().create_future())
        if not any(p.ready for p in self._procs):
            self.failures += 1
            raise WorkerFailed("no recognize worker is up")
        self._waiting.append(job)
        self._dispatch()
        try:
            result: ARTgridResult = await job.future
            return result
        except WorkerFailed as exc:
            self.failures += 1
            log.warning("recognize worker: %s; answered in process", exc)
            raise
        except asyncio.CancelledError:
            with contextlib.suppress(ValueError):  # never sent; one that was sent ends and its answer is dropped
                self._waiting.remove(job)
            raise

    async def close(self) -> None:
        """Stop the workers (each finishes the recognition it is running) and fail what still waits."""
        self._closed = True
        for task in list(self._replacing):
            task.cancel()
        while self._waiting:
            job = self._waiting.popleft()
            if not job.future.done():
                job.future.set_exception(WorkerFailed("the recognize workers are stopping"))
        procs, self._procs = self._procs, []
        loop = asyncio.get_running_loop()
        for proc in procs:
            loop.remove_reader(proc.conn.fileno())
            with contextlib.suppress(OSError, EOFError):
                proc.conn.send(None)
        await asyncio.to_thread(_join, [p.process for p in procs])
        for proc in procs:
            proc.conn.close()
            if proc.job is not None and not proc.job.future.done():
                proc.job.future.set_exception(WorkerFailed("the recognize workers are stopping"))


def _join(processes: list[BaseProcess]) -> None:
    for process in processes:
        process.join(_STOP_GRACE)
        if process.is_alive():
            process.kill()
            process.join()
