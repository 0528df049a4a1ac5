"""Hub calls between instances: how a request about a cell reaches the hub of the instance that owns it.

An instance that gets a REST request about a cell it does not own sends one :class:`HubCall` to the owner's
``artgrid/<cell>/call`` queryable (key from :mod:`schemas.keys`); the owner's Zenoh endpoint runs the named
operation on its own hub (:data:`OPS`) and replies with the result's bytes, or with an ``ErrorReply`` whose
code the caller answers with that code's status (:mod:`schemas.errors`). No REST application is involved on
the owner's side, so a forwarded request is never forwarded again.

The envelope (decided):

- query payload: the operation's body (Observation, Demonstration, BuildRequest or CellConfig JSON; snapshot
  bytes for ``import_cell``), absent when there is none;
- query attachment: JSON ``{"op", "args", "token", "from"}`` with the operation's other arguments (``id``,
  ``replace``, ``limit``, ``order_id``), the caller's bearer token (or null) and the caller's instance name;
- ok reply: payload = the result (JSON, PNG or snapshot bytes; empty for ``delete_cell``), attachment = JSON
  ``{"served_by"}``.

The owner checks the token as its own REST API would: operations that change memory or move a robot need it,
reads need it when reads are protected.
"""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Final

import pydantic

import schemas
from service.core.errors import BadInput
from service.core.hub import CellHub

__all__ = ["OPS", "HubCall", "Op", "Result"]

JSON: Final = "application/json"
#: The result of an operation: its bytes and their content type.
Result = tuple[bytes, str]


@dataclass(frozen=True)
class HubCall:
    """One operation on the hub of a cell's owner."""

    op: str
    args: dict[str, Any] = field(default_factory=dict)
    body: bytes = b""
    token: str | None = None
    sender: str = ""

    def attachment(self) -> bytes:
        return json.dumps({"op": self.op, "args": self.args, "token": self.token, "from": self.sender}).encode()

    @classmethod
    def parse(cls, attachment: bytes | None, body: bytes) -> HubCall:
        """Read a ``call`` query; BadInput when the attachment is not the envelope or names no operation."""
        try:
            meta = json.loads(attachment or b"")
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise BadInput("a call needs the JSON attachment {op, args, token, from}") from None
        if not isinstance(meta, dict):
            raise BadInput("a call's attachment must be a JSON object")
        op, args, token, sender = meta.get("op"), meta.get("args", {}), meta.get("token"), meta.get("from", "")
        if not isinstance(op, str) or op not in OPS:
            raise BadInput(f"unknown operation {op!r}; known: {', '.join(sorted(OPS))}")
        if not isinstance(args, dict) or not (token is None or isinstance(token, str)):
            raise BadInput("a call's args must be a JSON object and its token a string or null")
        return cls(op, args, body, token, str(sender)[:128])

    def arg(self, name: str, kind: type[Any]) -> Any:
        value = self.args.get(name)
        if not isinstance(value, kind) or isinstance(value, bool) is not (kind is bool):
            raise BadInput(f"operation {self.op!r} needs argument {name!r} of type {kind.__name__}")
        return value

    def model(self, model: type[pydantic.BaseModel]) -> Any:
        try:
            return model.model_validate_json(self.body)
        except pydantic.ValidationError as exc:
            raise BadInput(f"operation {self.op!r}: the body is not a valid {model.__name__}: {exc}") from None


@dataclass(frozen=True)
class Op:
    """An operation: ``write(call)`` says whether it needs the token whatever reads need; ``run`` does it."""

    write: Callable[[HubCall], bool]
    run: Callable[[CellHub, str, HubCall], Awaitable[Result]]


def _json(model: pydantic.BaseModel) -> Result:
    return model.model_dump_json().encode(), JSON


def _client(call: HubCall) -> str:
    """Whom the owner's per-client allowances count a forwarded request against: the instance that sent it."""
    return f"instance:{call.sender}"


def _writes(call: HubCall) -> bool:
    return True


def _reads(call: HubCall) -> bool:
    return False


def _mode_learns(call: HubCall) -> bool:
    try:
        return bool(json.loads(call.body or b"{}").get("mode", "learn") == "learn")
    except (ValueError, AttributeError):
        return True  # unreadable: treated as the stricter case; the run refuses it anyway


def _publishes(call: HubCall) -> bool:
    try:
        return bool(json.loads(call.body or b"{}").get("publish", True))
    except (ValueError, AttributeError):
        return True


