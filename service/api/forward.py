"""Any instance serves any cell: a request about a cell another instance owns is carried to the owner's hub.

A cell matching this instance's ``cells`` patterns is served by this instance's hub. For any other cell the
routes are handed a :class:`RemoteHub` instead (``service.api.deps``): the hub's methods, each one hub call
(:mod:`service.bus.calls`) to the owner found in the table of live owners (:mod:`service.bus.ownership`). Every
route about a cell goes this one way, whatever its body (JSON or multipart observations and demonstrations,
snapshots, build requests):

- the owner's result comes back as it is (an ObserveReply's ``served_by`` names the owner);
- the owner's refusal keeps its code and is answered, like a local one, with that code's status from
  :mod:`schemas.errors` (:class:`RemoteError`; every code, no 500s);
- no live owner: ``no_owner``; an owner that went away mid-request: ``owner_unavailable``; a reply that is
  neither the result nor an ErrorReply: ``bad_owner_reply``.

The caller's bearer token travels with the call and the owner checks it, as its own REST API would; this
instance does not check it for a forwarded request. The owner runs the call on its hub, not through its REST
app, so a forwarded request is never forwarded again. Every response carries ``X-ARTgrid-Served-By``: the
instance whose hub answered (:class:`ServedByMiddleware`). Without the Zenoh endpoint nothing is forwarded (a
foreign cell is 404, as before).

``GET /cells`` lists the cells of the whole deployment: this instance's own, plus one ``artgrid/*/info`` get
answered by every other instance for its cells (``CellInfo.owner`` says whose).
"""

from __future__ import annotations

import fnmatch
import json
import logging
from collections.abc import Awaitable, Callable
from typing import Any, Final, Protocol, TypeVar

import pydantic
from starlette.types import ASGIApp, Message, Receive, Scope, Send

import schemas
from schemas import errors
from schemas.errors import ErrorSpec
from schemas.keys import Topic, cell_key
from service.bus.calls import HubCall
from service.bus.remote import NoReply, Remote
from service.settings import Settings

__all__ = ["SERVED_BY", "CellOps", "Forwarder", "RemoteError", "RemoteHub", "ServedByMiddleware"]

log = logging.getLogger(__name__)

SERVED_BY: Final = "x-artgrid-served-by"
M = TypeVar("M", bound=pydantic.BaseModel)
T = TypeVar("T")


class CellOps(Protocol):
    """What the routes ask of the hub of a cell's owner: :class:`~service.core.CellHub` here, or :class:`RemoteHub`.

    ``build_status`` and ``recent`` are plain methods on the local hub and calls on a remote one: await
    :func:`resolved` of their result.
    """

    async def observe(
        self, obs: schemas.Observation, *, source: str = ..., client: str = ...
    ) -> schemas.ObserveReply: ...
    async def demonstrate(
        self, demo: schemas.Demonstration, *, source: str = ..., client: str = ...
    ) -> schemas.ObserveReply: ...
    async def cell(self, name: str) -> schemas.CellInfo: ...
    async def create_cell(
        self, name: str, config: schemas.CellConfig | None = ..., *, client: str = ...
    ) -> schemas.CellInfo: ...
    async def delete_cell(self, name: str) -> None: ...
    async def reset_cell(self, name: str) -> schemas.CellInfo: ...
    async def categories(self, name: str) -> schemas.CategoryTree: ...
    async def category(self, name: str, id: int) -> schemas.CategoryInfo: ...
    async def prototype_png(self, name: str, id: int) -> bytes: ...
    async def export_cell(self, name: str) -> bytes: ...
    async def import_cell(
        self, name: str, data: bytes, *, replace: bool = ..., client: str = ...
    ) -> schemas.CellInfo: ...
    async def plan_build(self, name: str, req: schemas.BuildRequest) -> schemas.BuildOrder: ...
    async def camera(self, name: str) -> schemas.CameraInfo: ...
    async def set_camera_settings(self, name: str, settings: schemas.CameraSettings) -> schemas.CameraInfo: ...
    async def calibrate(
        self, name: str, image: bytes, layout: dict[int, tuple[float, float]] | None = ...,
        size: float | None = ..., *, dry_run: bool = ..., client: str = ...,
    ) -> schemas.CameraInfo: ...
    async def set_background(self, name: str, image: bytes, *, client: str = ...) -> schemas.CameraInfo: ...
    def build_status(
        self, name: str, order_id: str
    ) -> schemas.BuildStatus | Awaitable[schemas.BuildStatus]: ...
    def recent(
        self, name: str, limit: int = ...
    ) -> list[schemas.ObserveReply] | Awaitable[list[schemas.ObserveReply]]: ...


async def resolved(value: T | Awaitable[T]) -> T:
    """``value``, awaited when it is awaitable (see :class:`CellOps`)."""
    if isinstance(value, Awaitable):
        return await value
    return value


