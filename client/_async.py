"""The asyncio client, :class:`AsyncARTgridClient`: :class:`ARTgridClient` method for method, awaited."""

from __future__ import annotations

import asyncio
import os
from collections.abc import Iterable, Mapping, Sequence
from types import TracebackType
from typing import Any, TypeVar

import httpx

from client._base import DEFAULT_TIMEOUT, BaseClient, Call
from client._inputs import FrameLike, ImageLike, ObjectLike
from schemas import (
    BuildOrder,
    BuildRequest,
    BuildStatus,
    CameraInfo,
    CategoryInfo,
    CategoryTree,
    CellConfig,
    CellInfo,
    Mode,
    ObserveReply,
)

__all__ = ["AsyncARTgridClient"]

T = TypeVar("T")


class AsyncARTgridClient(BaseClient):
    """Asyncio client of the ARTgrid REST API; the same methods as :class:`ARTgridClient`, as coroutines.

    Parameters
    ----------
    url : str, optional
        Base URL of the service; default ``$ARTGRID_URL``, else ``http://127.0.0.1:8000``.
    token : str, optional
        Bearer token; default ``$ARTGRID_API_TOKEN`` (or the first line of ``$ARTGRID_TOKEN_FILE``).
        ``""`` sends no token.
    timeout : float or httpx.Timeout
        Seconds allowed for one exchange (default 30; connecting gets at most 5).
    retries, backoff, max_backoff : int, float, float
        Idempotent calls (recognize, reads, health) are retried up to ``retries`` times on connection errors
        and 503, waiting ``backoff`` seconds doubling up to ``max_backoff``. Learning and every other call
        that changes memory is sent exactly once.
    transport : httpx.AsyncBaseTransport, optional
        Where requests go instead of the network, e.g. ``httpx.ASGITransport(app)`` to run against an in-process app.

    Examples
    --------
    >>> from client import AsyncARTgridClient
    >>> async with AsyncARTgridClient("http://127.0.0.1:8000", token="s3cret") as art:  # doctest: +SKIP
    ...     reply = await art.learn([("beam", 100, 110), ("cube", 90, 90), ("cube", 110, 90)], cell="cell-1")
    ...     print(reply.ga1.category, reply.ga2.category, reply.recognized)
    0 1 False
    """

    def __init__(
        self,
        url: str | None = None,
        *,
        token: str | None = None,
        timeout: float | httpx.Timeout = DEFAULT_TIMEOUT,
        retries: int = 3,
        backoff: float = 0.25,
        max_backoff: float = 4.0,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        super().__init__(url, token=token, timeout=timeout, retries=retries, backoff=backoff, max_backoff=max_backoff)
        self._http = httpx.AsyncClient(
            base_url=self.url, headers=self._default_headers(), timeout=self._timeout, transport=transport
        )

    async def aclose(self) -> None:
        """Close the connection pool (also done by ``async with``)."""
        await self._http.aclose()

    async def __aenter__(self) -> AsyncARTgridClient:
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.aclose()

    async def _send(self, call: Call[T]) -> T:
        retry = 0
        while True:
            request = self._build(self._http, call)
            try:
                response = await self._http.send(request)
            except httpx.RequestError as exc:
                delay = self._retry_delay(call, retry, None) if isinstance(exc, httpx.TransportError) else None
                if delay is None:
                    raise self._transport_error(exc, request, retry + 1) from exc
                await asyncio.sleep(delay)
                retry += 1
                continue
            delay = self._retry_delay(call, retry, response)
            if delay is None:
                return self._result(call, response)
            await asyncio.sleep(delay)
            retry += 1

    # -- observations ------------------------------------------------------------------------------------------

    async def observe(
        self,
        objects: Iterable[ObjectLike] | None = None,
        *,
        image: ImageLike | None = None,
        cell: str = "default",
        mode: Mode = "learn",
        sequence: Sequence[int] | None = None,
    ) -> ObserveReply:
        """Send one scene, an object list or a camera image, to learn from or only to recognize.

        Parameters
        ----------
        objects : iterable, optional
            ``ObjectPose`` models, dicts of their fields, or ``(type, x, y[, rotation[, scale]])`` tuples, in
            workspace units. Give either ``objects`` or ``image``.
        image : bytes or path, optional
            A PNG or JPEG image (its bytes, or the path of a file).
        cell : str
            The workcell; a learn creates it with default settings when it does not exist.
        mode : {'learn', 'recognize'}
            A learn is a learning event and is never retried; a recognize leaves memory unchanged.
        sequence : list of int, optional
            Assembly order as indices into ``objects`` (object lists only).

        Returns
        -------
        schemas.ObserveReply

        Raises
        ------
        InvalidInput
            Bad objects or image (found before sending, or by the service).
        NotFound, Unauthorized, ConnectionFailed, ServerError

        Examples
        --------
        >>> scene = [("cube", 90, 90), ("cube", 110, 90)]
        >>> reply = await art.observe(scene, cell="cell-1", sequence=[1, 0])  # doctest: +SKIP
        >>> reply = await art.observe(image="table.png", cell="cell-1", mode="recognize")  # doctest: +SKIP
        >>> reply.ga2.category, reply.ga2.score  # doctest: +SKIP
        (1, 0.93)
        """
        return await self._send(self._observe_call(objects, image, cell, mode, sequence))

    async def learn(
        self,
        objects: Iterable[ObjectLike] | None = None,
        *,
        image: ImageLike | None = None,
        cell: str = "default",
        sequence: Sequence[int] | None = None,
    ) -> ObserveReply:
        """Learn from one scene: :meth:`observe` with ``mode='learn'`` (sent once, never retried).

        Examples
        --------
        >>> reply = await art.learn([("beam", 100, 110), ("cube", 90, 90)], cell="cell-1")  # doctest: +SKIP
        >>> reply.ga1.created, reply.observation_id  # doctest: +SKIP
        (True, 1)
        """
        return await self._send(self._observe_call(objects, image, cell, "learn", sequence))

    async def recognize(
        self,
        objects: Iterable[ObjectLike] | None = None,
        *,
        image: ImageLike | None = None,
        cell: str = "default",
    ) -> ObserveReply:
        """Classify one scene without changing memory: :meth:`observe` with ``mode='recognize'`` (retried).

        Examples
        --------
        >>> reply = await art.recognize(image="table.png", cell="cell-1")  # doctest: +SKIP
        >>> reply.recognized, [step.type for step in reply.assembly_sequence]  # doctest: +SKIP
        (True, [101, 100, 100])
        """
        return await self._send(self._observe_call(objects, image, cell, "recognize", None))

    async def demonstrate(
        self, frames: Iterable[FrameLike], *, cell: str = "default", mode: Mode = "learn"
    ) -> ObserveReply:
        """Show an assembly frame by frame; the order in which objects appear becomes the stored sequence.

        Parameters
        ----------
        frames : iterable
            Each frame is the whole scene at that moment: an object list, image bytes or an image path (or a
            ``schemas.Frame``). Frames of images only go as multipart, others as JSON.
        cell : str
        mode : {'learn', 'recognize'}

        Examples
        --------
        >>> beam, cube = ("beam", 100, 110), ("cube", 90, 90)
        >>> reply = await art.demonstrate([[beam], [beam, cube]], cell="cell-1")  # doctest: +SKIP
        >>> reply = await art.demonstrate(["step1.png", "step2.png", "step3.png"], cell="cell-1")  # doctest: +SKIP
        >>> [step.mto_index for step in reply.assembly_sequence]  # doctest: +SKIP
        [0, 1, 2]
        """
        return await self._send(self._demonstrate_call(frames, cell, mode))

    # -- cells -------------------------------------------------------------------------------------------------

    async def cells(self) -> list[CellInfo]:
        """List the cells of the service.

        Examples
        --------
        >>> [(c.name, c.ga1_categories, c.ga2_categories) for c in await art.cells()]  # doctest: +SKIP
        [('cell-1', 2, 5)]
        """
        return await self._send(self._cells_call())

    async def cell(self, cell: str) -> CellInfo:
        """One cell's counts and configuration.

        Examples
        --------
        >>> (await art.cell("cell-1")).observations  # doctest: +SKIP
        45
        """
        return await self._send(self._cell_call(cell))

    async def create_cell(self, cell: str, config: CellConfig | Mapping[str, Any] | None = None) -> CellInfo:
        """Create a cell, optionally with its own network parameters; :class:`Conflict` if it exists.

        Examples
        --------
        >>> await art.create_cell("strict", {"ga1": {"vigilance": 0.7}, "ga2": {"vigilance": 0.9}})  # doctest: +SKIP
        CellInfo(name='strict', ga1_categories=0, ga2_categories=0, observations=0, ...)
        """
        return await self._send(self._create_cell_call(cell, config))

    async def delete_cell(self, cell: str) -> None:
        """Delete a cell and its memory (sent once: a retry after a lost reply would report 404).

        Examples
        --------
        >>> await art.delete_cell("scratch")  # doctest: +SKIP
        """
        await self._send(self._delete_cell_call(cell))

    async def reset_cell(self, cell: str) -> CellInfo:
        """Forget everything a cell learned, keeping its configuration.

        Examples
        --------
        >>> (await art.reset_cell("cell-1")).ga1_categories  # doctest: +SKIP
        0
        """
        return await self._send(self._reset_cell_call(cell))

    # -- memory ------------------------------------------------------------------------------------------------

    async def categories(self, cell: str = "default") -> CategoryTree:
        """The cell's memory as a Ga1 -> Ga2 tree.

        Examples
        --------
        >>> tree = await art.categories("cell-1")  # doctest: +SKIP
        >>> [(node.category.id, [c.id for c in node.children]) for node in tree.tree]  # doctest: +SKIP
        [(0, [1, 2]), (3, [4])]
        """
        return await self._send(self._categories_call(cell))

    async def category(self, cell: str, id: int) -> CategoryInfo:
        """One category: level, parent, children, count, MTO and assembly sequence.

        Examples
        --------
        >>> (await art.category("cell-1", 1)).count  # doctest: +SKIP
        7
        """
        return await self._send(self._category_call(cell, id))

    async def prototype_png(self, cell: str, id: int) -> bytes:
        """A category's prototype (its weights) drawn as a PNG image.

        Examples
        --------
        >>> Path("ga2-1.png").write_bytes(await art.prototype_png("cell-1", 1))  # doctest: +SKIP
        """
        return await self._send(self._prototype_call(cell, id))

    async def export_cell(self, cell: str) -> bytes:
        """The cell's whole memory as a snapshot, for :meth:`import_cell` here or on another instance.

        Examples
        --------
        >>> Path("cell-1.snapshot").write_bytes(await art.export_cell("cell-1"))  # doctest: +SKIP
        """
        return await self._send(self._export_call(cell))

    async def calibrate(
        self, image: ImageLike, cell: str = "default", *, markers: str | None = None,
        marker_size: float | None = None, dry_run: bool = False,
    ) -> CameraInfo:  # fmt: skip
        """Calibrate the cell's camera from an image of its four ArUco markers; later images go through it.

        ``markers`` is the layout ``"ID:X,Y ..."`` (marker centres in workspace units; default: 24-unit markers
        0-3 just outside the workspace corners); ``dry_run`` reports the fit without storing it.

        Examples
        --------
        >>> (await art.calibrate("markers.jpg", "cell-1")).markers_found  # doctest: +SKIP
        [0, 1, 2, 3]
        """
        return await self._send(self._calibrate_call(cell, image, markers, marker_size, dry_run))

    async def set_background(self, image: ImageLike, cell: str = "default") -> CameraInfo:
        """Store the cell's empty-table image (refused if it shows objects); detection then tells blocks from it.

        Examples
        --------
        >>> (await art.set_background("empty.png", "cell-1")).background  # doctest: +SKIP
        True
        """
        return await self._send(self._background_call(cell, image))

    async def camera(self, cell: str = "default") -> CameraInfo:
        """The cell's camera setup: calibration, empty-table image, confidence threshold."""
        return await self._send(self._camera_call(cell))

    async def import_cell(self, cell: str, data: bytes | str | os.PathLike[str], *, replace: bool = False) -> CellInfo:
        """Load a snapshot into ``cell`` (bytes or a file path); ``replace=True`` overwrites an existing cell.

        Examples
        --------
        >>> (await art.import_cell("cell-2", "cell-1.snapshot")).ga2_categories  # doctest: +SKIP
        5
        """
        return await self._send(self._import_call(cell, data, replace))

    async def object_types(self) -> dict[str, int]:
        """The service's object types, name -> type id (``GET /page/catalog.json``): what ``type`` may say.

        Examples
        --------
        >>> (await art.object_types())["cube"]  # doctest: +SKIP
        100
        """
        return await self._send(self._object_types_call())

    async def health(self) -> dict[str, Any]:
        """The service's liveness report (``GET /healthz``).

        Examples
        --------
        >>> (await art.health())["status"]  # doctest: +SKIP
        'ok'
        """
        return await self._send(self._health_call())

    async def build(self, cell: str, request: BuildRequest | Mapping[str, Any]) -> BuildOrder:
        """Plan a build order (``POST /cells/{cell}/build``) and, unless ``publish`` is false, send it to the bridge.

        Examples
        --------
        >>> order = await art.build("cell-1", {"category": 1, "parts_image": supply})  # doctest: +SKIP
        """
        return await self._send(self._build_call(cell, request))

    async def build_status(self, cell: str, order_id: str) -> BuildStatus:
        """How far an order got (``GET /cells/{cell}/builds/{order_id}``): state, steps done, error, events."""
        return await self._send(self._build_status_call(cell, order_id))
