"""The Zenoh endpoint of the service: observations, replies and queries over eclipse-zenoh 1.x.

The keys are built and parsed by :mod:`schemas.keys`; this endpoint serves these (``<cell>`` is one key chunk, a
valid cell name)::

    artgrid/<cell>/observe     put    an observation; learned or recognized in arrival order per cell
    artgrid/<cell>/result      sub    every reply of the hub (REST, Zenoh put and Zenoh get alike), ObserveReply JSON
    artgrid/<cell>/error       sub    ErrorReply JSON for a put on ``observe`` that could not be used
    artgrid/<cell>/learn       get    learn from the query's payload, reply ObserveReply JSON
    artgrid/<cell>/recognize   get    recognize the query's payload (memory unchanged), reply ObserveReply JSON
    artgrid/<cell>/background  get    store the payload (PNG/JPEG) as the cell's empty-table image; reply CameraInfo
    artgrid/<cell>/categories  get    reply CategoryTree JSON; with ``?id=N`` the CategoryInfo of category N.
                                      A wildcard key (``artgrid/*/categories``) gets one reply per matching cell.
    artgrid/<cell>/info        get    reply CellInfo JSON (``owner`` names the instance); a wildcard key gets one
                                      reply per matching cell of every instance: the deployment's cells.
    artgrid/<cell>/call        get    one operation on the cell's hub, asked by another instance for a request it
                                      got about this cell (envelope and operations in :mod:`service.bus.calls`).
    artgrid/<cell>/plan, artgrid/<cell>/build/request, artgrid/<cell>/build, artgrid/<cell>/arm/events
                                      build orders: see :mod:`service.bus.builds`.

Payloads (decided):

- An observation is the JSON of :class:`schemas.Observation` (any encoding other than an image one is read as
  JSON), or the raw bytes of a PNG or JPEG image with the Zenoh encoding ``image/png`` or ``image/jpeg``.
- The cell is the key's chunk. A ``cell`` field in the JSON may be left out; when given it must equal the key's
  cell, otherwise the observation is refused (``bad_input``): a message never lands in a cell its key does not
  name, so key-based routing and access rules cannot be bypassed by the payload.
- The mode: the ``learn`` and ``recognize`` queryables fix it. On ``observe`` it comes from the JSON ``mode`` or
  from the attachment parameter ``mode=learn|recognize`` (attachments are the text of Zenoh selector parameters,
  ``k=v;k=v``; a put has no selector, so images need it). Default ``learn``. JSON and attachment, or JSON and
  queryable, that disagree are refused.
- Attachment ``id=<text>`` of a put or get is echoed as ``id=<text>`` in the attachment of the matching
  ``result`` (and ``error``) publication so a sender can pair them; every ``result`` attachment also says
  ``source=rest|zenoh``.
- When the service has a bearer token, learning over Zenoh needs the attachment ``token=<token>`` (and so do
  recognize and categories when reads are protected), exactly as REST needs the Authorization header.

Errors (decided): queryables answer with ``Query.reply_err`` carrying :class:`schemas.ErrorReply` JSON
(encoding ``application/json``), so Zenoh tools show them as errors and an ok reply is always an ObserveReply,
CategoryTree or CategoryInfo. Bad puts publish the ErrorReply on ``artgrid/<cell>/error``. The service keeps
running whatever arrives.

Threading: Zenoh calls the subscriber and queryables on its own threads. Those callbacks only copy the bytes
out and hand the work to the asyncio loop (``call_soon_threadsafe`` / ``run_coroutine_threadsafe``), which calls
the same :meth:`CellHub.observe` as REST: one writer per cell, replies only after commit. Puts go through one
queue per cell drained by one task, so a cell sees them in arrival order: consecutive recognize puts (object
lists) run side by side, up to twice ``--recognize-workers`` at once (one at a time without workers), since they
change nothing; a learn put (or an image) waits until every put before it is answered, and the puts after it wait for
its commit; ``result`` and ``error`` publications of puts leave in arrival order. Publications (``result``, ``error``)
leave through one thread with congestion control BLOCK, so a slow subscriber slows the publisher thread, never
the event loop, and no result is dropped.

Cell ownership: ``Settings.cells`` patterns become the key expressions that are declared (``line-*`` becomes
``artgrid/line-$*/observe``), so with several instances a router sends each cell's traffic to its owner only.
Before declaring anything the bus claims its patterns with liveliness tokens and refuses to start when another
live instance owns an overlapping pattern (:mod:`service.bus.ownership`).
"""

from __future__ import annotations

import asyncio
import contextvars
import fnmatch
import hmac
import json
import logging
import queue
import re
import threading
from collections import deque
from collections.abc import Callable, Coroutine, Iterable
from dataclasses import dataclass, field
from typing import Any, Final, Literal, cast