async def _observe(hub: CellHub, cell: str, call: HubCall) -> Result:
    obs: schemas.Observation = call.model(schemas.Observation)
    if obs.cell != cell:
        raise BadInput(f"the observation names cell {obs.cell!r}, the call is about {cell!r}")
    return _json(await hub.observe(obs, source="rest", client=_client(call)))


async def _demonstrate(hub: CellHub, cell: str, call: HubCall) -> Result:
    demo: schemas.Demonstration = call.model(schemas.Demonstration)
    if demo.cell != cell:
        raise BadInput(f"the demonstration names cell {demo.cell!r}, the call is about {cell!r}")
    return _json(await hub.demonstrate(demo, source="rest", client=_client(call)))


async def _cell(hub: CellHub, cell: str, call: HubCall) -> Result:
    return _json(await hub.cell(cell))


async def _create(hub: CellHub, cell: str, call: HubCall) -> Result:
    config = call.model(schemas.CellConfig) if call.body else schemas.CellConfig()
    return _json(await hub.create_cell(cell, config, client=_client(call)))


async def _delete(hub: CellHub, cell: str, call: HubCall) -> Result:
    await hub.delete_cell(cell)
    return b"", JSON


async def _reset(hub: CellHub, cell: str, call: HubCall) -> Result:
    return _json(await hub.reset_cell(cell))


async def _categories(hub: CellHub, cell: str, call: HubCall) -> Result:
    return _json(await hub.categories(cell))


async def _category(hub: CellHub, cell: str, call: HubCall) -> Result:
    return _json(await hub.category(cell, call.arg("id", int)))


async def _prototype(hub: CellHub, cell: str, call: HubCall) -> Result:
    return await hub.prototype_png(cell, call.arg("id", int)), "image/png"


async def _export(hub: CellHub, cell: str, call: HubCall) -> Result:
    return await hub.export_cell(cell), "application/octet-stream"


async def _import(hub: CellHub, cell: str, call: HubCall) -> Result:
    return _json(await hub.import_cell(cell, call.body, replace=call.arg("replace", bool), client=_client(call)))


async def _recent(hub: CellHub, cell: str, call: HubCall) -> Result:
    replies = hub.recent(cell, limit=call.arg("limit", int))
    return b"[" + b",".join(r.model_dump_json().encode() for r in replies) + b"]", JSON


async def _plan(hub: CellHub, cell: str, call: HubCall) -> Result:
    return _json(await hub.plan_build(cell, call.model(schemas.BuildRequest)))


async def _camera(hub: CellHub, cell: str, call: HubCall) -> Result:
    return _json(await hub.camera(cell))


async def _set_camera(hub: CellHub, cell: str, call: HubCall) -> Result:
    return _json(await hub.set_camera_settings(cell, call.model(schemas.CameraSettings)))


async def _calibrate(hub: CellHub, cell: str, call: HubCall) -> Result:
    raw, size = call.args.get("layout"), call.args.get("size")
    try:
        layout = None if raw is None else {int(k): (float(v[0]), float(v[1])) for k, v in dict(raw).items()}
        size = None if size is None else float(size)
    except (TypeError, ValueError, IndexError, KeyError):
        raise BadInput("operation 'calibrate': layout is {id: [x, y]} and size a number") from None
    info = await hub.calibrate(
        cell, call.body, layout, size, dry_run=call.arg("dry_run", bool), client=_client(call)
    )
    return _json(info)


async def _background(hub: CellHub, cell: str, call: HubCall) -> Result:
    return _json(await hub.set_background(cell, call.body, client=_client(call)))


async def _build_status(hub: CellHub, cell: str, call: HubCall) -> Result:
    return _json(hub.build_status(cell, call.arg("order_id", str)))


#: Every operation a caller may ask of a cell's owner, by name (the names of the hub's methods).
OPS: Final[Mapping[str, Op]] = {
    "observe": Op(_mode_learns, _observe),
    "demonstrate": Op(_mode_learns, _demonstrate),
    "cell": Op(_reads, _cell),
    "create_cell": Op(_writes, _create),
    "delete_cell": Op(_writes, _delete),
    "reset_cell": Op(_writes, _reset),
    "categories": Op(_reads, _categories),
    "category": Op(_reads, _category),
    "prototype_png": Op(_reads, _prototype),
    "export_cell": Op(_reads, _export),
    "import_cell": Op(_writes, _import),
    "recent": Op(_reads, _recent),
    "plan_build": Op(_publishes, _plan),
    "build_status": Op(_reads, _build_status),
    "camera": Op(_reads, _camera),
    "set_camera_settings": Op(_writes, _set_camera),
    "calibrate": Op(_writes, _calibrate),
    "set_background": Op(_writes, _background),
}
