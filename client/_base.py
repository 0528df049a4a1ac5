"""The part of both clients that does no I/O: settings, building requests, reading replies, mapping errors.

:class:`ARTgridClient` and :class:`AsyncARTgridClient` subclass :class:`BaseClient`; each public method
builds a :class:`Call` here and hands it to the subclass's ``_send``, which is the only code that touches
the network (and the only code that sleeps between retries).
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar
from urllib.parse import urlsplit

import httpx
from pydantic import BaseModel, TypeAdapter, ValidationError

from client._exceptions import (
    STATUS_ERRORS,
    ConnectionFailed,
    InvalidInput,
    ProtocolError,
    ServerError,
    TimedOut,
    error_for,
)
from client._inputs import (
    MODES,
    FrameLike,
    ImageLike,
    ObjectLike,
    check_cell,
    coerce_config,
    coerce_frame,
    first_error,
    frame_with_image,
    image_bytes,
    observation_parts,
    plain,
)
from client._retry import RetryPolicy
from schemas import (
    MAX_FRAMES,
    BuildOrder,
    BuildRequest,
    BuildStatus,
    CameraInfo,
    CategoryInfo,
    CategoryTree,
    CellConfig,
    CellInfo,
    Demonstration,
    ErrorReply,
    Frame,
    Mode,
    Observation,
    ObserveReply,
    errors,
    files,
)
from schemas.build import ORDER_ID_PATTERN

__all__ = ["DEFAULT_TIMEOUT", "DEFAULT_URL", "BaseClient", "Call", "resolve_token", "resolve_url"]

T = TypeVar("T")
M = TypeVar("M", bound=BaseModel)

#: Where the client looks when neither ``url`` nor ``ARTGRID_URL`` says otherwise (``artgrid serve``'s default).
DEFAULT_URL = "http://127.0.0.1:8000"
#: Seconds allowed for a whole exchange; opening the connection gets at most 5 of them.
DEFAULT_TIMEOUT = 30.0

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_CELL_LIST = TypeAdapter(list[CellInfo])


def resolve_url(url: str | None = None) -> str:
    """The service URL: ``url``, else ``$ARTGRID_URL``, else :data:`DEFAULT_URL`; trailing ``/`` removed."""
    chosen = url or os.environ.get("ARTGRID_URL") or DEFAULT_URL
    parts = urlsplit(chosen)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise InvalidInput.before_sending(
            f"invalid service URL {chosen!r}: expected http(s)://host:port", spec=errors.INVALID_URL
        )
    return chosen.rstrip("/")


def resolve_token(token: str | None = None) -> str | None:
    """The bearer token: ``token`` (``""`` means none), else ``$ARTGRID_API_TOKEN``, else the first line of
    the file named by ``$ARTGRID_TOKEN_FILE`` (the service reads the same two variables), else None."""
    if token is not None:
        return token or None
    env = os.environ.get("ARTGRID_API_TOKEN")
    if env:
        return env
    path = os.environ.get("ARTGRID_TOKEN_FILE")
    if path:
        return read_token_file(path)
    return None


def read_token_file(path: str | os.PathLike[str]) -> str:
    """First line of a token file, stripped (:func:`schemas.files.read_token_file`, as the service reads it);
    :class:`InvalidInput` if unreadable or empty."""
    try:
        return files.read_token_file(path)
    except ValueError as exc:
        raise InvalidInput.before_sending(str(exc), spec=errors.INVALID_TOKEN_FILE) from None


@dataclass(frozen=True)
class Call(Generic[T]):
    """One API call, ready to send: the request's parts, whether it may be retried, and how to read the reply."""

    method: str
    path: str
    parse: Callable[[httpx.Response], T]
    idempotent: bool
    json: Any = None
    content: bytes | None = None
    data: Mapping[str, str] | None = None
    files: list[tuple[str, tuple[str, bytes, str]]] | None = None
    params: Mapping[str, str] | None = None
    headers: Mapping[str, str] = field(default_factory=dict)


def _model(model: type[M]) -> Callable[[httpx.Response], M]:
    def parse(response: httpx.Response) -> M:
        try:
            return model.model_validate_json(response.content)
        except ValidationError as exc:
            raise ProtocolError(
                f"the reply to {response.request.method} {response.request.url.path} is not a valid "
                f"{model.__name__}: {exc.errors()[0]['msg']}",
                request=response.request,
            ) from None

    return parse