class RemoteError(Exception):
    """A request about a foreign cell failed: its code's table entry, the message, and who said so.

    The app answers it as it answers a local ServiceError: the code's status, an ErrorReply, ``served_by`` in
    ``X-ARTgrid-Served-By``.
    """

    def __init__(
        self, spec: ErrorSpec, message: str, served_by: str, detail: list[dict[str, str]] | None = None
    ) -> None:
        super().__init__(message)
        self.spec = spec
        self.message = message
        self.served_by = served_by
        self.detail = detail


class Forwarder:
    """Decides where a cell's requests are served and carries the foreign ones to their owner's hub.

    Parameters
    ----------
    settings
        ``cells`` and ``instance_name`` of this instance.
    bus
        The running Zenoh endpoint (its ``ownership`` and ``remote``), or None: then nothing is forwarded.
    """

    def __init__(self, settings: Settings, bus: Any | None) -> None:
        self.settings = settings
        self.instance = settings.instance_name
        self._bus: Any = bus

    @property
    def active(self) -> bool:
        bus = self._bus
        return bus is not None and bus.running and bus.remote is not None and bus.ownership is not None

    def owns(self, cell: str) -> bool:
        return any(fnmatch.fnmatchcase(cell, p) for p in self.settings.cells)

    def forwards(self, cell: str) -> bool:
        """Whether requests about ``cell`` go to another instance."""
        return self.active and not self.owns(cell)

    def owner_of(self, cell: str) -> str | None:
        owner = self._bus.ownership.owner_of(cell) if self.active else None
        return None if owner is None else str(owner.instance)

    def remote(self, token: str | None, on_served: Callable[[str], None] | None = None) -> RemoteHub:
        """The hub methods for foreign cells, carrying ``token``; ``on_served(owner)`` after each answer."""
        return RemoteHub(self, token, on_served)

    async def call(self, cell: str, call: HubCall) -> tuple[bytes, str]:
        """Run ``call`` on the hub of ``cell``'s owner: (result bytes, instance that answered).

        Raises
        ------
        RemoteError
            No owner, the owner did not answer, or it refused (with its code).
        """
        owner = self.owner_of(cell)
        if owner is None:
            raise RemoteError(
                errors.NO_OWNER,
                f"no live instance owns cell {cell!r}; instance {self.instance!r} owns {list(self.settings.cells)}",
                self.instance,
            )
        remote: Remote = self._bus.remote
        try:
            reply = await remote.call(cell_key(cell, Topic.CALL), call.body or None, attachment=call.attachment())
        except NoReply:
            raise RemoteError(
                errors.OWNER_UNAVAILABLE, f"instance {owner!r}, the owner of cell {cell!r}, did not answer",
                self.instance,
            ) from None
        if not reply.ok:
            raise error_from_reply(reply.payload, owner, self.instance)
        try:
            served = str(json.loads(reply.attachment or b"{}").get("served_by") or owner)
        except (ValueError, AttributeError):
            served = owner
        return reply.payload, served

    async def cells(self, local: list[schemas.CellInfo], token: str | None) -> list[schemas.CellInfo]:
        """This instance's own cells of ``local`` plus every other instance's cells, by name."""
        if not self.active:
            return local
        found = {c.name: c for c in local if self.owns(c.name)}
        attachment = f"token={token}".encode() if token else None
        remote: Remote = self._bus.remote
        for reply in await remote.gather(cell_key("*", Topic.INFO), attachment):
            if not reply.ok:
                continue
            try:
                info = schemas.CellInfo.model_validate_json(reply.payload)
            except pydantic.ValidationError:
                log.warning("an instance sent an unreadable CellInfo; skipped")
                continue
            if info.owner != self.instance:
                found.setdefault(info.name, info)
        return [found[n] for n in sorted(found)]


def error_from_reply(payload: bytes, owner: str, instance: str) -> RemoteError:
    """The RemoteError for an owner's error reply: its code (any code of the table keeps its status)."""
    try:
        err = schemas.ErrorReply.model_validate_json(payload)
    except pydantic.ValidationError:
        return RemoteError(errors.BAD_OWNER_REPLY, f"instance {owner!r} sent an unreadable error", instance)
    spec = errors.ERRORS.get(err.error)
    if spec is None:  # a code of a newer owner: keep it, answer as an unexpected error
        spec = errors.ErrorSpec(err.error, errors.INTERNAL.status, False, errors.INTERNAL.summary)
    return RemoteError(spec, err.message, owner, err.detail)


