"""Errors of the service core; every transport maps them to ``schemas.ErrorReply(error=code, message=...)``.

Tree::

    ServiceError          500 internal (never raised for bad input)
    ├── BadInput          422 bad_input
    ├── CellNotFound      404 cell_not_found
    ├── CategoryNotFound  404 category_not_found
    ├── CellExists        409 cell_exists
    ├── PayloadTooLarge   413 payload_too_large
    ├── Unauthorized      401 unauthorized
    ├── NotReady          503 not_ready
    └── StoreUnavailable  503 store_unavailable
"""

from __future__ import annotations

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
    """Root of the errors a client may see; ``status`` is the HTTP status, ``code`` the ErrorReply code."""

    status: int = 500
    code: str = "internal"

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:
        return self.message


class BadInput(ServiceError):
    """The request is well-formed enough to read but its content cannot be used."""

    status = 422
    code = "bad_input"


class CellNotFound(ServiceError):
    """No cell of that name on this instance."""

    status = 404
    code = "cell_not_found"


class CategoryNotFound(ServiceError):
    """No category with that id in the cell."""

    status = 404
    code = "category_not_found"


class CellExists(ServiceError):
    """A cell of that name exists already."""

    status = 409
    code = "cell_exists"


class PayloadTooLarge(ServiceError):
    """The request body or the image is over the configured limit."""

    status = 413
    code = "payload_too_large"


class Unauthorized(ServiceError):
    """A bearer token is required and was missing or wrong."""

    status = 401
    code = "unauthorized"


class NotReady(ServiceError):
    """The instance is starting or stopping."""

    status = 503
    code = "not_ready"


class StoreUnavailable(ServiceError):
    """The memory store refused a write (disk full, I/O error, file locked); nothing was changed."""

    status = 503
    code = "store_unavailable"
