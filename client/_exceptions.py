"""The exceptions of the client: one root, so ``except ARTgridError`` catches everything the client raises.

Tree::

    ARTgridError                  root; never raised itself
    ├── ConnectionFailed          the exchange did not complete (refused, dropped, DNS, TLS)
    │   └── TimedOut              no reply within the timeout
    ├── ProtocolError             a reply came but it is not what the contract promises
    └── ServerError               the service answered with an error (status, error code, message)
        ├── InvalidInput          422 / 400 -- also raised before sending when the client's own validation fails
        ├── Unauthorized          401 / 403 -- bearer token missing or wrong
        ├── NotFound              404 -- unknown cell or category
        ├── Conflict              409 -- the cell exists already
        ├── PayloadTooLarge       413 -- body or image over the server's limit
        └── Unavailable           503 -- the instance is starting or stopping

Every exception carries the :class:`httpx.Request` it came from (``request``, ``None`` when nothing was
built) and server errors the :class:`httpx.Response` (``response``).
"""

from __future__ import annotations

from http import HTTPStatus
from typing import Any

import httpx

from schemas import ErrorReply
from schemas.errors import VALIDATION_ERROR, ErrorSpec

__all__ = [
    "ARTgridError",
    "Conflict",
    "ConnectionFailed",
    "InvalidInput",
    "NotFound",
    "PayloadTooLarge",
    "ProtocolError",
    "ServerError",
    "TimedOut",
    "Unauthorized",
    "Unavailable",
]


class ARTgridError(Exception):
    """Root of every error raised by the ARTgrid client.

    Parameters
    ----------
    message : str
        One line a person can act on; also ``str(exc)``.
    request : httpx.Request, optional
        The request that failed, when one was built.
    """

    def __init__(self, message: str, *, request: httpx.Request | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.request = request

    def __str__(self) -> str:
        return self.message


class ConnectionFailed(ARTgridError):
    """The service could not be reached, or the connection broke before a reply arrived.

    Attributes
    ----------
    sent : bool
        False when the connection could not even be opened, so the service surely did not see the request.
        True when the request may have reached it: a learning call may then have been applied although no
        reply came (such calls are never retried by the client, so they are applied at most once).
    attempts : int
        How many times the request was tried (1 for calls that are never retried).
    """

    def __init__(
        self, message: str, *, request: httpx.Request | None = None, sent: bool = True, attempts: int = 1
    ) -> None:
        super().__init__(message, request=request)
        self.sent = sent
        self.attempts = attempts


class TimedOut(ConnectionFailed):
    """No complete reply within the client's timeout."""


class ProtocolError(ARTgridError):
    """The service replied, but the reply does not match the wire format (wrong server or version?)."""


class ServerError(ARTgridError):
    """The service answered with an error reply (``schemas.ErrorReply``).

    Attributes
    ----------
    status : int
        HTTP status (0 when the error was found by the client before sending).
    error : str
        The service's machine-readable code, e.g. ``cell_not_found``.
    detail : list of dict, optional
        Per-field details of a validation error.
    response : httpx.Response, optional
        The response it came from.
    """

    def __init__(
        self,
        status: int,
        error: str,
        message: str,
        *,
        detail: list[dict[str, Any]] | None = None,
        request: httpx.Request | None = None,
        response: httpx.Response | None = None,
    ) -> None:
        super().__init__(message, request=request)
        self.status = status
        self.error = error
        self.detail = detail
        self.response = response

    def __repr__(self) -> str:
        return f"{type(self).__name__}(status={self.status}, error={self.error!r}, message={self.message!r})"


class InvalidInput(ServerError, ValueError):
    """The input was refused: by the service (422) or by the client's validation before sending (status 0)."""

    @classmethod
    def before_sending(
        cls, message: str, *, detail: list[dict[str, Any]] | None = None, spec: ErrorSpec = VALIDATION_ERROR
    ) -> InvalidInput:
        """The error for input the client's own checks refused (status 0; code ``validation_error`` unless ``spec``)."""
        return cls(0, spec.code, message, detail=detail)


class Unauthorized(ServerError):
    """A bearer token is required for this call and was missing or wrong (401)."""


class NotFound(ServerError):
    """No such cell or category (404)."""


class Conflict(ServerError):
    """The call conflicts with the current state, e.g. the cell exists already (409)."""


class PayloadTooLarge(ServerError):
    """The request body or image is over the service's limit (413)."""


class Unavailable(ServerError):
    """The instance cannot serve now, e.g. starting or stopping (503); reads are retried on it."""


#: HTTP status -> the exception raised for it; other statuses raise plain ServerError. A Zenoh error reply has
#: no status: its code's status in :mod:`schemas.errors` stands in, so both clients raise the same exception.
STATUS_ERRORS: dict[int, type[ServerError]] = {
    HTTPStatus.BAD_REQUEST: InvalidInput,
    HTTPStatus.UNAUTHORIZED: Unauthorized,
    HTTPStatus.FORBIDDEN: Unauthorized,
    HTTPStatus.NOT_FOUND: NotFound,
    HTTPStatus.CONFLICT: Conflict,
    HTTPStatus.REQUEST_ENTITY_TOO_LARGE: PayloadTooLarge,
    HTTPStatus.UNPROCESSABLE_ENTITY: InvalidInput,
    HTTPStatus.SERVICE_UNAVAILABLE: Unavailable,
}


def error_for(status: int, reply: ErrorReply, **context: Any) -> ServerError:
    """The exception for ``reply`` answered with ``status`` (``context``: ``request``, ``response``)."""
    cls = STATUS_ERRORS.get(status, ServerError)
    return cls(status, reply.error, reply.message, detail=reply.detail, **context)
