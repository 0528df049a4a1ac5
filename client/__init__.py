"""Python client of the ARTgrid service: :class:`ARTgridClient` (blocking) and :class:`AsyncARTgridClient`.

Both speak the REST API with the ``schemas`` models and raise the exceptions below; ``ZenohClient`` speaks
the Zenoh endpoint and is imported only when first used, so ``import client`` never loads zenoh.

Examples
--------
>>> from client import ARTgridClient, NotFound
>>> with ARTgridClient() as art:  # doctest: +SKIP
...     art.learn([("beam", 100, 110), ("cube", 90, 90), ("cube", 110, 90)], cell="cell-1")
...     try:
...         art.categories("no-such-cell")
...     except NotFound as exc:
...         print(exc.error, exc.message)

Exceptions::

    ARTgridError
    ├── ConnectionFailed        (.sent, .attempts)
    │   └── TimedOut
    ├── ProtocolError
    └── ServerError             (.status, .error, .message, .detail, .response)
        ├── InvalidInput        422 (also before sending)
        ├── Unauthorized        401
        ├── NotFound            404
        ├── Conflict            409
        ├── PayloadTooLarge     413
        └── Unavailable         503
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from client._async import AsyncARTgridClient
from client._base import DEFAULT_TIMEOUT, DEFAULT_URL
from client._exceptions import (
    ARTgridError,
    Conflict,
    ConnectionFailed,
    InvalidInput,
    NotFound,
    PayloadTooLarge,
    ProtocolError,
    ServerError,
    TimedOut,
    Unauthorized,
    Unavailable,
)
from client._retry import RetryPolicy
from client._sync import ARTgridClient

if TYPE_CHECKING:
    from client._zenoh_client import ZenohClient

__all__ = [
    "DEFAULT_TIMEOUT",
    "DEFAULT_URL",
    "ARTgridClient",
    "ARTgridError",
    "AsyncARTgridClient",
    "Conflict",
    "ConnectionFailed",
    "InvalidInput",
    "NotFound",
    "PayloadTooLarge",
    "ProtocolError",
    "RetryPolicy",
    "ServerError",
    "TimedOut",
    "Unauthorized",
    "Unavailable",
    "ZenohClient",
]


def __getattr__(name: str) -> Any:
    # Zenoh is a heavy native extension that REST users never need, so it loads on first use only.
    if name == "ZenohClient":
        from client._zenoh_client import ZenohClient

        return ZenohClient
    raise AttributeError(f"module 'client' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | {"ZenohClient"})
