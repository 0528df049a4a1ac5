"""The service core: transport-free operations on the cells of one instance (REST, Zenoh and the page call it)."""

from service.core.errors import (
    BadInput,
    CategoryNotFound,
    CellExists,
    CellNotFound,
    NotReady,
    PayloadTooLarge,
    ServiceError,
    StoreUnavailable,
    Unauthorized,
)
from service.core.hub import CellHub, Listener

__all__ = [
    "BadInput",
    "CategoryNotFound",
    "CellExists",
    "CellHub",
    "CellNotFound",
    "Listener",
    "NotReady",
    "PayloadTooLarge",
    "ServiceError",
    "StoreUnavailable",
    "Unauthorized",
]
