"""Request body limit as a pure ASGI middleware (``payload_too_large``).

A declared ``Content-Length`` over the limit is refused before any byte is read. A body without one (chunked)
is counted as it streams; once it passes the limit, reading stops and whatever the application was about to
answer is replaced by the 413, so no handler ever sees a truncated body as if it were whole.
"""

from __future__ import annotations

import contextlib
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from schemas.errors import PAYLOAD_TOO_LARGE

__all__ = ["BodyLimitMiddleware"]


class _TooLarge(Exception):
    pass


def _reply(limit: int) -> tuple[Message, Message]:
    body = PAYLOAD_TOO_LARGE.body(f"request body is larger than the limit of {limit} bytes")
    start: Message = {
        "type": "http.response.start",
        "status": PAYLOAD_TOO_LARGE.status,
        "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close")],
    }
    return start, {"type": "http.response.body", "body": body}


class BodyLimitMiddleware:
    """Refuse request bodies larger than ``max_bytes``."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", []):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = -1
                if declared > self.max_bytes:
                    start, body = _reply(self.max_bytes)
                    await send(start)
                    await send(body)
                    return
        state: dict[str, Any] = {"seen": 0, "over": False, "started": False}

        async def limited_receive() -> Message:
            message = await receive()
            if message["type"] == "http.request":
                state["seen"] += len(message.get("body", b""))
                if state["seen"] > self.max_bytes:
                    state["over"] = True
                    raise _TooLarge
            return message

        async def guarded_send(message: Message) -> None:
            if state["over"]:
                if message["type"] == "http.response.start" and not state["started"]:
                    state["started"] = True
                    start, body = _reply(self.max_bytes)
                    await send(start)
                    await send(body)
                return
            if message["type"] == "http.response.start":
                state["started"] = True
            await send(message)

        with contextlib.suppress(_TooLarge):
            await self.app(scope, limited_receive, guarded_send)
        if state["over"] and not state["started"]:
            start, body = _reply(self.max_bytes)
            await send(start)
            await send(body)