import pydantic
import zenoh

from schemas import (
    CATEGORY_ID_PATTERN,
    MAX_IMAGE_BYTES,
    MAX_MESSAGE,
    ErrorReply,
    ImageData,
    Mode,
    Observation,
    ObserveReply,
    errors,
    keys,
)
from schemas.keys import CellKey, Topic, cell_key, parse_key
from schemas.session import zenoh_config as session_config
from service.bus.builds import BuildLink
from service.bus.calls import OPS, HubCall
from service.bus.ownership import Ownership
from service.bus.remote import Remote
from service.core.errors import BadInput, NotReady, PayloadTooLarge, ServiceError, Unauthorized
from service.core.hub import CellHub
from service.settings import Settings

__all__ = [
    "IMAGE_ENCODINGS",
    "KEY_ROOT",
    "QueueFull",
    "ZenohBus",
    "decode_observation",
    "error_reply",
    "key_chunks_for",
    "parse_attachment",
    "zenoh_config",
]

log = logging.getLogger(__name__)

KEY_ROOT: Final = keys.ROOT
IMAGE_ENCODINGS: Final = ("image/png", "image/jpeg")
JSON: Final = "application/json"
#: Observations waiting in one cell's queue before further puts are refused with ``queue_full``.
MAX_PENDING: Final = 10_000
#: Payload bytes waiting in all queues together before further puts are refused with ``queue_full`` (a count
#: alone would let 10 000 images of 25 MiB each pile up).
MAX_PENDING_BYTES: Final = 256 * 1024 * 1024
#: Seconds :meth:`ZenohBus.close` lets observations the hub is already serving finish before cancelling them.
_CLOSE_GRACE: Final = 1.0

QueryKind = Literal["learn", "recognize", "categories", "background"]


@dataclass(eq=False)
class _Slot:
    """The publications of one put on ``observe``, held until every put before it on its cell is published."""

    sent: list[tuple[str, bytes | ObserveReply, str | None]] = field(default_factory=list)
    done: bool = False


@dataclass(frozen=True)
class _Request:
    """The Zenoh request the hub is serving, so its listener can mark (and pair) the ``result`` publication."""

    id: str | None
    #: a put's place in its cell's order of publications (None: a get, answered and published at once)
    slot: _Slot | None = None


#: Set while the bus calls the hub; None means the reply came from another transport.
_current: contextvars.ContextVar[_Request | None] = contextvars.ContextVar("artgrid_zenoh_request", default=None)


def _drop(query: zenoh.Query) -> None:
    # A query is finalised for the querier only once every instance is dropped; Python finalisers are too late.
    query.drop()  # type: ignore[no-untyped-call]


class QueueFull(ServiceError):
    """Too many observations of one cell are waiting; the put is refused rather than memory growing unbounded."""

    spec = errors.QUEUE_FULL


class _InvalidPayload(BadInput):
    """A payload that failed schema validation, with pydantic's per-field errors."""

    def __init__(self, message: str, detail: list[dict[str, str]]) -> None:
        super().__init__(message)
        self.detail = detail


def error_reply(exc: BaseException) -> ErrorReply:
    """The :class:`schemas.ErrorReply` sent for ``exc`` (a ServiceError keeps its code, anything else is internal)."""
    if isinstance(exc, ServiceError):
        return exc.spec.reply(str(exc), exc.detail)
    return errors.INTERNAL.reply("internal error; see the service log")


def parse_attachment(raw: bytes | None) -> dict[str, str]:
    """Read an attachment written as Zenoh selector parameters (``mode=recognize;id=7``).

    Raises
    ------
    BadInput
        The attachment is not UTF-8 text.
    """
    if not raw:
        return {}
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise BadInput("the attachment must be UTF-8 text of the form 'key=value;key=value'") from None
    pairs = cast(Iterable[tuple[str, str]], zenoh.Parameters(text))  # the stub types __iter__ loosely
    return dict(pairs)


def cell_of_key(key: str) -> str:
    """The cell named by a concrete key ``artgrid/<cell>/<topic>`` (read by :func:`schemas.keys.parse_key`).

    Raises
    ------
    BadInput
        The chunk is not a valid cell name (wildcards included).
    """
    parsed = parse_key(key)
    if not isinstance(parsed, CellKey):
        raise BadInput(
            f"key {key!r} does not name a cell: expected {keys.KEY_FORM} where <cell> is 1-64 of "
            "A-Z a-z 0-9 _ - starting with a letter or digit"
        )
    return parsed.cell


