"""Errors of the service core; every transport maps them to ``schemas.ErrorReply(error=code, message=...)``.

Each class names its entry of the code table (:mod:`schemas.errors`), which gives its ``code`` and HTTP
``status``; no status is written here.

Tree::

    ServiceError          internal (never raised for bad input)
    ├── BadInput          bad_input
    ├── CellNotFound      cell_not_found
    ├── CategoryNotFound  category_not_found
    ├── CellExists        cell_exists
    ├── PayloadTooLarge   payload_too_large
    ├── Unauthorized      unauthorized
    ├── NotReady          not_ready
    └── StoreUnavailable  store_unavailable
"""

from __future__ import annotations

from typing import Any, ClassVar

from schemas import errors
from schemas.errors import ErrorSpec

__all__ = [
    "BadInput",
    "CategoryNotFound",
    "CellExists",
    "CellNotFound",
    "NotReady",
    "PayloadTooLarge",
    "ServiceError",
    "StoreUnavailable",
    "Unauthorized",
]


class ServiceError(Exception):
    """Root of the errors a client may see; ``spec`` is its entry of the code table (code, status, retryable)."""

    spec: ClassVar[ErrorSpec] = errors.INTERNAL
    #: The ErrorReply code and the HTTP status, both from ``spec``.
    code: ClassVar[str] = errors.INTERNAL.code
    status: ClassVar[int] = errors.INTERNAL.status

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.code = cls.spec.code
        cls.status = cls.spec.status

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:
        return self.message


class BadInput(ServiceError):
    """The request is well-formed enough to read but its content cannot be used."""

    spec = errors.BAD_INPUT


class CellNotFound(ServiceError):
    """No cell of that name on this instance."""

    spec = errors.CELL_NOT_FOUND


class CategoryNotFound(ServiceError):
    """No category with that id in the cell."""

    spec = errors.CATEGORY_NOT_FOUND


class CellExists(ServiceError):
    """A cell of that name exists already."""

    spec = errors.CELL_EXISTS


class PayloadTooLarge(ServiceError):
    """The request body or the image is over the configured limit."""

    spec = errors.PAYLOAD_TOO_LARGE


class Unauthorized(ServiceError):
    """A bearer token is required and was missing or wrong."""

    spec = errors.UNAUTHORIZED


class NotReady(ServiceError):
    """The instance is starting or stopping."""

    spec = errors.NOT_READY


class StoreUnavailable(ServiceError):
    """The memory store refused a write (disk full, I/O error, file locked); nothing was changed."""

    spec = errors.STORE_UNAVAILABLE