def _cell_list(response: httpx.Response) -> list[CellInfo]:
    try:
        return _CELL_LIST.validate_json(response.content)
    except ValidationError as exc:
        raise ProtocolError(
            f"the reply to GET /cells is not a list of cells: {exc.errors()[0]['msg']}", request=response.request
        ) from None


def _raw(response: httpx.Response) -> bytes:
    return response.content


def _png(response: httpx.Response) -> bytes:
    if not response.content.startswith(_PNG_MAGIC):
        raise ProtocolError(f"{response.request.url.path} did not return a PNG image", request=response.request)
    return response.content


def _nothing(response: httpx.Response) -> None:
    return None


def _json_object(response: httpx.Response) -> dict[str, Any]:
    try:
        value = response.json()
    except ValueError:
        return {"status": response.text.strip()}
    return value if isinstance(value, dict) else {"status": value}


def _object_types(response: httpx.Response) -> dict[str, int]:
    types = _json_object(response).get("types")
    if not isinstance(types, list):
        raise ProtocolError("the catalog reply has no list of types")
    try:
        return {str(t["name"]): int(t["id"]) for t in types}
    except (KeyError, TypeError, ValueError):
        raise ProtocolError("the catalog reply has a type without a name or id") from None


def _retry_after(response: httpx.Response) -> float | None:
    value = response.headers.get("retry-after")
    try:
        return max(0.0, float(value)) if value is not None else None
    except ValueError:
        return None  # an HTTP date; too rare from this service to be worth parsing


def _error_reply(response: httpx.Response) -> ErrorReply | None:
    try:
        return ErrorReply.model_validate_json(response.content)
    except ValidationError:
        return None


def server_error(response: httpx.Response) -> ServerError:
    """The exception for an error response, carrying the service's own code and message."""
    status = response.status_code
    reply = _error_reply(response)
    if reply is not None:
        return error_for(status, reply, request=response.request, response=response)
    cls = STATUS_ERRORS.get(status, ServerError)
    # Not our ErrorReply (a proxy in between, or the framework's own {"detail": ...}): keep what there is.
    message = f"HTTP {status} {response.reason_phrase}".strip()
    try:
        body = response.json()
        if isinstance(body, dict) and isinstance(body.get("detail"), str):
            message = body["detail"]
    except ValueError:
        text = response.text.strip().splitlines()
        if text:
            message = f"{message}: {text[0][:200]}"
    return cls(status, f"http_{status}", message, request=response.request, response=response)