def _base_encoding(encoding: str | None) -> str:
    return (encoding or "").split(";", 1)[0].strip().lower()


def _validation_error(exc: pydantic.ValidationError, encoding: str) -> BadInput:
    errors = exc.errors(include_url=False)
    if any(e["type"] == "json_invalid" for e in errors):
        return BadInput(
            f"payload is not JSON (encoding {encoding or 'none'}): send the JSON of an Observation, "
            "or raw PNG/JPEG bytes with the encoding image/png or image/jpeg"
        )
    detail = [{"loc": ".".join(str(p) for p in e["loc"]) or "(payload)", "msg": e["msg"]} for e in errors[:20]]
    text = "; ".join(f"{d['loc']}: {d['msg']}" for d in detail)
    return _InvalidPayload(f"payload is not a valid Observation: {text}"[:MAX_MESSAGE], detail)


def decode_observation(
    key: str,
    payload: bytes | None,
    encoding: str | None,
    params: dict[str, str],
    *,
    mode: Mode | None = None,
    max_bytes: int,
) -> Observation:
    """Turn what arrived on ``key`` into an :class:`schemas.Observation` (the rules are in the module docstring).

    Parameters
    ----------
    key
        The concrete key expression the payload arrived on; its second chunk is the cell.
    payload, encoding
        The sample's or query's bytes and Zenoh encoding.
    params
        The attachment parameters (see :func:`parse_attachment`).
    mode
        The mode fixed by the queryable, or None on ``observe``.
    max_bytes
        Largest payload accepted.

    Raises
    ------
    BadInput, PayloadTooLarge
        With a message naming the problem.
    """
    cell = cell_of_key(key)
    wanted = params.get("mode")
    if wanted is not None and wanted not in ("learn", "recognize"):
        raise BadInput(f"attachment mode={wanted!r}: expected 'learn' or 'recognize'")
    if mode is not None and wanted is not None and wanted != mode:
        raise BadInput(f"attachment mode={wanted!r} contradicts the {mode!r} key expression")
    chosen: Mode | None = mode or wanted  # type: ignore[assignment]
    if not payload:
        raise BadInput("empty payload: send the JSON of an Observation, or PNG/JPEG bytes as image/png or image/jpeg")
    if len(payload) > max_bytes:
        raise PayloadTooLarge(f"payload of {len(payload)} bytes is over the limit of {max_bytes} bytes")
    enc = _base_encoding(encoding)
    if enc in IMAGE_ENCODINGS:
        if len(payload) > MAX_IMAGE_BYTES:
            raise PayloadTooLarge(f"image of {len(payload)} bytes is over the limit of {MAX_IMAGE_BYTES} bytes")
        # The bytes are raw here; validating ImageData would read them as base64, so it is built as is.
        image = ImageData.model_construct(encoding=enc, data=payload)
        return Observation(cell=cell, mode=chosen or "learn", image=image)
    try:
        obs = Observation.model_validate_json(payload)
    except pydantic.ValidationError as exc:
        raise _validation_error(exc, enc) from None
    if "cell" in obs.model_fields_set and obs.cell != cell:
        raise BadInput(f"the payload names cell {obs.cell!r} but the key expression {key!r} names cell {cell!r}")
    if chosen is not None and "mode" in obs.model_fields_set and obs.mode != chosen:
        raise BadInput(f"the payload's mode {obs.mode!r} contradicts {chosen!r} (key expression or attachment)")
    return obs.model_copy(update={"cell": cell, "mode": chosen or obs.mode})


def key_chunks_for(patterns: list[str]) -> list[str]:
    """Key chunks to declare for the cell patterns an instance owns (fnmatch patterns -> Zenoh chunk wildcards).

    ``*`` alone is the whole cell space; ``line-*`` becomes ``line-$*``; a pattern Zenoh cannot say (``?``,
    ``[...]``) falls back to ``*`` and the callbacks filter with fnmatch.

    Examples
    --------
    >>> key_chunks_for(["line-*", "cell-7"])
    ['line-$*', 'cell-7']
    >>> key_chunks_for(["cell-?", "a*"])
    ['*']
    """
    chunks: list[str] = []
    for pattern in patterns:
        collapsed = re.sub(r"\*+", "*", pattern)
        if collapsed == "*" or not re.fullmatch(r"[A-Za-z0-9_*-]+", collapsed):
            return ["*"]
        chunk = collapsed.replace("*", "$*")
        if chunk not in chunks:
            chunks.append(chunk)
    return chunks or ["*"]


def zenoh_config(settings: Settings) -> zenoh.Config:
    """The Zenoh configuration of the service's session from its settings."""
    return session_config(
        settings.zenoh_mode, settings.zenoh_connect, settings.zenoh_listen, scouting=settings.zenoh_scouting
    )


