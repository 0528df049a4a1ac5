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
    ├── StoreUnavailable  store_unavailable
    ├── UnknownCategory   unknown_category   (build orders)
    ├── NoSequence        no_sequence
    ├── PartsMissing      parts_missing
    ├── OutOfWorkspace    out_of_workspace
    ├── BuildNotFound     build_not_found
    ├── NoBridge          no_bridge
    ├── NoBridgeLink      no_bridge_link
    └── AmbiguousScene    ambiguous_scene    (doubtful objects in an image to learn; ``detail`` names them)
"""

from __future__ import annotations

from typing import Any, ClassVar

from schemas import errors
from schemas.errors import ErrorSpec

__all__ = [
    "AmbiguousScene",
    "BadInput",
    "BuildNotFound",
    "CategoryNotFound",
    "CellExists",
    "CellLimit",
    "CellNotFound",
    "CellQuarantined",
    "ImagesBusy",
    "NoBridge",
    "NoBridgeLink",
    "NoSequence",
    "NotReady",
    "OutOfWorkspace",
    "PartsMissing",
    "PayloadTooLarge",
    "RateLimited",
    "ServiceError",
    "StoreUnavailable",
    "Unauthorized",
    "UnknownCategory",
]


class ServiceError(Exception):
    """Root of the errors a client may see; ``spec`` is its entry of the code table (code, status, retryable)."""

    spec: ClassVar[ErrorSpec] = errors.INTERNAL
    #: The ErrorReply code and the HTTP status, both from ``spec``.
    code: ClassVar[str] = errors.INTERNAL.code
    status: ClassVar[int] = errors.INTERNAL.status
    #: Per-item detail of the ErrorReply (None for most errors).
    detail: list[dict[str, str]] | None = None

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


class CellLimit(ServiceError):
    """The instance holds ``max_cells`` cells already; a new one is refused."""

    spec = errors.CELL_LIMIT


class CellQuarantined(ServiceError):
    """The cell's stored memory could not be loaded at start; the message names the row or setting."""

    spec = errors.CELL_QUARANTINED


class ImagesBusy(ServiceError):
    """Every decoding slot is taken and the queue for them is full."""

    spec = errors.IMAGES_BUSY


class RateLimited(ServiceError):
    """This client created too many cells in a short time."""

    spec = errors.RATE_LIMITED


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


class UnknownCategory(ServiceError):
    """The structure to build is no Ga2 category of the cell (or the scene was not recognized as one)."""

    spec = errors.UNKNOWN_CATEGORY


class NoSequence(ServiceError):
    """The Ga2 category was learned without an assembly sequence: there is no order to build it in."""

    spec = errors.NO_SEQUENCE


class PartsMissing(ServiceError):
    """The loose parts do not cover the structure; the message names each short type."""

    spec = errors.PARTS_MISSING


class OutOfWorkspace(ServiceError):
    """At the origin asked for, part of the structure would stand outside the workspace."""

    spec = errors.OUT_OF_WORKSPACE


class BuildNotFound(ServiceError):
    """No order of that id was planned for the cell on this instance (or it was forgotten)."""

    spec = errors.BUILD_NOT_FOUND


class NoBridge(ServiceError):
    """No robot bridge holds a liveliness token for the cell, so an order would be lost; nothing was sent."""

    spec = errors.NO_BRIDGE


class NoBridgeLink(ServiceError):
    """The Zenoh endpoint is off, so a build order cannot be published for the bridge."""

    spec = errors.NO_BRIDGE_LINK


class AmbiguousScene(ServiceError):
    """An image to learn holds objects below the cell's confidence threshold; nothing was learned."""

    spec = errors.AMBIGUOUS_SCENE

    def __init__(self, message: str, detail: list[dict[str, str]]) -> None:
        super().__init__(message)
        self.detail = detail
