"""The Zenoh client of the ARTgrid service: the same calls as the REST client, over eclipse-zenoh 1.x.

The session runs in client mode and connects to the service (a peer listening on ``tcp/127.0.0.1:7447`` by
default) or to a router. Requests are Zenoh gets on ``artgrid/<cell>/learn``, ``.../recognize`` and
``.../categories``; :meth:`ZenohClient.publish` puts on ``artgrid/<cell>/observe`` without waiting, and
:meth:`ZenohClient.subscribe` follows ``artgrid/<cell>/result`` (every reply of the service, REST ones too).

Errors are those of the REST client (:mod:`client._exceptions`): the ErrorReply a queryable sends with
``reply_err`` becomes the :class:`ServerError` subclass REST gives the same code (``bad_input`` ->
``InvalidInput``, ``cell_not_found`` -> ``NotFound``, ...); no answer within the timeout is ``TimedOut``.

Imports only :mod:`schemas` (and the rest of :mod:`client`): the client reaches the service over the network.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterable, Sequence
from types import TracebackType
from typing import Any, Final, TypeVar

import pydantic
import zenoh

from client._exceptions import (
    ARTgridError,
    ConnectionFailed,
    InvalidInput,
    ProtocolError,
    TimedOut,
    error_for,
)
from client._inputs import ImageLike, ObjectLike, check_cell, observation_parts
from schemas import CategoryInfo, CategoryTree, ErrorReply, Mode, Observation, ObserveReply, errors
from schemas.keys import Topic, cell_key, selector
from schemas.session import zenoh_config

__all__ = ["DEFAULT_ENDPOINT", "Subscription", "ZenohClient"]

log = logging.getLogger(__name__)

DEFAULT_ENDPOINT: Final = "tcp/127.0.0.1:7447"
_JSON: Final = "application/json"
M = TypeVar("M", bound=pydantic.BaseModel)


class Subscription:
    """Handle of :meth:`ZenohClient.subscribe`: ``undeclare()`` (or leave the ``with`` block) to stop."""

    def __init__(self, subscribers: list[Any]) -> None:
        self._subscribers = subscribers

    def undeclare(self) -> None:
        """Stop receiving; safe to call twice and after the client closed."""
        subscribers, self._subscribers = self._subscribers, []
        for sub in subscribers:
            with contextlib.suppress(zenoh.ZError):  # a closed session undeclared it already
                sub.undeclare()

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.undeclare()


def _check_pattern(cell: str) -> str:
    return cell if cell == "*" else check_cell(cell)


def _attachment(**params: str | None) -> str | None:
    parts = []
    for k, v in params.items():
        if v is None:
            continue
        if any(c in v for c in ";=&"):
            raise InvalidInput.before_sending(f"{k}={v!r}: attachment values cannot contain ';', '=' or '&'")
        parts.append(f"{k}={v}")
    return ";".join(parts) or None


class ZenohClient:
    """A Zenoh session to the ARTgrid service (client mode), used as a context manager.

    Parameters
    ----------
    connect
        Endpoint(s) of the service or of a router, e.g. ``tcp/127.0.0.1:7447``.
    timeout
        Seconds a request waits for its reply.
    token
        The service's bearer token, sent as the attachment ``token=...`` (needed to learn when the service has
        one).
    mode
        Zenoh session mode; ``client`` unless you know you want a peer.

    Examples
    --------
    >>> with ZenohClient("tcp/127.0.0.1:7447") as zc:  # doctest: +SKIP
    ...     reply = zc.learn([{"type": "cube", "x": 90, "y": 100, "rotation": 0}], cell="cell-1")
    ...     reply.ga2.category
    0
    """

    def __init__(
        self,
        connect: str | Sequence[str] = DEFAULT_ENDPOINT,
        *,
        timeout: float = 30.0,
        token: str | None = None,
        mode: str = "client",
    ) -> None:
        endpoints = [connect] if isinstance(connect, str) else list(connect)
        config = zenoh_config(mode, endpoints)
        zenoh.init_log_from_env_or("error")
        try:
            self._session: zenoh.Session | None = zenoh.open(config)
        except zenoh.ZError as exc:
            raise ConnectionFailed(f"cannot open a Zenoh session to {endpoints}: {exc}", sent=False) from exc
        self.endpoints = endpoints
        self.timeout = timeout
        self.token = token

    # --- lifecycle --------------------------------------------------------------------------------------------

    @property
    def session(self) -> zenoh.Session:
        """The underlying Zenoh session (for your own puts and gets)."""
        if self._session is None:
            raise ConnectionFailed("the Zenoh client is closed", sent=False)
        return self._session

    def close(self) -> None:
        """Close the session (a process with an open Zenoh session does not exit)."""
        session, self._session = self._session, None
        if session is not None:
            session.close()  # type: ignore[no-untyped-call]

    def __enter__(self) -> ZenohClient:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # --- observations -----------------------------------------------------------------------------------------

    def observe(
        self,
        objects: Iterable[ObjectLike] | None = None,
        *,
        image: ImageLike | None = None,
        cell: str = "default",
        mode: Mode = "learn",
        sequence: Sequence[int] | None = None,
        request_id: str | None = None,
    ) -> ObserveReply:
        """Learn from or recognize one scene and wait for the reply.

        Parameters
        ----------
        objects
            Object poses (``ObjectPose`` or dicts such as ``{"type": "cube", "x": 90, "y": 100}``), or None
            with ``image``.
        image
            PNG or JPEG bytes, or a path to such a file; sent as raw bytes with encoding image/png or image/jpeg.
        cell, mode, sequence
            As in :class:`schemas.Observation`.
        request_id
            Echoed in the attachment (``id=...``) of the matching publication on ``artgrid/<cell>/result``.

        Raises
        ------
        ServerError
            The service refused it; ``error`` and ``message`` are the service's (``InvalidInput``, ``NotFound``,
            ``Unauthorized``, ... as over REST). ``InvalidInput`` with status 0 when checked before sending.
        TimedOut
            No service answered within ``timeout``.
        """
        payload, encoding = self._payload(objects, image, cell, mode, sequence)
        key = cell_key(cell, Topic(mode))
        return self._request(key, ObserveReply, payload, encoding, request_id=request_id)

    def learn(
        self,
        objects: Iterable[ObjectLike] | None = None,
        *,
        image: ImageLike | None = None,
        cell: str = "default",
        sequence: Sequence[int] | None = None,
        request_id: str | None = None,
    ) -> ObserveReply:
        """:meth:`observe` in learn mode."""
        return self.observe(objects, image=image, cell=cell, mode="learn", sequence=sequence, request_id=request_id)

    def recognize(
        self,
        objects: Iterable[ObjectLike] | None = None,
        *,
        image: ImageLike | None = None,
        cell: str = "default",
        request_id: str | None = None,
    ) -> ObserveReply:
        """:meth:`observe` in recognize mode (the memory does not change)."""
        return self.observe(objects, image=image, cell=cell, mode="recognize", request_id=request_id)

    def publish(
        self,
        objects: Iterable[ObjectLike] | None = None,
        *,
        image: ImageLike | None = None,
        cell: str = "default",
        mode: Mode = "learn",
        sequence: Sequence[int] | None = None,
        request_id: str | None = None,
    ) -> None:
        """Put one observation on ``artgrid/<cell>/observe`` without waiting.

        The service handles a cell's puts in arrival order and publishes each reply on ``artgrid/<cell>/result``
        (or an ErrorReply on ``artgrid/<cell>/error``), with ``id=<request_id>`` in the attachment.
        """
        payload, encoding = self._payload(objects, image, cell, mode, sequence)
        attachment = _attachment(mode=mode, id=request_id, token=self.token)
        try:
            self.session.put(
                cell_key(cell, Topic.OBSERVE),
                payload,
                encoding=encoding,
                attachment=attachment,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        except zenoh.ZError as exc:
            raise ConnectionFailed(f"Zenoh put on {cell_key(cell, Topic.OBSERVE)} failed: {exc}") from exc

    # --- memory -----------------------------------------------------------------------------------------------

    def categories(self, cell: str) -> CategoryTree:
        """The cell's categories as a Ga1 -> Ga2 tree."""
        check_cell(cell)
        return self._request(cell_key(cell, Topic.CATEGORIES), CategoryTree)

    def category(self, cell: str, category_id: int) -> CategoryInfo:
        """One category of the cell."""
        check_cell(cell)
        if isinstance(category_id, bool) or not isinstance(category_id, int) or category_id < 0:
            raise InvalidInput.before_sending(f"category id {category_id!r}: expected a non-negative integer")
        return self._request(selector(cell_key(cell, Topic.CATEGORIES), id=category_id), CategoryInfo)

    # --- results ----------------------------------------------------------------------------------------------

    def subscribe(
        self,
        cell: str,
        callback: Callable[[ObserveReply], None],
        *,
        on_error: Callable[[ErrorReply], None] | None = None,
    ) -> Subscription:
        """Call ``callback`` with every reply the service publishes for ``cell`` (``"*"``: every cell).

        Callbacks run on Zenoh's threads: keep them short (hand work to a queue). An exception in a callback is
        logged and the subscription goes on. ``on_error`` receives the ErrorReply of refused puts.
        """
        _check_pattern(cell)
        subs = [self.session.declare_subscriber(cell_key(cell, Topic.RESULT), _reader(ObserveReply, callback))]
        if on_error is not None:
            subs.append(self.session.declare_subscriber(cell_key(cell, Topic.ERROR), _reader(ErrorReply, on_error)))
        return Subscription(subs)

    # --- plumbing ---------------------------------------------------------------------------------------------

    def _payload(
        self,
        objects: Iterable[ObjectLike] | None,
        image: ImageLike | None,
        cell: str,
        mode: Mode,
        sequence: Sequence[int] | None,
    ) -> tuple[bytes, str]:
        parts = observation_parts(objects, image, cell, mode, sequence)
        if isinstance(parts, Observation):
            return parts.model_dump_json(exclude_none=True).encode(), _JSON
        data, kind, _name = parts
        return data, kind

    def _request(
        self,
        selector: str,
        model: type[M],
        payload: bytes | None = None,
        encoding: str | None = None,
        *,
        request_id: str | None = None,
    ) -> M:
        attachment = _attachment(id=request_id, token=self.token)
        try:
            replies = self.session.get(
                selector, payload=payload, encoding=encoding, attachment=attachment, timeout=self.timeout
            )
            for reply in replies:
                if reply.ok is not None:
                    return _parse(model, reply.ok.payload.to_bytes(), selector)
                if reply.err is not None:
                    raise _service_error(reply.err.payload.to_bytes(), selector)
        except zenoh.ZError as exc:
            raise ConnectionFailed(f"Zenoh request on {selector} failed: {exc}") from exc
        raise TimedOut(
            f"no ARTgrid service answered on {selector} within {self.timeout:g} s (is it running and reachable "
            f"at {self.endpoints}, and does it own the cell?)"
        )


def _parse(model: type[M], data: bytes, key: str) -> M:
    try:
        return model.model_validate_json(data)
    except pydantic.ValidationError as exc:
        raise ProtocolError(f"the reply on {key} is not a {model.__name__}: {exc}") from None


def _service_error(data: bytes, key: str) -> ARTgridError:
    try:
        err = ErrorReply.model_validate_json(data)
    except pydantic.ValidationError:
        return ProtocolError(f"unreadable error reply on {key}: {data[:200]!r}")
    return error_for(errors.status_of(err.error), err)


def _reader(model: type[M], callback: Callable[[M], None]) -> Callable[[zenoh.Sample], None]:
    def on_sample(sample: zenoh.Sample) -> None:
        try:
            item = model.model_validate_json(sample.payload.to_bytes())
        except pydantic.ValidationError:
            log.warning("ignored a sample on %s that is not a %s", sample.key_expr, model.__name__)
            return
        try:
            callback(item)
        except Exception:
            log.exception("subscription callback failed on %s", sample.key_expr)

    return on_sample