@dataclass(frozen=True)
class _Inbound:
    """A put on ``observe``, copied out of Zenoh's buffers on its thread."""

    key: str
    payload: bytes | None
    encoding: str
    attachment: bytes | None
    too_large: int = 0


@dataclass
class _CellQueue:
    items: asyncio.Queue[_Inbound] = field(default_factory=asyncio.Queue)
    task: asyncio.Task[None] | None = None


class _Outbox:
    """One thread that publishes with congestion control BLOCK, in the order things were handed to it."""

    def __init__(self, session: zenoh.Session) -> None:
        self._session = session
        self._queue: queue.SimpleQueue[tuple[str, bytes, str | None] | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="artgrid-zenoh-publish", daemon=True)
        self._thread.start()

    def send(self, key: str, payload: bytes, attachment: str | None) -> None:
        self._queue.put((key, payload, attachment))

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            key, payload, attachment = item
            try:
                self._session.put(
                    key,
                    payload,
                    encoding=JSON,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    attachment=attachment,
                )
            except Exception:  # a closed session or a bad key must not kill the thread mid-queue
                log.exception("cannot publish on %s", key)

    def close(self, timeout: float) -> None:
        self._queue.put(None)
        self._thread.join(timeout)
        if self._thread.is_alive():
            log.warning("zenoh publisher did not finish its queue within %.1f s", timeout)