class BaseClient:
    """Settings and request building shared by the sync and async clients; does no I/O itself.

    Parameters
    ----------
    url : str, optional
        Base URL of the service; default ``$ARTGRID_URL`` or ``http://127.0.0.1:8000``.
    token : str, optional
        Bearer token sent with every request; default ``$ARTGRID_API_TOKEN`` (or the file named by
        ``$ARTGRID_TOKEN_FILE``). ``""`` sends none even when the environment has one.
    timeout : float or httpx.Timeout
        Seconds allowed for one exchange (connecting gets at most 5 of them).
    retries, backoff, max_backoff
        Retry policy of the idempotent calls (recognize, reads, health), see :class:`RetryPolicy`.
        Calls that change memory are sent exactly once.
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
    ) -> None:
        self.url = resolve_url(url)
        self._token = resolve_token(token)
        if isinstance(timeout, httpx.Timeout):
            self._timeout = timeout
        else:
            self._timeout = httpx.Timeout(timeout, connect=min(timeout, 5.0))
        self.retry = RetryPolicy(retries=retries, backoff=backoff, max_backoff=max_backoff)

    def __repr__(self) -> str:
        auth = "token" if self._token else "no token"
        return f"{type(self).__name__}({self.url!r}, {auth})"

    def _default_headers(self) -> dict[str, str]:
        headers = {"User-Agent": "artgrid-client/0.1", "Accept": "application/json"}
        if self._token:
            headers["Authorization"] = f"Bearer {self._token}"
        return headers

    @staticmethod
    def _build(http: httpx.Client | httpx.AsyncClient, call: Call[Any]) -> httpx.Request:
        return http.build_request(
            call.method,
            call.path,
            json=call.json,
            content=call.content,
            data=dict(call.data) if call.data is not None else None,
            files=call.files,
            params=dict(call.params) if call.params is not None else None,
            headers=dict(call.headers),
        )

    def _retry_delay(self, call: Call[Any], retry: int, response: httpx.Response | None) -> float | None:
        """Seconds to wait before trying ``call`` again, or None when it must not be retried."""
        if not call.idempotent or retry >= self.retry.retries:
            return None
        if response is None:
            return self.retry.delay(retry)
        reply = _error_reply(response)
        if errors.retryable(reply.error if reply is not None else None, response.status_code):
            return self.retry.delay(retry, _retry_after(response))
        return None

    @staticmethod
    def _transport_error(exc: httpx.RequestError, request: httpx.Request, attempts: int) -> ConnectionFailed:
        where = f"{request.method} {request.url}"
        sent = not isinstance(exc, httpx.ConnectError | httpx.ConnectTimeout | httpx.PoolTimeout)
        tries = f" after {attempts} attempts" if attempts > 1 else ""
        reason = str(exc) or type(exc).__name__
        if isinstance(exc, httpx.TimeoutException):
            return TimedOut(f"no reply from {where}{tries}: timed out", request=request, sent=sent, attempts=attempts)
        if isinstance(exc, httpx.ConnectError):
            message = f"cannot connect to the ARTgrid service at {request.url.scheme}://{request.url.netloc.decode()}"
            return ConnectionFailed(f"{message}{tries}: {reason}", request=request, sent=False, attempts=attempts)
        return ConnectionFailed(f"{where} failed{tries}: {reason}", request=request, sent=sent, attempts=attempts)

    @staticmethod
    def _result(call: Call[T], response: httpx.Response) -> T:
        if response.is_success:
            return call.parse(response)
        raise server_error(response)

    # -- request builders, one per public method ---------------------------------------------------------------

    def _observe_call(
        self,
        objects: Iterable[ObjectLike] | None,
        image: ImageLike | None,
        cell: str,
        mode: Mode,
        sequence: Sequence[int] | None,
    ) -> Call[ObserveReply]:
        parts = observation_parts(objects, image, cell, mode, sequence)
        idempotent = mode == "recognize"
        if isinstance(parts, Observation):
            return Call(
                "POST",
                "/observe",
                _model(ObserveReply),
                idempotent,
                json=parts.model_dump(mode="json", exclude_none=True),
            )
        data, kind, name = parts
        return Call(
            "POST",
            "/observe",
            _model(ObserveReply),
            idempotent,
            data={"cell": cell, "mode": mode},
            files=[("image", (name, data, kind))],
        )

    def _demonstrate_call(self, frames: Iterable[FrameLike], cell: str, mode: Mode) -> Call[ObserveReply]:
        check_cell(cell)
        if mode not in MODES:
            raise InvalidInput.before_sending(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        if isinstance(frames, str | bytes | bytearray | memoryview | os.PathLike):
            raise InvalidInput.before_sending("frames is a list of frames (object lists or images)")
        coerced = [coerce_frame(f, i) for i, f in enumerate(frames)]
        if not 1 <= len(coerced) <= MAX_FRAMES:
            raise InvalidInput.before_sending(f"a demonstration has 1 to {MAX_FRAMES} frames, got {len(coerced)}"
            )
        idempotent = mode == "recognize"
        if all(isinstance(f, tuple) for f in coerced):
            # Only images: multipart, which spares the base64 overhead of JSON.
            files = [("frames", (f[2], f[0], f[1])) for f in coerced if isinstance(f, tuple)]
            form = {"cell": cell, "mode": mode}
            return Call("POST", "/demonstrations", _model(ObserveReply), idempotent, data=form, files=files)
        as_frames = [f if isinstance(f, Frame) else frame_with_image(f[0], f[1]) for f in coerced]
        try:
            demo = Demonstration(cell=cell, mode=mode, frames=as_frames)
        except ValidationError as exc:
            raise InvalidInput.before_sending(first_error(exc)) from None
        return Call(
            "POST",
            "/demonstrations",
            _model(ObserveReply),
            idempotent,
            json=demo.model_dump(mode="json", exclude_none=True),
        )

    @staticmethod
    def _cells_call() -> Call[list[CellInfo]]:
        return Call("GET", "/cells", _cell_list, True)

    @staticmethod
    def _cell_call(cell: str) -> Call[CellInfo]:
        return Call("GET", f"/cells/{check_cell(cell)}", _model(CellInfo), True)

    @staticmethod
    def _create_cell_call(cell: str, config: CellConfig | Mapping[str, Any] | None) -> Call[CellInfo]:
        body = coerce_config(config).model_dump(mode="json", exclude_none=True)
        return Call("POST", f"/cells/{check_cell(cell)}", _model(CellInfo), False, json=body)

    @staticmethod
    def _delete_cell_call(cell: str) -> Call[None]:
        return Call("DELETE", f"/cells/{check_cell(cell)}", _nothing, False)

    @staticmethod
    def _reset_cell_call(cell: str) -> Call[CellInfo]:
        return Call("POST", f"/cells/{check_cell(cell)}/reset", _model(CellInfo), False)

    @staticmethod
    def _categories_call(cell: str) -> Call[CategoryTree]:
        return Call("GET", f"/cells/{check_cell(cell)}/categories", _model(CategoryTree), True)

    @staticmethod
    def _category_call(cell: str, category: int) -> Call[CategoryInfo]:
        cid = _category_id(category)
        return Call("GET", f"/cells/{check_cell(cell)}/categories/{cid}", _model(CategoryInfo), True)

    @staticmethod
    def _prototype_call(cell: str, category: int) -> Call[bytes]:
        cid = _category_id(category)
        path = f"/cells/{check_cell(cell)}/categories/{cid}/prototype.png"
        return Call("GET", path, _png, True, headers={"Accept": "image/png"})

    @staticmethod
    def _export_call(cell: str) -> Call[bytes]:
        return Call("GET", f"/cells/{check_cell(cell)}/export", _raw, True, headers={"Accept": "*/*"})

    @staticmethod
    def _calibrate_call(
        cell: str, image: ImageLike, markers: str | None, marker_size: float | None,
        dry_run: bool,
    ) -> Call[CameraInfo]:  # fmt: skip
        body, kind, _ = image_bytes(image)
        params = {"dry_run": "true" if dry_run else "false"}
        if markers is not None:
            params["markers"] = markers
        if marker_size is not None:
            params["marker_size"] = repr(float(marker_size))
        return Call(
            "POST", f"/cells/{check_cell(cell)}/calibration", _model(CameraInfo), False, content=body,
            params=params, headers={"Content-Type": kind},
        )  # fmt: skip

    @staticmethod
    def _background_call(cell: str, image: ImageLike) -> Call[CameraInfo]:
        body, kind, _ = image_bytes(image)
        return Call(
            "POST", f"/cells/{check_cell(cell)}/background", _model(CameraInfo), False, content=body,
            headers={"Content-Type": kind},
        )  # fmt: skip

    @staticmethod
    def _camera_call(cell: str) -> Call[CameraInfo]:
        return Call("GET", f"/cells/{check_cell(cell)}/camera", _model(CameraInfo), True)

    @staticmethod
    def _import_call(cell: str, data: bytes | str | os.PathLike[str], replace: bool) -> Call[CellInfo]:
        if isinstance(data, bytes | bytearray | memoryview):
            body = bytes(data)
        elif isinstance(data, str | os.PathLike):
            try:
                body = Path(data).read_bytes()
            except OSError as exc:
                raise InvalidInput.before_sending(f"cannot read snapshot {data}: {exc.strerror}") from None
        else:
            raise InvalidInput.before_sending("a snapshot is bytes or a file path")
        return Call(
            "POST",
            f"/cells/{check_cell(cell)}/import",
            _model(CellInfo),
            False,
            content=body,
            params={"replace": "true" if replace else "false"},
            headers={"Content-Type": "application/octet-stream"},
        )

    @staticmethod
    def _build_call(cell: str, request: BuildRequest | Mapping[str, Any]) -> Call[BuildOrder]:
        try:
            req = request if isinstance(request, BuildRequest) else BuildRequest.model_validate(plain(request))
        except ValidationError as exc:
            raise InvalidInput.before_sending(f"build request: {exc.errors()[0]['msg']}") from None
        body = req.model_dump(mode="json", exclude_none=True)
        # Planning only leaves everything unchanged and may be retried; sending an order moves a robot: once.
        return Call("POST", f"/cells/{check_cell(cell)}/build", _model(BuildOrder), not req.publish, json=body)

    @staticmethod
    def _build_status_call(cell: str, order_id: str) -> Call[BuildStatus]:
        if not re.match(ORDER_ID_PATTERN, order_id):
            raise InvalidInput.before_sending(f"bad build order id {order_id!r}")
        return Call("GET", f"/cells/{check_cell(cell)}/builds/{order_id}", _model(BuildStatus), True)

    @staticmethod
    def _health_call() -> Call[dict[str, Any]]:
        return Call("GET", "/healthz", _json_object, True)

    @staticmethod
    def _object_types_call() -> Call[dict[str, int]]:
        return Call("GET", "/page/catalog.json", _object_types, True)


def _category_id(category: int) -> int:
    if isinstance(category, bool) or not isinstance(category, int) or category < 0:
        raise InvalidInput.before_sending(f"a category id is an integer >= 0, got {category!r}")
    return category