class RemoteHub:
    """The hub methods for cells owned by other instances: each is one hub call (:mod:`service.bus.calls`)."""

    def __init__(self, forwarder: Forwarder, token: str | None, on_served: Callable[[str], None] | None) -> None:
        self._forwarder = forwarder
        self._token = token
        self._on_served = on_served

    async def _call(self, cell: str, op: str, body: bytes = b"", **args: Any) -> bytes:
        call = HubCall(op, args, body, self._token, self._forwarder.instance)
        data, served = await self._forwarder.call(cell, call)
        if self._on_served is not None:
            self._on_served(served)
        return data

    async def _model(self, model: type[M], cell: str, op: str, body: bytes = b"", **args: Any) -> M:
        data = await self._call(cell, op, body, **args)
        try:
            return model.model_validate_json(data)
        except pydantic.ValidationError:
            raise RemoteError(
                errors.BAD_OWNER_REPLY, f"the owner of cell {cell!r} sent an unreadable {model.__name__}",
                self._forwarder.instance,
            ) from None

    @staticmethod
    def _body(model: pydantic.BaseModel) -> bytes:
        return model.model_dump_json().encode()

    # ``client`` is who sent the request here; the owner counts a forwarded request as this instance's.
    async def observe(
        self, obs: schemas.Observation, *, source: str = "rest", client: str = ""
    ) -> schemas.ObserveReply:
        return await self._model(schemas.ObserveReply, obs.cell, "observe", self._body(obs))

    async def demonstrate(
        self, demo: schemas.Demonstration, *, source: str = "rest", client: str = ""
    ) -> schemas.ObserveReply:
        return await self._model(schemas.ObserveReply, demo.cell, "demonstrate", self._body(demo))

    async def cell(self, name: str) -> schemas.CellInfo:
        return await self._model(schemas.CellInfo, name, "cell")

    async def create_cell(
        self, name: str, config: schemas.CellConfig | None = None, *, client: str = ""
    ) -> schemas.CellInfo:
        body = self._body(config) if config is not None else b""
        return await self._model(schemas.CellInfo, name, "create_cell", body)

    async def delete_cell(self, name: str) -> None:
        await self._call(name, "delete_cell")

    async def reset_cell(self, name: str) -> schemas.CellInfo:
        return await self._model(schemas.CellInfo, name, "reset_cell")

    async def categories(self, name: str) -> schemas.CategoryTree:
        return await self._model(schemas.CategoryTree, name, "categories")

    async def category(self, name: str, id: int) -> schemas.CategoryInfo:
        return await self._model(schemas.CategoryInfo, name, "category", id=id)

    async def prototype_png(self, name: str, id: int) -> bytes:
        return await self._call(name, "prototype_png", id=id)

    async def export_cell(self, name: str) -> bytes:
        return await self._call(name, "export_cell")

    async def import_cell(
        self, name: str, data: bytes, *, replace: bool = False, client: str = ""
    ) -> schemas.CellInfo:
        return await self._model(schemas.CellInfo, name, "import_cell", data, replace=replace)

    async def plan_build(self, name: str, req: schemas.BuildRequest) -> schemas.BuildOrder:
        return await self._model(schemas.BuildOrder, name, "plan_build", self._body(req))

    async def build_status(self, name: str, order_id: str) -> schemas.BuildStatus:
        return await self._model(schemas.BuildStatus, name, "build_status", order_id=order_id)

    async def camera(self, name: str) -> schemas.CameraInfo:
        return await self._model(schemas.CameraInfo, name, "camera")

    async def set_camera_settings(self, name: str, settings: schemas.CameraSettings) -> schemas.CameraInfo:
        return await self._model(schemas.CameraInfo, name, "set_camera_settings", self._body(settings))

    async def calibrate(
        self, name: str, image: bytes, layout: dict[int, tuple[float, float]] | None = None,
        size: float | None = None, *, dry_run: bool = False, client: str = "",
    ) -> schemas.CameraInfo:
        shown = None if layout is None else {str(k): list(v) for k, v in layout.items()}
        return await self._model(
            schemas.CameraInfo, name, "calibrate", image, layout=shown, size=size, dry_run=dry_run
        )

    async def set_background(self, name: str, image: bytes, *, client: str = "") -> schemas.CameraInfo:
        return await self._model(schemas.CameraInfo, name, "set_background", image)

    async def recent(self, name: str, limit: int = 20) -> list[schemas.ObserveReply]:
        data = await self._call(name, "recent", limit=limit)
        try:
            return pydantic.TypeAdapter(list[schemas.ObserveReply]).validate_json(data)
        except pydantic.ValidationError:
            raise RemoteError(
                errors.BAD_OWNER_REPLY, f"the owner of cell {name!r} sent unreadable replies", self._forwarder.instance
            ) from None


class ServedByMiddleware:
    """Marks every response with ``X-ARTgrid-Served-By``: this instance, or the owner a request went to.

    A forwarded route records the owner in the request's state (``served_by``); an error response names its
    own (see ``create_app``).
    """

    def __init__(self, app: ASGIApp, instance: str) -> None:
        self.app = app
        self.instance = instance

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        state = scope.setdefault("state", {})

        async def marked(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                if not any(k.lower() == SERVED_BY.encode() for k, _ in headers):
                    who = str(state.get("served_by") or self.instance)
                    headers.append((SERVED_BY.encode(), who.encode("latin-1", errors="replace")))
                    message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, marked)
