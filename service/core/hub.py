"""The service core: every cell of this instance, their durable memories, and the operations on them.

Transport-free: the REST app, the Zenoh endpoint and the web page all call :class:`CellHub`. Every method
raises a :class:`~service.core.errors.ServiceError` subclass for bad input or unknown things; CPU and disk work
runs in worker threads so the event loop never blocks.

Decisions where the contract is silent:

- A *learn* observation for a missing cell creates it with the default configuration (``cell_created``);
  a *recognize* observation for a missing cell answers ``cell_not_found`` (recognizing never changes memory,
  and creating a cell is a change).
- An observation needs at least one object (an empty scene has no structure to learn or recognize).
- ``CellInfo.observations`` counts the learning events in the cell's log (recognitions are not stored).
- A cell name outside this instance's ``cells`` patterns is answered as ``cell_not_found``, naming the instance.
- In a flat network (no Ga1 level) the category tree lists each Ga2 category as a node without children.
- Learning, commit and publication of one event run in a task shielded from cancellation: a client that hangs
  up mid-request can never leave the memory and the store disagreeing.
"""

from __future__ import annotations

import asyncio
import contextlib
import contextvars
import dataclasses
import fnmatch
import logging
import re
import time
import uuid
from collections import Counter
from collections.abc import Awaitable, Callable, Iterator, Sequence
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

import schemas
from schemas import CELL_PATTERN, MAX_OBJECTS
from service.artgrid import ARTgrid, ARTgridConfig, ARTgridResult, ObjectTuple
from service.core import convert
from service.core.build import BuildBook, Part, plan_order, where_it_stands
from service.core.camera import NO_CAMERA, CameraSetup
from service.core.cell import Cell, LearnEvent, QueuedLearn
from service.core.errors import (
    AmbiguousScene,
    BadInput,
    CategoryNotFound,
    CellExists,
    CellLimit,
    CellNotFound,
    CellQuarantined,
    ImagesBusy,
    NoBridge,
    NoBridgeLink,
    NotReady,
    PayloadTooLarge,
    RateLimited,
    ServiceError,
    StoreUnavailable,
    UnknownCategory,
)
from service.core.group import GroupCommit, append_deferring
from service.core.ratelimit import RateLimiter
from service.core.readers import ReaderPool, WorkerFailed
from service.core.replay import Loaded, Unloadable, apply_row, follow, grid_for, load, net_objects
from service.perception.catalog import Catalog
from service.perception.errors import ImageTooLargeError, PerceptionError
from service.perception.imageio import ImageLimits
from service.perception.objects import Scene
from service.settings import Settings
from service.store import Append, LeaseConflict, LogRow, Store, StoreUnavailableError, encode, open_store
from service.store.snapshot import (
    CHECKPOINT_COMPRESSION,
    ImportLimits,
    ImportRefused,
    ImportTooLarge,
    read_cell_snapshot,
)

__all__ = ["CellHub", "Listener"]

log = logging.getLogger(__name__)
T = TypeVar("T")
Listener = Callable[[schemas.ObserveReply], None]
_CELL_RE = re.compile(CELL_PATTERN)
#: How many checked cell names the hub remembers (any name may be asked for, so the set is bounded).
_NAMES_KEPT = 4096
EXPORT_KIND = "artgrid-cell-export"
class _Retry(Exception):
    """The cell was deleted while the event queued: the request starts over (and creates the cell afresh)."""


async def _in_store(fn: Callable[..., T], *args: Any, failed: str, **kwargs: Any) -> T:
    """Run a store call in a worker thread; a database that refuses or cannot answer (full disk, I/O, lock, down)
    is a clear 503 (``failed`` names what happened, with ``{exc}`` for the store's reason), never a 500."""
    try:
        return await asyncio.to_thread(fn, *args, **kwargs)
    except StoreUnavailableError as exc:
        log.error("the memory store failed: %s", exc)
        raise StoreUnavailable("the memory store " + failed.format(exc=exc)) from None


