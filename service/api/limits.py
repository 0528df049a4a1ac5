"""Request body limits as a pure ASGI middleware: size (``payload_too_large``) and time (``request_timeout``).

A declared ``Content-Length`` over the size limit is refused before any byte is read. A body without one
(chunked) is counted as it streams; once it passes the limit, reading stops and whatever the application was
about to answer is replaced by the 413, so no handler ever sees a truncated body as if it were whole.

The time the application spends waiting for the client's body, summed over its chunks, may not exceed
``body_timeout`` seconds: a client trickling a body byte by byte is answered 408 the same way (and the connection
closed). Waiting that starts after the body is complete (a streaming response listening for the client's
disconnect) is not limited.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from schemas.errors import PAYLOAD_TOO_LARGE, REQUEST_TIMEOUT, ErrorSpec

__all__ = ["BodyLimitMiddleware"]


class _Refused(Exception):
    pass


def _reply(spec: ErrorSpec, message: str) -> tuple[Message, Message]:
    body = spec.body(message)
    start: Message = {
        "type": "http.response.start",
        "status": spec.status,
        "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close")],
    }
    return start, {"type": "http.response.body", "body": body}


class BodyLimitMiddleware:
    """Refuse request bodies larger than ``max_bytes`` or slower than ``body_timeout`` seconds in all."""

    def __init__(self, app: ASGIApp, max_bytes: int, body_timeout: float | None = None) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.body_timeout = body_timeout

    def _too_large(self) -> tuple[Message, Message]:
        return _reply(PAYLOAD_TOO_LARGE, f"request body is larger than the limit of {self.max_bytes} bytes")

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
                    start, body = self._too_large()
                    await send(start)
                    await send(body)
                    return
        state: dict[str, Any] = {"seen": 0, "refusal": None, "started": False, "done": False, "waited": 0.0}

        async def limited_receive() -> Message:
            if state["done"] or self.body_timeout is None:
                message = await receive()
            else:
                began = time.monotonic()
                try:
                    # asyncio.timeout, not wait_for: no task per chunk on the request path
                    async with asyncio.timeout(max(0.0, self.body_timeout - state["waited"])):
                        message = await receive()
                except TimeoutError:
                    state["refusal"] = _reply(
                        REQUEST_TIMEOUT, f"the request body did not arrive within {self.body_timeout:g} s"
                    )
                    raise _Refused from None
                state["waited"] += time.monotonic() - began
            if message["type"] == "http.request":
                state["seen"] += len(message.get("body", b""))
                if state["seen"] > self.max_bytes:
                    state["refusal"] = self._too_large()
                    raise _Refused
                if not message.get("more_body", False):
                    state["done"] = True
            else:
                state["done"] = True
            return message

        async def guarded_send(message: Message) -> None:
            if state["refusal"] is not None:
                if message["type"] == "http.response.start" and not state["started"]:
                    state["started"] = True
                    start, body = state["refusal"]
                    await send(start)
                    await send(body)
                return
            if message["type"] == "http.response.start":
                state["started"] = True
            await send(message)

        with contextlib.suppress(_Refused):
            await self.app(scope, limited_receive, guarded_send)
        if state["refusal"] is not None and not state["started"]:
            start, body = state["refusal"]
            await send(start)
            await send(body)