class ZenohBus:
    """The service as a Zenoh participant (see the module docstring for keys, payloads and errors).

    Parameters
    ----------
    hub
        The cells of this instance; the bus calls the same methods as REST.
    settings
        ``zenoh_mode``, ``zenoh_listen``, ``zenoh_connect``, ``zenoh_scouting``, ``cells``, ``max_body_bytes`` and
        the token settings are used.
    """

    def __init__(self, hub: CellHub, settings: Settings) -> None:
        self.hub = hub
        self.settings = settings
        self._chunks = key_chunks_for(list(settings.cells))
        self._session: zenoh.Session | None = None
        self._entities: list[Any] = []
        self._outbox: _Outbox | None = None
        self._builds = BuildLink(self)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._queues: dict[str, _CellQueue] = {}
        self._pending_bytes = 0
        #: recognize puts of one cell served at once: enough to keep every recognize worker busy; one in process,
        #: where recognitions in threads only take turns holding the interpreter lock
        self._window = 2 * settings.recognize_workers or 1
        self._tasks: set[asyncio.Task[Any]] = set()
        self._unlisten: Callable[[], None] | None = None
        self._token: str | None = None
        self._closing = False
        #: The live owners of the network and this instance's tokens (set by :meth:`start`).
        self.ownership: Ownership | None = None
        #: Gets to other instances' queryables (set by :meth:`start`).
        self.remote: Remote | None = None

    @property
    def running(self) -> bool:
        """True between :meth:`start` and :meth:`close`."""
        return self._session is not None and not self._closing

    @property
    def session(self) -> zenoh.Session:
        """The open Zenoh session (RuntimeError before start)."""
        if self._session is None:
            raise RuntimeError("the Zenoh bus is not started")
        return self._session

    async def start(self) -> None:
        """Open the session and declare the subscriber and queryables; must run on the service's event loop.

        Raises
        ------
        RuntimeError
            When the session cannot be opened (for instance the listen port is taken), naming the endpoints.
        """
        if self._session is not None:
            return
        self._loop = asyncio.get_running_loop()
        self._token = self.settings.token()
        zenoh.init_log_from_env_or("error")
        try:
            session = await asyncio.to_thread(zenoh.open, zenoh_config(self.settings))
        except zenoh.ZError as exc:
            raise RuntimeError(
                f"cannot open the Zenoh session (mode {self.settings.zenoh_mode}, listen {self.settings.zenoh_listen},"
                f" connect {self.settings.zenoh_connect}): {exc}"
            ) from exc
        ownership = Ownership(session, self.settings.instance_name, list(self.settings.cells))
        try:
            await asyncio.to_thread(ownership.claim)
        except BaseException:
            session.close()  # type: ignore[no-untyped-call]
            raise
        self.ownership = ownership
        self.remote = Remote(session)
        self._session = session
        self._closing = False
        self._outbox = _Outbox(session)
        self.hub.publish_order = self._builds.publish
        self.hub.bridge_present = self._builds.bridge_present
        self._unlisten = self.hub.add_listener(self._on_reply)
        try:
            for chunk in self._chunks:
                self._entities.append(
                    session.declare_subscriber(cell_key(chunk, Topic.OBSERVE), self._sample_callback(chunk))
                )
                for kind in ("learn", "recognize", "categories", "background"):
                    self._entities.append(
                        session.declare_queryable(cell_key(chunk, Topic(kind)), self._query_callback(chunk, kind))
                    )
                self._entities.append(
                    session.declare_queryable(cell_key(chunk, Topic.INFO), self._info_callback(chunk))
                )
                self._entities.append(
                    session.declare_queryable(cell_key(chunk, Topic.CALL), self._call_callback(chunk))
                )
                self._entities += self._builds.declare(session, chunk)
        except BaseException:
            await self.close()
            raise
        listen = self.settings.zenoh_listen if self.settings.zenoh_mode != "client" else []
        log.info(
            "zenoh endpoint up: %s mode, listening on %s, connected to %s, cell chunks %s", self.settings.zenoh_mode,
            listen, self.settings.zenoh_connect, self._chunks,
        )

    async def close(self) -> None:
        """Stop taking work, finish what the hub is serving, drop what is still queued, flush publications and
        close the session (quick)."""
        if self._session is None:
            return
        self._closing = True
        if self.hub.publish_order == self._builds.publish:
            self.hub.publish_order = None
            self.hub.bridge_present = None
        for entity in self._entities:
            try:
                entity.undeclare()
            except Exception:
                log.debug("undeclare failed", exc_info=True)
        self._entities.clear()
        dropped = sum(q.items.qsize() for q in self._queues.values())
        if dropped:
            log.warning("zenoh endpoint closing: %d queued observations not processed", dropped)
        await self._finish_in_flight()  # still listening, so what they learn is published on result too
        self._queues.clear()
        self._tasks.clear()
        if self._unlisten is not None:
            self._unlisten()
            self._unlisten = None
        await asyncio.sleep(0)  # the publications handed to the loop's next turn
        if self._outbox is not None:
            self._outbox.close(timeout=1.0)
            self._outbox = None
        if self.ownership is not None:
            self.ownership.release()
            self.ownership = None
        self.remote = None
        session, self._session = self._session, None
        session.close()  # type: ignore[no-untyped-call]
        log.info("zenoh endpoint closed")

    async def _finish_in_flight(self) -> None:
        """Let what the hub is already serving finish (briefly), then cancel the rest.

        A learn is shielded in the hub and commits even when its caller is cancelled, so cancelling it here
        would answer "stopping" for an observation that was in fact learned, and its sender would send it again.
        Queries handed to the loop just before the undeclare start later, so the set is read again until empty.
        """
        deadline = asyncio.get_running_loop().time() + _CLOSE_GRACE
        while True:
            tasks = {q.task for q in self._queues.values() if q.task is not None and not q.task.done()}
            tasks |= {t for t in self._tasks if not t.done()}
            if not tasks:
                return
            remaining = deadline - asyncio.get_running_loop().time()
            if remaining > 0:
                await asyncio.wait(tasks, timeout=remaining)
                continue
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    # --- ownership and access -------------------------------------------------------------------------------

    def _owns(self, chunk: str, key: str, verb: str) -> bool:
        """Whether the entity declared on ``chunk`` should serve ``key`` (owned, and first declaration to match)."""
        try:
            cell = cell_of_key(key)
        except BadInput:
            return chunk == self._chunks[0]  # someone must say why the key is bad; the first declaration does
        if not any(fnmatch.fnmatchcase(cell, p) for p in self.settings.cells):
            return False
        for candidate in self._chunks:
            if zenoh.KeyExpr(cell_key(candidate, Topic(verb))).includes(key):
                return candidate == chunk
        return False

    def _check_token(self, params: dict[str, str], *, write: bool) -> None:
        if self._token is None or not (write or self.settings.protect_reads):
            return
        given = params.get("token")
        if given is None or not hmac.compare_digest(given.encode(), self._token.encode()):
            raise Unauthorized("this service needs its token: add the attachment 'token=<token>'")

    # --- puts on observe ------------------------------------------------------------------------------------

    def _sample_callback(self, chunk: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            # Zenoh's thread: copy out and hand over; nothing here may wait on the loop.
            if self._closing or sample.kind != zenoh.SampleKind.PUT:
                return
            key = str(sample.key_expr)
            if not self._owns(chunk, key, "observe"):
                return
            size = len(sample.payload)
            too_large = size if size > self.settings.max_body_bytes else 0
            attachment = sample.attachment
            item = _Inbound(
                key=key,
                payload=None if too_large else sample.payload.to_bytes(),
                encoding=str(sample.encoding),
                attachment=attachment.to_bytes() if attachment is not None else None,
                too_large=too_large,
            )
            self._call_soon(self._enqueue, item)

        return on_sample

    def _call_soon(self, fn: Callable[..., object], *args: object) -> bool:
        loop = self._loop
        if loop is None or loop.is_closed():
            return False
        try:
            loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:  # the loop closed between the check and the call
            return False
        return True

    def _enqueue(self, item: _Inbound) -> None:
        if self._closing:
            return
        parsed = parse_key(item.key)
        queue_name = parsed.cell if isinstance(parsed, CellKey) else item.key
        cq = self._queues.get(queue_name)
        if cq is None:
            cq = self._queues[queue_name] = _CellQueue()
        size = len(item.payload or b"")
        full = None
        if cq.items.qsize() >= MAX_PENDING:
            full = f"{MAX_PENDING} observations of this cell are waiting"
        elif self._pending_bytes + size > MAX_PENDING_BYTES:
            full = f"{self._pending_bytes} bytes of observations are waiting (limit {MAX_PENDING_BYTES})"
        if full is not None:
            try:
                params: dict[str, str] | None = parse_attachment(item.attachment)
            except BadInput:
                params = None
            self._publish_error(item.key, QueueFull(f"{full}; slow down or use the learn queryable"), params)
            return
        self._pending_bytes += size
        cq.items.put_nowait(item)
        if cq.task is None:
            cq.task = asyncio.get_running_loop().create_task(self._drain(queue_name, cq))

    async def _drain(self, queue_name: str, cq: _CellQueue) -> None:
        """Serve one cell's puts in arrival order.

        Recognitions do not change the memory, so consecutive recognize puts run side by side (at most
        :attr:`_window` at once, as many as the recognize workers can take, see :mod:`service.core.readers`); a
        learn put waits until every put before it is answered, and the puts after it until it is committed, so
        each put sees the memory every put before it left. Publications (``result``, ``error``) leave in arrival
        order whatever order the recognitions end in.
        """
        order: deque[tuple[_Slot, asyncio.Task[None] | None]] = deque()
        try:
            while not self._closing:
                try:
                    item = cq.items.get_nowait()
                    self._pending_bytes -= len(item.payload or b"")
                except asyncio.QueueEmpty:
                    if order:
                        await self._retire(order, wait=True)
                        continue
                    # Everything runs on the loop thread, so no put can slip in between this check and the removal.
                    if self._queues.get(queue_name) is cq:
                        del self._queues[queue_name]
                    return
                slot = _Slot()
                decoded = self._decode_put(item, slot)
                if decoded is None:  # refused: its error waits for the puts before it
                    slot.done = True
                    order.append((slot, None))
                elif decoded[0].mode == "recognize" and decoded[0].image is None:
                    while sum(1 for _, t in order if t is not None and not t.done()) >= self._window \
                            or len(order) >= 4 * self._window:  # fmt: skip
                        await self._retire(order, wait=True)
                    task = asyncio.get_running_loop().create_task(self._observe_put(item.key, *decoded, slot))
                    order.append((slot, task))
                else:
                    while order:
                        await self._retire(order, wait=True)
                    await self._observe_put(item.key, *decoded, slot)
                    order.append((slot, None))
                self._flush(order)
            while order:  # stopping: what already runs ends and is published (close() bounds the wait)
                await self._retire(order, wait=True)
        finally:
            for _, running in order:
                if running is not None:
                    running.cancel()
            if order:
                await asyncio.gather(*(t for _, t in order if t is not None), return_exceptions=True)
                self._flush(order)

    async def _retire(self, order: deque[tuple[_Slot, asyncio.Task[None] | None]], *, wait: bool) -> None:
        """Wait for one running put of ``order`` to end (with ``wait``), then publish the answered ones in order."""
        running = [t for _, t in order if t is not None and not t.done()]
        if wait and running:
            await asyncio.wait(running, return_when=asyncio.FIRST_COMPLETED)
        self._flush(order)

    def _flush(self, order: deque[tuple[_Slot, asyncio.Task[None] | None]]) -> None:
        outbox = self._outbox
        while order and (order[0][1] is None or order[0][1].done()):
            slot, _ = order.popleft()
            slot.done = True
            if outbox is not None:
                for key, payload, attachment in slot.sent:
                    data = payload if isinstance(payload, bytes) else payload.model_dump_json().encode()
                    outbox.send(key, data, attachment)

    def _decode_put(self, item: _Inbound, slot: _Slot) -> tuple[Observation, dict[str, str]] | None:
        """The observation of a put and its attachment; None when refused (its error is put in ``slot``)."""
        params: dict[str, str] | None = None
        try:
            params = parse_attachment(item.attachment)
            if item.too_large:
                raise PayloadTooLarge(
                    f"payload of {item.too_large} bytes is over the limit of {self.settings.max_body_bytes} bytes"
                )
            obs = decode_observation(
                item.key, item.payload, item.encoding, params, max_bytes=self.settings.max_body_bytes
            )
            self._check_token(params, write=obs.mode == "learn")
        except Exception as exc:
            if not isinstance(exc, ServiceError):
                log.exception("zenoh observation on %s failed", item.key)
            self._publish_error(item.key, exc, params, slot)
            return None
        return obs, params

    async def _observe_put(self, key: str, obs: Observation, params: dict[str, str], slot: _Slot) -> None:
        token = _current.set(_Request(params.get("id"), slot))
        try:
            await self.hub.observe(obs, source="zenoh")  # the hub listener puts the result in the slot
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            if not isinstance(exc, ServiceError):
                log.exception("zenoh observation on %s failed", key)
            self._publish_error(key, exc, params, slot)
        finally:
            _current.reset(token)

    # --- queries ----------------------------------------------------------------------------------------------

    def _query_callback(self, chunk: str, kind: QueryKind) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            key = str(query.key_expr)
            if kind == "categories" and ("*" in key or "$" in key):
                wildcard = True
            else:
                wildcard = False
                if not self._owns(chunk, key, kind):
                    _drop(query)
                    return
            self._submit(query, self._answer(chunk, kind, query, wildcard), "zenoh query")

        return on_query

    async def _answer(self, chunk: str, kind: QueryKind, query: zenoh.Query, wildcard: bool) -> None:
        key = str(query.key_expr)
        attachment = query.attachment
        params = parse_attachment(attachment.to_bytes() if attachment is not None else None)
        if kind == "categories":
            self._check_token(params, write=False)
            if wildcard:
                await self._answer_all_categories(chunk, query)
            else:
                query.reply(
                    key, await self._categories(cell_of_key(key), query.parameters.get("id")), encoding=JSON
                )
            return
        payload = query.payload
        if kind == "background":
            self._check_token(params, write=True)
            image = payload.to_bytes() if payload is not None else b""
            if len(image) > self.settings.max_body_bytes:
                raise PayloadTooLarge(
                    f"payload of {len(image)} bytes is over the limit of {self.settings.max_body_bytes} bytes"
                )
            if not image:
                raise BadInput("the payload must be the empty-table image (PNG or JPEG bytes); it is empty")
            info = await self.hub.set_background(cell_of_key(key), image, client="zenoh")
            query.reply(key, info.model_dump_json(), encoding=JSON)
            return
        obs = decode_observation(
            key,
            payload.to_bytes() if payload is not None else None,
            str(query.encoding) if query.encoding is not None else None,
            params,
            mode=kind,
            max_bytes=self.settings.max_body_bytes,
        )
        self._check_token(params, write=kind == "learn")
        token = _current.set(_Request(params.get("id")))
        try:
            reply = await self.hub.observe(obs, source="zenoh")
        finally:
            _current.reset(token)
        query.reply(key, reply.model_dump_json(), encoding=JSON)

    async def _categories(self, cell: str, category_id: str | None) -> str:
        if category_id is None:
            return (await self.hub.categories(cell)).model_dump_json()
        if not re.fullmatch(CATEGORY_ID_PATTERN, category_id):
            raise BadInput(f"parameter id={category_id!r}: expected a category id (a non-negative integer)")
        return (await self.hub.category(cell, int(category_id))).model_dump_json()

    async def _answer_all_categories(self, chunk: str, query: zenoh.Query) -> None:
        wanted = zenoh.KeyExpr(str(query.key_expr))
        for info in await self.hub.cells():
            key = cell_key(info.name, Topic.CATEGORIES)
            if wanted.intersects(key) and self._owns(chunk, key, "categories"):
                query.reply(key, (await self.hub.categories(info.name)).model_dump_json(), encoding=JSON)

    # --- cell info and forwarded hub calls -------------------------------------------------------------------

    def _submit(self, query: zenoh.Query, coro: Coroutine[Any, Any, None], what: str) -> None:
        """Hand ``coro`` (which answers ``query``) to the loop, from Zenoh's thread; refuse if stopping."""
        loop = self._loop
        if self._closing or loop is None:
            coro.close()
            self._reply_error(query, NotReady("the service is stopping"))
            return
        try:
            asyncio.run_coroutine_threadsafe(self._replying(query, coro, what), loop)
        except RuntimeError:
            coro.close()
            self._reply_error(query, NotReady("the service is stopping"))

    async def _replying(self, query: zenoh.Query, coro: Coroutine[Any, Any, None], what: str) -> None:
        """Run an answer as a task ``close()`` waits for; any failure becomes an error reply, and the query is
        finalised either way."""
        if self._session is None:  # handed over before close but started after it: the session is gone
            coro.close()
            return
        task = asyncio.current_task()
        if task is not None:
            self._tasks.add(task)
        try:
            await coro
        except asyncio.CancelledError:
            self._reply_error(query, NotReady("the service is stopping"))
            raise
        except Exception as exc:
            if not isinstance(exc, ServiceError):
                log.exception("%s on %s failed", what, query.key_expr)
            self._reply_error(query, exc)
        else:
            _drop(query)
        finally:
            if task is not None:
                self._tasks.discard(task)

    def _info_callback(self, chunk: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            self._submit(query, self._answer_info(chunk, query), "zenoh info query")

        return on_query

    async def _answer_info(self, chunk: str, query: zenoh.Query) -> None:
        attachment = query.attachment
        self._check_token(parse_attachment(attachment.to_bytes() if attachment is not None else None), write=False)
        wanted = zenoh.KeyExpr(str(query.key_expr))
        for info in await self.hub.cells():
            key = cell_key(info.name, Topic.INFO)
            if wanted.intersects(key) and self._owns(chunk, key, "info"):
                query.reply(key, info.model_dump_json(), encoding=JSON)

    def _call_callback(self, chunk: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            key = str(query.key_expr)
            if not self._owns(chunk, key, "call"):
                _drop(query)
                return
            payload, attachment = query.payload, query.attachment
            body = payload.to_bytes() if payload is not None else b""
            raw = attachment.to_bytes() if attachment is not None else None
            if len(body) > self.settings.max_body_bytes:
                self._reply_error(query, PayloadTooLarge(f"request body of {len(body)} bytes is over the limit"))
                return
            self._submit(query, self._answer_call(key, query, raw, body), "zenoh call")

        return on_query

    async def _answer_call(self, key: str, query: zenoh.Query, attachment: bytes | None, body: bytes) -> None:
        """Run a forwarded operation on this instance's hub (:mod:`service.bus.calls`)."""
        cell = cell_of_key(key)
        call = HubCall.parse(attachment, body)
        op = OPS[call.op]
        self._check_token({} if call.token is None else {"token": call.token}, write=op.write(call))
        data, encoding = await op.run(self.hub, cell, call)
        served = json.dumps({"served_by": self.settings.instance_name}).encode()
        query.reply(key, data, encoding=encoding, attachment=served)

    @staticmethod
    def _reply_error(query: zenoh.Query, exc: BaseException) -> None:
        try:
            query.reply_err(error_reply(exc).model_dump_json(), encoding=JSON)
        except Exception:
            log.debug("cannot send an error reply", exc_info=True)
        finally:
            _drop(query)

    # --- publications -----------------------------------------------------------------------------------------

    def _on_reply(self, reply: ObserveReply) -> None:
        """Hub listener (loop thread): every reply, from any transport, goes out on ``artgrid/<cell>/result``.

        A put's reply waits in its slot for the puts before it; any other leaves once the request that made it has
        been answered (the loop's next turn, so the REST response or the query's reply is not held up by its
        serialisation), in the order the hub made them."""
        if self._outbox is None:
            return
        request = _current.get()
        if request is None:
            attachment = "source=rest"
        else:
            attachment = "source=zenoh" + (f";id={request.id}" if request.id is not None else "")
        self._send(cell_key(reply.cell, Topic.RESULT), reply, attachment, request)

    def _send(
        self, key: str, payload: bytes | ObserveReply, attachment: str | None, request: _Request | None
    ) -> None:
        slot = request.slot if request is not None else None
        if slot is not None and not slot.done:
            slot.sent.append((key, payload, attachment))
        elif self._loop is not None:
            self._loop.call_soon(self._send_now, key, payload, attachment)

    def _send_now(self, key: str, payload: bytes | ObserveReply, attachment: str | None) -> None:
        if self._outbox is not None:
            data = payload if isinstance(payload, bytes) else payload.model_dump_json().encode()
            self._outbox.send(key, data, attachment)

    def _publish_error(
        self, key: str, exc: BaseException, params: dict[str, str] | None, slot: _Slot | None = None
    ) -> None:
        outbox = self._outbox
        if outbox is None:
            return
        parsed = parse_key(key)
        if not isinstance(parsed, CellKey):
            log.info("zenoh: refused a put on %s: %s", key, exc)
            return
        request_id = params.get("id") if params is not None else None
        attachment = f"id={request_id}" if request_id is not None else None
        self._send(
            cell_key(parsed.cell, Topic.ERROR), error_reply(exc).model_dump_json().encode(), attachment,
            _Request(request_id, slot),
        )