async def _write(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    return await _in_store(fn, *args, failed="could not commit the change ({exc}); nothing was changed", **kwargs)


async def _read(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    return await _in_store(fn, *args, failed="could not be read ({exc}); try again", **kwargs)


def _state_bytes(net: ARTgrid) -> bytes:
    """A checkpoint of ``net`` (compressed as :data:`~service.store.snapshot.CHECKPOINT_COMPRESSION` says)."""
    return encode(net.state_dict(), compress=CHECKPOINT_COMPRESSION)


def _held_state_bytes(net: ARTgrid) -> bytes:
    """:func:`_state_bytes` of a network nothing changes until this returns (a cell's copy held as a reader holds
    it): encoded from its own weight arrays, with no copy of them."""
    return encode(net.state_dict(copy=False), compress=CHECKPOINT_COMPRESSION)


class CellHub:
    """Owns all cells of this instance.

    Parameters
    ----------
    settings : Settings
        ``store`` or ``data_dir`` (where the memory lives), ``cells`` (names owned), ``checkpoint_every``,
        ``instance_name``, ``max_image_pixels``, ``max_body_bytes``.
    catalog : Catalog, optional
        Object types; the default catalog when omitted.
    """

    def __init__(self, settings: Settings | None = None, catalog: Catalog | None = None) -> None:
        self.settings = settings or Settings()
        self.catalog = catalog or Catalog.default()
        self.ready = False
        self._store: Store | None = None
        self._cells: dict[str, Cell] = {}
        self._cells_lock = asyncio.Lock()
        self._group: GroupCommit | None = None
        self._listeners: list[Listener] = []
        #: Build orders planned here and their progress; publish_order sends an order to the bridge (the Zenoh
        #: endpoint sets it), build listeners hear every change of a tracked order.
        self.builds = BuildBook()
        self.publish_order: Callable[[schemas.BuildOrder], None] | None = None
        #: Whether a bridge serves a cell (the Zenoh endpoint asks the bridges' liveliness tokens).
        self.bridge_present: Callable[[str], Awaitable[bool]] | None = None
        self._build_listeners: list[Callable[[schemas.BuildStatus], None]] = []
        #: cells whose last commit failed on a shared store: it may have landed anyway, so reload before writing
        self._unsure: set[str] = set()
        #: observations answered, by (cell, mode), for the metrics
        self.observed: Counter[tuple[str, str]] = Counter()
        self._import_slot = asyncio.Semaphore(1)
        #: cells whose stored memory could not be loaded, with the reason (``replay.Unloadable``)
        self._quarantined: dict[str, str] = {}
        self._creations = RateLimiter(self.settings.cell_creations_per_minute)
        self._image_limits = ImageLimits(
            max_width=8192, max_height=8192, max_pixels=self.settings.max_image_pixels,
            max_bytes=self.settings.max_body_bytes,
        )
        self._decode_slots = asyncio.Semaphore(self.settings.max_decodes)
        self._decode_waiting = 0
        #: each cell's camera setup (cells without one use the default camera)
        self._cameras: dict[str, CameraSetup] = {}
        self._camera_lock = asyncio.Lock()
        #: the recognize worker processes (``--recognize-workers``), started with the hub
        self._readers: ReaderPool | None = None
        #: the cells' background checkpoints being written (:meth:`_checkpoint`)
        self._checkpointers: set[asyncio.Task[None]] = set()
        #: observations and demonstrations being answered now (a recognition alone runs on the event loop)
        self._observing = 0
        #: names that passed :meth:`_check_name` (its pattern and the instance's ``cells``), at most ``_NAMES_KEPT``
        self._names_ok: set[str] = set()

    # -- life cycle -----------------------------------------------------------------------------------------------

    async def start(self) -> None:
        """Open the store, lease this instance's cells when it is shared, and load every cell.

        A cell is its latest checkpoint + the log after it; one that cannot be loaded is quarantined. From a shared
        store (PostgreSQL) only the cells this instance's patterns match are loaded, after the lease is taken; a
        standby waits for the lease here, following the cells' logs meanwhile.
        """
        store = await asyncio.to_thread(open_store, self.settings.store_address(), **self.settings.store_options())
        self._store = store
        warm: dict[str, Loaded] = {}
        try:
            if store.shared:
                await self._claim(store, warm)
            for name, config in await asyncio.to_thread(store.cells):
                if store.shared and not self._serves(name):
                    continue
                try:
                    got = await asyncio.to_thread(self._follow_one, store, name, config, warm.pop(name, None))
                except Unloadable as exc:
                    # One bad row stops one cell, not the service: every other cell serves.
                    self._quarantined[name] = str(exc)
                    log.error("cell %s is quarantined: %s", name, exc)
                    continue
                self._cells[name] = Cell(name, got.net, got.events, got.last)
                raw = await asyncio.to_thread(store.camera, name)
                if raw is not None:
                    try:
                        self._cameras[name] = CameraSetup.from_bytes(raw, self._image_limits)
                    except (ValueError, KeyError, TypeError) as exc:
                        log.warning("cell %s: stored camera setup unusable (%s); using the default camera", name, exc)
        except BaseException:
            self._store = None
            await asyncio.to_thread(store.close)
            raise
        if self.settings.recognize_workers:
            await self._start_readers()
        self.ready = True
        log.info("loaded %d cell(s) from %s", len(self._cells), store.location)

    async def _start_readers(self) -> None:
        readers = ReaderPool(
            self.settings.recognize_workers, self.settings.store_address(), self.settings.store_options(),
            self.catalog, self.settings.max_grid_side,
        )
        try:
            await readers.warm([(c.name, c.generation, c.front_last_id) for c in self._cells.values()])
        except BaseException:
            await readers.close()
            raise
        self._readers = readers
        log.info("%d recognize worker process(es) started", readers.workers)

    def _follow_one(self, store: Store, name: str, config: dict[str, Any], known: Loaded | None) -> Loaded:
        return follow(store, name, config, self.catalog, known, max_grid_side=self.settings.max_grid_side)

    async def _claim(self, store: Store, warm: dict[str, Loaded]) -> None:
        """Take the lease; a standby waits for it, keeping ``warm`` copies of the cells it is to take over."""
        loop = asyncio.get_running_loop()

        def lost(message: str) -> None:
            loop.call_soon_threadsafe(self._lease_lost, message)

        store.on_lost = lost
        patterns = list(self.settings.cells)
        waiting = False
        while True:
            try:
                # A standby's claim retries inside for a second, right when the blocking lease expires.
                await asyncio.to_thread(
                    store.claim, self.settings.instance_name, patterns, wait=1.0 if self.settings.standby else 0.0
                )
                return
            except LeaseConflict as exc:
                if not self.settings.standby:
                    raise
                if not waiting:
                    log.warning("standby: %s; taking the cells over when that lease ends", exc)
                    waiting = True
            except StoreUnavailableError as exc:
                if not self.settings.standby:
                    raise
                # A standby outlives a database restart: it goes on waiting once the database is back.
                log.warning("standby: cannot reach the store (%s); trying again", exc)
                await asyncio.sleep(1.0)
                continue
            await self._follow(store, warm)

    async def _follow(self, store: Store, warm: dict[str, Loaded]) -> None:
        """Bring the standby's copies up to date with the store (a failure only costs a fresh load later)."""
        try:
            stored = [(n, c) for n, c in await asyncio.to_thread(store.cells) if self._serves(n)]
            for name in set(warm) - {n for n, _ in stored}:
                del warm[name]
            for name, config in stored:
                known = warm.pop(name, None)
                warm[name] = await asyncio.to_thread(self._follow_one, store, name, config, known)
        except (StoreUnavailableError, ValueError) as exc:
            log.warning("standby: cannot follow the cells' logs (%s); loading them when taking over", exc)
            warm.clear()

    def _lease_lost(self, message: str) -> None:
        # Another instance owns the cells now: this one's memory may fall behind, and its writes are fenced off.
        log.error("%s; this instance stops serving (restart it, with --standby to wait for the cells)", message)
        self.ready = False

    def _serves(self, name: str) -> bool:
        return any(fnmatch.fnmatchcase(name, p) for p in self.settings.cells)

    async def close(self) -> None:
        """Stop the recognize workers, checkpoint every cell that changed since its last checkpoint, then close the
        store."""
        self.ready = False
        readers, self._readers = self._readers, None
        if readers is not None:
            await readers.close()
        store = self._store
        if store is None:
            return
        try:
            # The background checkpoints end with the one they are writing (ready is False: none starts again).
            await asyncio.gather(*list(self._checkpointers), return_exceptions=True)
            for cell in list(self._cells.values()):
                await cell.settle()
                if cell.events_since_checkpoint and not cell.deleted:
                    net, last = cell.front, cell.front_last_id
                    blob = await asyncio.to_thread(_state_bytes, net)
                    try:
                        written = await asyncio.to_thread(store.offer_checkpoint, cell.name, last, cell.events, blob)
                    except StoreUnavailableError as exc:
                        # Nothing is lost: the log has every event, the next start replays them.
                        log.error("cell %s: checkpoint at shutdown refused (%s); its log is replayed", cell.name, exc)
                        continue
                    if written:
                        cell.events_since_checkpoint = 0
        finally:
            await asyncio.to_thread(store.close)
            self._store = None

    def _require_store(self) -> Store:
        if self._store is None:
            raise NotReady("the service is not ready (store not open)")
        return self._store

    def _require_ready(self) -> Store:
        if not self.ready or self._store is None:
            raise NotReady("the service is starting or stopping")
        return self._store

    # -- listeners ------------------------------------------------------------------------------------------------

    def add_listener(self, fn: Listener) -> Callable[[], None]:
        """Call ``fn(reply)`` on the event loop after every observe/demonstrate reply; returns an unsubscribe."""
        self._listeners.append(fn)

        def remove() -> None:
            if fn in self._listeners:
                self._listeners.remove(fn)

        return remove

    def _publish(self, cell: Cell, reply: schemas.ObserveReply) -> None:
        cell.recent.append(reply)
        self.observed[(reply.cell, reply.mode)] += 1
        for fn in list(self._listeners):
            try:
                fn(reply)
            except Exception:
                log.exception("observe listener %r failed", fn)

    def recent(self, name: str, limit: int = 20) -> list[schemas.ObserveReply]:
        """The latest replies of a cell kept in memory, newest first (at most 100 are kept)."""
        cell = self._get(name)
        items = list(cell.recent)
        items.reverse()
        return items[: max(0, limit)]

    # -- helpers --------------------------------------------------------------------------------------------------

    def _check_name(self, name: str) -> None:
        if isinstance(name, str) and name in self._names_ok:
            return
        if not isinstance(name, str) or not _CELL_RE.match(name):
            raise BadInput(
                f"bad cell name {name!r}: use 1-64 of A-Z a-z 0-9 _ -, starting with a letter or digit"
            )
        if not any(fnmatch.fnmatchcase(name, p) for p in self.settings.cells):
            raise CellNotFound(f"cell {name!r} is not served by instance {self.settings.instance_name!r}")
        if len(self._names_ok) >= _NAMES_KEPT:
            self._names_ok.clear()
        self._names_ok.add(name)

    def _camera(self, name: str) -> CameraSetup:
        """The cell's camera setup, the shared default for a cell without one."""
        return self._cameras.get(name, NO_CAMERA)

    def _check_quarantine(self, name: str) -> None:
        reason = self._quarantined.get(name)
        if reason is not None:
            raise CellQuarantined(
                f"cell {name!r} is quarantined: {reason}; check it with `artgrid store check`, then import a "
                "good snapshot over it (replace=true) or delete it"
            )

    def _get(self, name: str) -> Cell:
        self._check_name(name)
        self._check_quarantine(name)
        cell = self._cells.get(name)
        if cell is None:
            raise CellNotFound(f"no cell named {name!r}")
        return cell

    @staticmethod
    def _check_alive(cell: Cell) -> None:
        # A request that looked the cell up and then queued behind its deletion must not act on the dead copy.
        if cell.deleted:
            raise CellNotFound(f"no cell named {cell.name!r}")

    def _may_create(self, name: str, client: str) -> None:
        """The cap on cells and the client's creation allowance; the caller holds ``_cells_lock``."""
        if len(self._cells) >= self.settings.max_cells:
            raise CellLimit(
                f"cannot create cell {name!r}: this instance holds {len(self._cells)} cells, the most it may "
                f"(--max-cells); delete one first"
            )
        if not self._creations.allow(client):
            raise RateLimited(
                f"cannot create cell {name!r}: this client created "
                f"{self.settings.cell_creations_per_minute:g} cells within a minute (--cell-creations-per-minute)"
            )

    async def _get_or_create(self, name: str, client: str) -> tuple[Cell, bool]:
        self._check_name(name)
        self._check_quarantine(name)
        cell = self._cells.get(name)
        if cell is not None:
            return cell, False
        async with self._cells_lock:
            cell = self._cells.get(name)
            if cell is not None:
                return cell, False
            self._may_create(name, client)
            cfg = ARTgridConfig()
            await _write(self._require_ready().create_cell, name, cfg.to_dict())
            cell = Cell(name, ARTgrid(cfg), 0, 0)
            self._cells[name] = cell
            return cell, True

    @staticmethod
    async def _shielded(coro: Awaitable[T]) -> T:
        # The inner task runs to completion even if the request is cancelled.
        return await asyncio.shield(asyncio.ensure_future(coro))

    def _info(self, cell: Cell) -> schemas.CellInfo:
        net = cell.front
        return schemas.CellInfo(
            name=cell.name,
            ga1_categories=net.n_ga1,
            ga2_categories=net.n_ga2,
            observations=cell.events,
            config=net.config.to_dict(),
            owner=self.settings.instance_name[:128],
        )

    async def _detect(self, data: bytes, cell: str, budget: _CpuBudget | None = None) -> Scene:
        """Objects in an image of ``cell``, through the cell's calibration and empty-table image, within the
        decoding budgets (slots, queue, the request's CPU time)."""
        from service.perception.detection import detect

        camera = self._camera(cell)
        budget = budget or _CpuBudget(self.settings.image_cpu_seconds)
        budget.check()
        if self._decode_slots.locked() and self._decode_waiting >= self.settings.max_decode_waiting:
            raise ImagesBusy(
                f"{self.settings.max_decodes} images are being decoded and {self._decode_waiting} requests wait "
                "for a slot (--max-decodes, --max-decode-waiting); try again shortly"
            )

        def timed() -> tuple[Scene, float]:
            began = time.thread_time()
            found = detect(
                data, camera.calibration, self.catalog, limits=self._image_limits,
                background=camera.background_image(),
            )  # fmt: skip
            return list(found), time.thread_time() - began

        waiting = True
        self._decode_waiting += 1
        try:
            async with self._decode_slots:
                self._decode_waiting -= 1
                waiting = False
                work = asyncio.ensure_future(asyncio.to_thread(timed))
                try:
                    found, spent = await asyncio.shield(work)
                except asyncio.CancelledError:
                    # The thread cannot be stopped: keep its slot until it ends, so no more decode at once
                    # than --max-decodes even when their clients hang up.
                    await asyncio.wait([work])
                    raise
        except ImageTooLargeError as exc:
            raise PayloadTooLarge(f"image too large: {exc}") from None
        except PerceptionError as exc:
            raise BadInput(f"image: {exc}") from None
        finally:
            if waiting:
                self._decode_waiting -= 1
        budget.spend(spent)
        if len(found) > MAX_OBJECTS:
            raise BadInput(f"the image shows {len(found)} objects, more than the limit of {MAX_OBJECTS}")
        return found

    def _doubtful(self, cell: str, objects: Sequence[Any]) -> list[int]:
        """Indices of detected objects below the cell's confidence threshold."""
        threshold = self._camera(cell).min_confidence
        return [i for i, o in enumerate(objects) if getattr(o, "confidence", 1.0) < threshold]

    def _seen(self, cell: str, scene: Sequence[Any]) -> list[schemas.SeenObject]:
        seen = convert.seen(scene, self.catalog)
        for i in self._doubtful(cell, scene[: len(seen)]):
            seen[i] = seen[i].model_copy(update={"doubtful": True})
        return seen

    def _refuse_doubtful(self, cell: str, scene: Sequence[Any], where: str = "") -> None:
        """Raise AmbiguousScene if any detected object of ``scene`` is doubtful (the image is not learned)."""
        bad = self._doubtful(cell, scene)
        if not bad:
            return
        threshold = self._camera(cell).min_confidence
        detail = [
            {
                "object": str(i), "type": self.catalog[int(scene[i].type)].name, "x": f"{scene[i].x:.1f}",
                "y": f"{scene[i].y:.1f}", "confidence": f"{scene[i].confidence:.3f}",
            }
            for i in bad
        ]  # fmt: skip
        listed = ", ".join(
            f"#{d['object']} {d['type']} at ({d['x']}, {d['y']}) confidence {d['confidence']}" for d in detail
        )
        raise AmbiguousScene(
            f"{where}{len(bad)} of {len(scene)} objects are doubtful (below the cell's threshold {threshold:g}): "
            f"{listed}; nothing was learned",
            detail,
        )

    async def _scene(
        self, objects: Sequence[schemas.ObjectPose] | None, image: schemas.ImageData | None, cell: str
    ) -> Scene:
        if objects is not None:
            scene: Scene = convert.resolve_objects(objects, self.catalog)
            if not scene:
                raise BadInput("the observation has no objects: a structure needs at least one")
            return scene
        assert image is not None
        scene = await self._detect(bytes(image.data), cell)
        if not scene:
            raise BadInput("no objects were found in the image")
        return scene

    # -- observations ---------------------------------------------------------------------------------------------

    @contextlib.contextmanager
    def _answering(self) -> Iterator[None]:
        """Count an observation or demonstration as being answered while the block runs (see :meth:`_recognize`)."""
        self._observing += 1
        try:
            yield
        finally:
            self._observing -= 1

    async def observe(
        self, obs: schemas.Observation, *, source: str = "rest", client: str = ""
    ) -> schemas.ObserveReply:
        """Learn from or recognize one observation; learn replies only after the event is committed."""
        with self._answering():
            return await self._observe(obs, source, client)

    async def _observe(self, obs: schemas.Observation, source: str, client: str) -> schemas.ObserveReply:
        self._require_ready()
        self._check_name(obs.cell)
        if obs.mode == "recognize":
            self._get(obs.cell)
        scene = await self._scene(obs.objects, obs.image, obs.cell)
        if obs.mode == "learn":
            self._refuse_doubtful(obs.cell, scene)
        sequence = None if obs.sequence is None else tuple(obs.sequence)
        seen = self._seen(obs.cell, scene)
        return await self._run(obs.cell, obs.mode, scene, seen, sequence, source, [], client or source)

    async def demonstrate(
        self, demo: schemas.Demonstration, *, source: str = "rest", client: str = ""
    ) -> schemas.ObserveReply:
        """Turn ordered frames into (final scene, order of appearance) and learn or recognize it."""
        with self._answering():
            return await self._demonstrate(demo, source, client)

    async def _demonstrate(self, demo: schemas.Demonstration, source: str, client: str) -> schemas.ObserveReply:
        self._require_ready()
        self._check_name(demo.cell)
        if demo.mode == "recognize":
            self._get(demo.cell)
        images = sum(1 for frame in demo.frames if frame.objects is None)
        if images > self.settings.max_image_frames:
            raise PayloadTooLarge(
                f"the demonstration has {images} image frames, more than the limit of "
                f"{self.settings.max_image_frames} (--max-image-frames)"
            )
        budget = _CpuBudget(self.settings.image_cpu_seconds)
        frames: list[Scene] = []
        for i, frame in enumerate(demo.frames):
            if frame.objects is not None:
                try:
                    frames.append(convert.resolve_objects(frame.objects, self.catalog))
                except BadInput as exc:
                    raise BadInput(f"frames[{i}].{exc}") from None
            else:
                assert frame.image is not None
                try:
                    found = await self._detect(bytes(frame.image.data), demo.cell, budget)
                    if demo.mode == "learn":
                        self._refuse_doubtful(demo.cell, found)
                    frames.append(found)
                except ServiceError as exc:
                    exc.message = f"frames[{i}]: {exc.message}"
                    raise
        from service.perception import sequence_from_frames

        try:
            shown = await asyncio.to_thread(sequence_from_frames, frames, None, self.catalog)
        except PerceptionError as exc:
            raise BadInput(f"demonstration: {exc}") from None
        scene = list(shown.objects)
        if not scene:
            raise BadInput("the demonstration ends with no objects: nothing to learn")
        if len(scene) > MAX_OBJECTS:
            raise BadInput(f"the demonstration shows {len(scene)} objects, more than the limit of {MAX_OBJECTS}")
        sequence = tuple(int(i) for i in shown.sequence) if shown.sequence is not None else None
        seen = self._seen(demo.cell, scene)
        gone = convert.seen([getattr(d, "object", d) for d in shown.disappeared], self.catalog)
        return await self._run(demo.cell, demo.mode, scene, seen, sequence, source, gone, client or source)

    async def _run(
        self,
        name: str,
        mode: schemas.Mode,
        scene: Scene,
        seen: list[schemas.SeenObject],
        sequence: tuple[int, ...] | None,
        source: str,
        disappeared: list[schemas.SeenObject],
        client: str,
    ) -> schemas.ObserveReply:
        objs = net_objects(scene)
        if mode == "recognize":
            cell = self._get(name)

            def recognize(net: ARTgrid) -> ARTgridResult:
                return net.recognize(grid_for(scene, net.config.shape, self.catalog), objs)

            try:
                result = await self._recognize(cell, scene, recognize)
            except ValueError as exc:
                raise BadInput(f"the observation cannot be recognized: {exc}") from None
            reply = convert.reply_from_result(
                result, cell=name, mode=mode, observation_id=None, cell_created=False, objects=seen,
                served_by=self.settings.instance_name, disappeared=disappeared,
            )
            self._publish(cell, reply)
            return reply
        return await self._shielded(self._learn(name, scene, objs, seen, sequence, source, disappeared, client))

    async def _recognize(self, cell: Cell, scene: Scene, here: Callable[[ARTgrid], ARTgridResult]) -> ARTgridResult:
        """A recognize worker's answer from the memory of the front copy now (or later), else ``here(front)``.

        In this process, a recognition that is the only observation being answered runs ``here`` on the event
        loop, not in a worker thread: on this 2-core machine the hop to a thread and back cost 0.6-0.9 ms of CPU
        per recognize (``artgrid bench service``: one client's recognize through a bare socket, the server's CPU
        per request), a sixth of the recognize itself at 100 categories. With other observations in flight it
        keeps the thread, so the loop goes on reading, answering and committing theirs meanwhile; a request
        that arrives during an inline recognition waits for it (at most one recognition, a few ms).
        """
        readers = self._readers
        if readers is not None:
            try:
                return await readers.recognize(cell.name, cell.generation, cell.front_last_id, scene)
            except WorkerFailed:
                pass  # logged by the pool; this process holds the memory too
        if self._observing <= 1:
            return cell.read_here(here)
        return await cell.read(here)

    async def _learn(
        self,
        name: str,
        scene: Scene,
        objs: tuple[ObjectTuple, ...],
        seen: list[schemas.SeenObject],
        sequence: tuple[int, ...] | None,
        source: str,
        disappeared: list[schemas.SeenObject],
        client: str,
    ) -> schemas.ObserveReply:
        """Queue the event on its cell; whoever holds the cell's writer next learns everything queued (in order)
        and commits it in one transaction (see :class:`~service.core.group.GroupCommit`)."""
        self._require_ready()
        logged = convert.logged(scene)
        while True:
            cell, created = await self._get_or_create(name, client)
            item = QueuedLearn(scene, objs, sequence, source, logged, seen, disappeared, created,
                           asyncio.get_running_loop().create_future(), contextvars.copy_context())
            # Queued first, so the cell learns its events in arrival order whichever renders first. Then rendered
            # here, beside whatever the writer is learning (the renderer releases the interpreter lock for most of
            # its time), not by the writer in turn; a writer that takes the event before its grid is ready renders
            # it itself, and a failure is left to the writer, which answers it.
            cell.queue.append(item)
            shape = cell.front.config.shape
            with contextlib.suppress(Exception):
                item.grid, item.shape = await asyncio.to_thread(grid_for, scene, shape, self.catalog), shape
            async with cell.writer:
                # A batch holds at most --learn-batch events: learn batches until this event has its answer.
                while not item.reply.done():
                    await self._learn_queued(cell)
            try:
                return item.reply.result()
            except _Retry:
                continue  # deleted while we queued: a learn observation creates it afresh

    async def _learn_queued(self, cell: Cell) -> None:
        """Learn the next batch of events queued on ``cell`` (the caller holds its writer) and answer each of them.

        Every event taken off the queue is answered, whatever fails on the way (a store that cannot reload the
        cell, a refused commit): its sender waits on that answer and nothing else would give it one.
        """
        batch = cell.queue[: self.settings.learn_batch]
        del cell.queue[: len(batch)]
        try:
            await self._learn_batch(cell, batch)
        except BaseException as exc:
            for it in batch:
                if not it.reply.done():
                    it.reply.set_exception(exc)
            if not isinstance(exc, Exception):
                raise

    async def _learn_batch(self, cell: Cell, batch: list[QueuedLearn]) -> None:
        if cell.deleted:
            for it in batch:
                it.reply.set_exception(_Retry())
            return
        store = self._require_ready()
        if cell.name in self._unsure:
            await self._reload(store, cell)
        shape = cell.front.config.shape

        def grids() -> list[npt.NDArray[np.float32] | Exception]:
            out: list[npt.NDArray[np.float32] | Exception] = []
            for it in batch:
                if it.grid is not None and it.shape == shape:
                    out.append(it.grid)
                    continue
                try:
                    out.append(grid_for(it.scene, shape, self.catalog))
                except Exception as exc:  # this event's own failure, answered alone
                    out.append(exc)
            return out

        ready = all(it.grid is not None and it.shape == shape for it in batch)
        rendered = grids() if ready else await asyncio.to_thread(grids)
        for it, g in zip(batch, rendered, strict=True):
            if isinstance(g, Exception):
                it.reply.set_exception(g)
        batch = [it for it, g in zip(batch, rendered, strict=True) if not isinstance(g, Exception)]
        if not batch:
            return

        async def commit(net: ARTgrid, accepted: list[int]) -> list[int]:
            entries = [
                Append(cell.name, batch[i].logged, batch[i].sequence, batch[i].source, cell.events + j + 1)
                for j, i in enumerate(accepted)
            ]
            try:
                if self.settings.learn_batch == 1:  # a transaction per event, nothing shared
                    ids, _ = await asyncio.to_thread(append_deferring, store, entries)
                else:
                    ids, _ = await self._group_commit(store).commit(entries)
            except StoreUnavailableError as exc:
                log.error("the memory store refused a write: %s", exc)
                if store.shared:  # the commit may have landed although its answer was lost: reload first
                    self._unsure.add(cell.name)
                raise StoreUnavailable(
                    f"the memory store could not commit the change ({exc}); nothing was changed") from None
            cell.events_since_checkpoint += len(accepted)
            return ids

        try:
            events = [LearnEvent(g, it.objs, it.sequence) for g, it in
                      zip([g for g in rendered if not isinstance(g, Exception)], batch, strict=True)]
            outcomes = await cell.learn_batch(events, commit)
        except BaseException as exc:
            for it in batch:
                if not it.reply.done():
                    it.reply.set_exception(exc)
            if not isinstance(exc, Exception):
                raise
            return
        for it, outcome in zip(batch, outcomes, strict=True):
            if isinstance(outcome, ValueError):
                it.reply.set_exception(BadInput(f"the observation cannot be learned: {outcome}"))
                continue
            result, oid = outcome
            reply = convert.reply_from_result(
                result, cell=cell.name, mode="learn", observation_id=oid, cell_created=it.created,
                objects=it.seen, served_by=self.settings.instance_name, disappeared=it.disappeared,
            )
            # Published in commit order, each in its own request's context (listeners may read it).
            it.context.run(self._publish, cell, reply)
            it.reply.set_result(reply)
        if any(it.created for it in batch) and not cell.events:
            await self._drop_unused(cell)
        self._checkpoint_soon(cell)

    def _checkpoint_soon(self, cell: Cell) -> None:
        """Start the cell's background checkpoint when one is due and none is being written (that one looks
        again when it ends, so checkpoints due meanwhile coalesce into one of the newest memory)."""
        if cell.deleted or not self.ready or self._store is None:
            return
        if cell.events_since_checkpoint < self.settings.checkpoint_every + cell.checkpoint_deferred:
            return
        if cell.checkpointer is not None and not cell.checkpointer.done():
            return
        task = asyncio.get_running_loop().create_task(self._checkpoint(cell, self._store))
        cell.checkpointer = task
        self._checkpointers.add(task)
        task.add_done_callback(self._checkpointers.discard)

    async def _checkpoint(self, cell: Cell, store: Store) -> None:
        """Write checkpoints of ``cell`` while one is due, off the learning path.

        The learning events are committed and answered already (the log is the memory; a checkpoint only
        shortens a start). The state is the front copy's, encoded while the copy is held like any reader's (the
        writer does not change a copy with readers), with the id of its last log row and its number of events:
        encoded from the copy's own weight arrays, not from copies of them. At 1000 Ga2 categories the copies were
        154 MB of transient memory and 0.08-0.48 s (warm or fresh memory) with the copy held, then 0.16 s of
        encoding; now the copy is held for the encoding alone, 0.16-0.29 s, and the checkpoint's bytes cost 156
        against 234 ms of CPU (in turn in one process). Written after that, :meth:`Store.offer_checkpoint` stores
        it only if that row is still the cell's, so a reset, delete or import in between drops it. A refusal of the
        store (a full disk) defers the next try by ``--checkpoint-every`` events, as before.
        """
        every = self.settings.checkpoint_every
        while (not cell.deleted and self.ready and self._store is store
               and cell.events_since_checkpoint >= every + cell.checkpoint_deferred):  # fmt: skip
            generation = cell.generation
            try:
                blob, last, events = await cell.read_counted(_held_state_bytes)
                written = await asyncio.to_thread(store.offer_checkpoint, cell.name, last, events, blob)
            except StoreUnavailableError as exc:
                if cell.generation != generation:
                    continue  # the memory was replaced meanwhile: what is due is counted afresh
                # The learning events are committed (the log is the memory); the checkpoint waits
                # --checkpoint-every more events. Said once.
                if not cell.checkpoint_deferred:
                    reason = "the disk is full" if exc.disk_full else f"the store refused it: {exc}"
                    log.warning("cell %s: checkpoint deferred, %s (the learning events were committed; a start "
                                "replays the log since the last checkpoint)", cell.name, reason)
                cell.checkpoint_deferred = cell.events_since_checkpoint
                return
            except Exception:
                log.exception("cell %s: checkpoint failed (the log has every event)", cell.name)
                cell.checkpoint_deferred = cell.events_since_checkpoint
                return
            if cell.generation != generation or cell.deleted:
                continue
            if written:
                if cell.checkpoint_deferred:
                    log.warning("cell %s: checkpoint written again after %d events", cell.name,
                                cell.events_since_checkpoint)
                cell.events_since_checkpoint = cell.events - events
                cell.checkpoint_deferred = 0
            else:
                # Its row is gone or no longer the cell's: the memory changed under it, and is counted afresh.
                log.info("cell %s: a checkpoint of log row %d was dropped (the log changed)", cell.name, last)
                return

    @property
    def commits(self) -> tuple[int, int]:
        """Learning transactions committed so far and the events they held (group commit: events >= transactions)."""
        return (0, 0) if self._group is None else (self._group.transactions, self._group.rows)

    def _group_commit(self, store: Store) -> GroupCommit:
        if self._group is None or self._group.store is not store:
            self._group = GroupCommit(store)
        return self._group

    async def _reload(self, store: Store, cell: Cell) -> None:
        """Read ``cell`` back from the store (the caller holds its writer lock).

        A connection to a database server can break after the server committed but before it said so: the event
        is then in the log although the client was told 503. Reloading makes the memory the log again.
        """
        await cell.catch_up()
        config = cell.front.config.to_dict()
        net, events, last = await _write(load, store, cell.name, config, self.catalog)
        if last != cell.front_last_id:
            log.warning("cell %s: reloaded from the store after an unanswered commit (%d events)", cell.name, events)
            cell.replace(net, events, last)
        self._unsure.discard(cell.name)

    async def _drop_unused(self, cell: Cell) -> None:
        """Remove a cell this request created when its first observation was refused (bad input changes nothing).

        The caller holds the cell's writer lock.
        """
        if cell.events:
            return
        await _write(self._require_ready().delete_cell, cell.name)
        cell.deleted = True
        if self._cells.get(cell.name) is cell:
            del self._cells[cell.name]

    # -- cells ----------------------------------------------------------------------------------------------------

    async def cells(self) -> list[schemas.CellInfo]:
        """Every cell of this instance, by name."""
        self._require_ready()
        return [self._info(self._cells[n]) for n in sorted(self._cells)]

    async def cell(self, name: str) -> schemas.CellInfo:
        """One cell; CellNotFound if missing."""
        self._require_ready()
        return self._info(self._get(name))

    async def create_cell(
        self, name: str, config: schemas.CellConfig | None = None, *, client: str = ""
    ) -> schemas.CellInfo:
        """Create an empty cell with ``config``; CellExists if it exists, BadInput if the config is refused."""
        store = self._require_ready()
        self._check_name(name)
        self._check_quarantine(name)
        cfg = convert.config_from_schema(config)

        async def create() -> schemas.CellInfo:
            async with self._cells_lock:
                if name in self._cells:
                    raise CellExists(f"cell {name!r} exists already")
                self._may_create(name, client)
                if not await _write(store.create_cell, name, cfg.to_dict()):
                    raise CellExists(f"cell {name!r} exists already")
                cell = Cell(name, ARTgrid(cfg), 0, 0)
                self._cells[name] = cell
                return self._info(cell)

        return await self._shielded(create())

    async def delete_cell(self, name: str) -> None:
        """Delete a cell with its log; CellNotFound if missing. A quarantined cell can be deleted."""
        store = self._require_ready()
        self._check_name(name)
        if name in self._quarantined:
            async with self._cells_lock:
                await _write(store.delete_cell, name)
                self._quarantined.pop(name, None)
            return
        cell = self._get(name)

        async def delete() -> None:
            async with self._cells_lock, cell.writer:
                self._check_alive(cell)
                await _write(store.delete_cell, name)
                cell.deleted = True
                self._cameras.pop(name, None)
                if self._cells.get(name) is cell:
                    del self._cells[name]

        await self._shielded(delete())

    async def reset_cell(self, name: str) -> schemas.CellInfo:
        """Forget a cell's memory and log, keeping its configuration."""
        store = self._require_ready()
        cell = self._get(name)

        async def reset() -> schemas.CellInfo:
            async with cell.writer:
                self._check_alive(cell)
                await cell.catch_up()
                await _write(store.reset_cell, name)
                cell.replace(ARTgrid(cell.front.config), 0, 0)
                cell.recent.clear()
                return self._info(cell)

        return await self._shielded(reset())

    # -- the camera -----------------------------------------------------------------------------------------------

    async def camera(self, name: str) -> schemas.CameraInfo:
        """The cell's camera setup; CellNotFound if the cell is missing."""
        self._require_ready()
        self._get(name)
        return self._camera(name).info(name)

    async def _set_camera(
        self, name: str, change: Callable[[CameraSetup], CameraSetup], client: str = ""
    ) -> schemas.CameraInfo:
        """Apply ``change`` to the cell's setup (creating the cell if missing) and store it before it is used."""
        store = self._require_ready()

        async def run() -> schemas.CameraInfo:
            await self._get_or_create(name, client)
            async with self._camera_lock:
                new = change(self._camera(name))
                await _write(store.set_camera, name, new.to_bytes())
                self._cameras[name] = new
                return new.info(name)

        return await self._shielded(run())

    async def calibrate(
        self, name: str, image: bytes, layout: dict[int, tuple[float, float]] | None = None,
        size: float | None = None, *, dry_run: bool = False, client: str = "",
    ) -> schemas.CameraInfo:  # fmt: skip
        """Fit the cell's calibration to the markers in ``image`` and store it (``dry_run``: only report it)."""
        from service.perception.markers import MARKER_SIZE, calibrate_from_markers

        self._require_ready()
        self._check_name(name)
        try:
            fit = await asyncio.to_thread(
                calibrate_from_markers, image, layout, size=MARKER_SIZE if size is None else size,
                limits=self._image_limits,
            )  # fmt: skip
        except ImageTooLargeError as exc:
            raise PayloadTooLarge(f"image too large: {exc}") from None
        except PerceptionError as exc:
            raise BadInput(f"calibration: {exc}") from None

        def change(old: CameraSetup) -> CameraSetup:
            return dataclasses.replace(
                old, calibration=fit.calibration, markers_found=tuple(sorted(fit.found)), residual=fit.residual
            )

        if dry_run:
            return change(self._camera(name)).info(name)
        return await self._set_camera(name, change, client)

    async def set_background(self, name: str, image: bytes, *, client: str = "") -> schemas.CameraInfo:
        """Store ``image`` as the cell's empty table; refused if it shows objects."""
        from service.perception.detection import detect

        self._require_ready()
        self._check_name(name)
        camera = self._camera(name)
        try:
            candidate = await asyncio.to_thread(camera.with_background, image, self._image_limits)
            found = await asyncio.to_thread(detect, image, camera.calibration, self.catalog, limits=self._image_limits)
        except ImageTooLargeError as exc:
            raise PayloadTooLarge(f"image too large: {exc}") from None
        except PerceptionError as exc:
            raise BadInput(f"empty-table image: {exc}") from None
        if found:
            where = ", ".join(f"{self.catalog[o.type].name} at ({o.x:.0f}, {o.y:.0f})" for o in found[:5])
            raise BadInput(
                f"the empty-table image shows {len(found)} object(s) ({where}); clear the table and take it again"
            )
        bg = candidate.background_image()
        return await self._set_camera(name, lambda old: dataclasses.replace(old, background=image, _image=bg), client)

    async def set_camera_settings(self, name: str, settings: schemas.CameraSettings) -> schemas.CameraInfo:
        """Change the threshold, or forget the calibration or the empty-table image; CellNotFound if missing."""
        self._require_ready()
        self._get(name)

        def change(old: CameraSetup) -> CameraSetup:
            new = old
            if settings.min_confidence is not None:
                new = dataclasses.replace(new, min_confidence=float(settings.min_confidence))
            if settings.clear_calibration:
                new = dataclasses.replace(new, calibration=None, markers_found=(), residual=None)
            if settings.clear_background:
                new = dataclasses.replace(new, background=None, _image=None)
            return new

        return await self._set_camera(name, change)

    # -- categories -----------------------------------------------------------------------------------------------

    async def categories(self, name: str) -> schemas.CategoryTree:
        """The cell's memory as a Ga1 -> Ga2 tree."""
        self._require_ready()
        cell = self._get(name)

        def build(net: ARTgrid) -> schemas.CategoryTree:
            views = {v.id: v for v in net.categories()}
            tree: list[schemas.Ga1Node] = []
            if net.config.flat:
                for v in views.values():
                    tree.append(schemas.Ga1Node(category=convert.category_info(name, v), children=[]))
            else:
                for v in views.values():
                    if v.level == 1:
                        kids = [convert.category_info(name, views[c]) for c in v.children if c in views]
                        tree.append(schemas.Ga1Node(category=convert.category_info(name, v), children=kids))
            return schemas.CategoryTree(cell=name, ga1_count=net.n_ga1, ga2_count=net.n_ga2, tree=tree)

        return await cell.read(build)

    async def category(self, name: str, id: int) -> schemas.CategoryInfo:
        """One category; CategoryNotFound if the cell has none with that id."""
        self._require_ready()
        cell = self._get(name)

        def one(net: ARTgrid) -> schemas.CategoryInfo:
            try:
                return convert.category_info(name, net.category(id))
            except KeyError:
                raise CategoryNotFound(f"cell {name!r} has no category {id}") from None

        return await cell.read(one)

    async def prototype_png(self, name: str, id: int) -> bytes:
        """The category's prototype (weights) as a grey PNG."""
        self._require_ready()
        cell = self._get(name)

        def png(net: ARTgrid) -> bytes:
            try:
                view = net.category(id)
            except KeyError:
                raise CategoryNotFound(f"cell {name!r} has no category {id}") from None
            return convert.prototype_png(view.prototype)

        return await cell.read(png)

    # -- build orders ---------------------------------------------------------------------------------------------

    def add_build_listener(self, fn: Callable[[schemas.BuildStatus], None]) -> Callable[[], None]:
        """Call ``fn(status)`` on the event loop whenever a build order is planned or the bridge reports on it."""
        self._build_listeners.append(fn)

        def remove() -> None:
            if fn in self._build_listeners:
                self._build_listeners.remove(fn)

        return remove

    def _build_changed(self, status: schemas.BuildStatus) -> None:
        for fn in list(self._build_listeners):
            try:
                fn(status)
            except Exception:
                log.exception("build listener %r failed", fn)

    async def plan_build(
        self, name: str, req: schemas.BuildRequest, *, publish: bool | None = None
    ) -> schemas.BuildOrder:
        """Plan the order that builds ``req``'s structure in cell ``name`` and, unless ``publish`` is false
        (default: ``req.publish``), hand it to the bridge. Nothing of the memory changes, whatever happens.

        Raises UnknownCategory, NoSequence, PartsMissing, OutOfWorkspace (see :mod:`service.core.build`), BadInput
        for unusable parts or images, NoBridgeLink when the order is to be published but the Zenoh endpoint is off,
        NoBridge when no bridge serves the cell (an order put then would be lost).
        """
        self._require_ready()
        cell = self._get(name)
        publish = req.publish if publish is None else publish
        if publish and self.publish_order is None:
            raise NoBridgeLink("the Zenoh endpoint is off (--no-zenoh): a build order cannot reach the bridge")
        if req.category is not None:
            try:
                info = await self.category(name, req.category)
            except CategoryNotFound:
                raise UnknownCategory(f"cell {name!r} has no category {req.category}") from None
            if info.level != 2:
                raise UnknownCategory(f"category {req.category} of cell {name!r} is a Ga1 category: name a Ga2 one")
            category, steps = info.id, info.assembly_sequence
            x, y, rot = self.settings.build_origin()
            default = schemas.Origin(x=x, y=y, rotation=rot)
        else:
            seen = await self.observe(
                schemas.Observation(cell=name, mode="recognize", objects=req.objects, image=req.image)
            )
            if not seen.recognized or seen.ga2.category is None:
                raise UnknownCategory(f"the scene is not recognized as any Ga2 category of cell {name!r}")
            category, steps = seen.ga2.category, seen.assembly_sequence
            default = where_it_stands(steps) if steps else schemas.Origin(x=0.0, y=0.0)
        if req.parts is not None:
            try:
                loose: Scene = convert.resolve_objects(req.parts, self.catalog)
            except BadInput as exc:
                raise BadInput(f"parts{exc.message.removeprefix('objects')}") from None
        else:
            assert req.parts_image is not None
            try:
                loose = await self._detect(bytes(req.parts_image.data), name)
            except ServiceError as exc:
                exc.message = f"parts_image: {exc.message}"
                raise
        parts = [
            Part(int(o.type), self.catalog.get(int(o.type)).name, schemas.ObjectPose(
                type=int(o.type), x=float(o.x), y=float(o.y), rotation=float(o.rotation), scale=float(o.scale)))
            for o in loose
        ]  # fmt: skip
        order = plan_order(
            cell=name, order_id=req.order_id or f"build-{uuid.uuid4().hex[:12]}", category=category, steps=steps,
            parts=parts, origin=req.origin or default, workspace=self._workspace(cell), names=self._type_names(),
            outlines={t.id: t.local_polygon() for t in self.catalog}, dry_run=req.dry_run,
        )  # fmt: skip
        if publish:
            assert self.publish_order is not None
            if self.bridge_present is not None and not await self.bridge_present(name):
                raise NoBridge(
                    f"no robot bridge serves cell {name!r}, so the order was not sent: start one "
                    f"(artgrid bridge --cell {name}) and try again"
                )
            self.publish_order(order)
            self._build_changed(self.builds.add(order, "sent"))
        return order

    def _workspace(self, cell: Cell) -> tuple[int, int]:
        height, width = cell.front.config.shape
        return int(width), int(height)

    def _type_names(self) -> dict[int, str]:
        return {t.id: t.name for t in self.catalog}

    def build_status(self, name: str, order_id: str) -> schemas.BuildStatus:
        """What the bridge reported about an order this instance planned for cell ``name``."""
        self._get(name)
        return self.builds.get(name, order_id)

    def build_event(self, event: schemas.BuildEvent) -> None:
        """Apply one of the bridge's events (orders this instance did not plan are ignored)."""
        status = self.builds.event(event)
        if status is not None:
            self._build_changed(status)

    # -- export / import ------------------------------------------------------------------------------------------

    async def export_cell(self, name: str) -> bytes:
        """A portable snapshot: ``.npz`` of the network arrays + JSON (config, categories, log, format version)."""
        store = self._require_ready()
        cell = self._get(name)
        # The state and the log are read under the writer lock, so that a reset or import cannot slip in
        # between them and leave a snapshot whose log does not match its memory.
        async with cell.writer:
            state, last = await cell.read_with_id(lambda net: (net.state_dict(), net.config.to_dict(), [
                convert.category_info(name, v).model_dump(mode="json") for v in net.categories()
            ]))
            log = await _read(lambda: list(store.log(name)))
        state_dict, config, categories = state

        def build() -> bytes:
            rows = [r.to_json() for r in log if r.id <= last]
            extra = {
                "kind": EXPORT_KIND,
                "cell": name,
                "config": config,
                "events": len(rows),
                "exported_at": time.time(),
                "categories": categories,
                "log": rows,
            }
            return encode(state_dict, extra, compress=True)

        return await asyncio.to_thread(build)

    def _read_import(self, data: bytes) -> tuple[ARTgrid, list[LogRow]]:
        """A snapshot's network and log, checked completely (:func:`service.store.snapshot.read_cell_snapshot`)."""
        limits = ImportLimits(
            self.settings.max_import_bytes, self.settings.max_import_events, self.settings.max_grid_side
        )
        try:
            return read_cell_snapshot(data, limits, frozenset(self.catalog.ids), self._apply_row)
        except ImportTooLarge as exc:
            raise PayloadTooLarge(str(exc)) from None
        except ImportRefused as exc:
            raise BadInput(str(exc)) from None

    def _apply_row(self, net: ARTgrid, row: LogRow) -> ARTgridResult:
        return apply_row(net, row, self.catalog)

    async def import_cell(
        self, name: str, data: bytes, *, replace: bool = False, client: str = ""
    ) -> schemas.CellInfo:
        """Load a snapshot into ``name``; validated fully before anything changes.

        CellExists if the cell exists and ``replace`` is False.
        """
        store = self._require_ready()
        self._check_name(name)
        if not replace:
            self._check_quarantine(name)  # replace=true over a quarantined cell is its remedy
        async with self._import_slot:  # one snapshot is inflated and checked at a time: memory stays bounded
            net, rows = await asyncio.to_thread(self._read_import, data)
            blob = await asyncio.to_thread(_held_state_bytes, net)  # nothing else has this network yet

        async def install() -> schemas.CellInfo:
            async with self._cells_lock:
                cell = self._cells.get(name)
                if cell is not None and not replace:
                    raise CellExists(f"cell {name!r} exists already (import with replace=true to overwrite)")
                if cell is None:
                    if name not in self._quarantined:
                        self._may_create(name, client)
                    last = await _write(store.replace_cell, name, net.config.to_dict(), rows, blob)
                    self._quarantined.pop(name, None)
                    cell = Cell(name, net, len(rows), last)
                    self._cells[name] = cell
                    return self._info(cell)
                async with cell.writer:
                    await cell.catch_up()
                    last = await _write(store.replace_cell, name, net.config.to_dict(), rows, blob)
                    cell.replace(net, len(rows), last)
                    cell.recent.clear()
                    return self._info(cell)

        return await self._shielded(install())

    # -- introspection for metrics --------------------------------------------------------------------------------

    def category_counts(self) -> list[tuple[str, int, int]]:
        """(cell, Ga1 count, Ga2 count) of every cell, from the front copies."""
        return [(n, c.front.n_ga1, c.front.n_ga2) for n, c in sorted(self._cells.items())]


class _CpuBudget:
    """The CPU seconds the images of one request may still cost; PayloadTooLarge once they are spent."""

    def __init__(self, seconds: float) -> None:
        self.limit = seconds
        self.spent = 0.0

    def check(self) -> None:
        if self.spent > self.limit:
            raise PayloadTooLarge(
                f"decoding this request's images took {self.spent:.1f} s of CPU, more than the budget of "
                f"{self.limit:g} s (--image-cpu-seconds)"
            )

    def spend(self, seconds: float) -> None:
        self.spent += seconds
        self.check()
