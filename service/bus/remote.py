"""Requests to the instance that owns a cell, over Zenoh gets, and the envelope of the generic ``rest`` queryable.

``artgrid/<cell>/rest`` carries one REST request about a cell to its owner, which runs it through its own REST
application and answers with the response as it is:

- query: payload = the request body (absent when empty); attachment = JSON
  ``{"method", "path", "query", "headers", "from"}`` with only the headers that matter to the owner
  (``authorization``, ``content-type``, ``accept``);
- reply: payload = the response body, encoding = its content type; attachment = JSON
  ``{"status", "headers", "served_by"}``.

Observations go to the ``learn`` and ``recognize`` queryables instead (the ones every Zenoh client uses), and
deployment-wide listings to ``artgrid/*/info``.

Waiting never occupies a thread: the get's callbacks hand the replies to the event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from dataclasses import dataclass, field
from typing import Any, Final

import zenoh

from schemas.keys import Topic, cell_key
from schemas.paths import canonical_path

__all__ = [
    "FORWARDED_HEADERS",
    "RETURNED_HEADERS",
    "NoReply",
    "Remote",
    "RemoteReply",
    "RestRequest",
    "RestResponse",
]

#: Request headers passed on to the owner.
FORWARDED_HEADERS: Final = ("authorization", "content-type", "accept")
#: Response headers passed back from the owner.
RETURNED_HEADERS: Final = ("content-type", "content-disposition", "www-authenticate")


class NoReply(Exception):
    """No queryable answered: the owner is gone (or never was), or it did not answer within the timeout."""


@dataclass(frozen=True)
class RemoteReply:
    """The first reply to a get: ``ok`` tells a reply from an error reply."""

    ok: bool
    payload: bytes
    encoding: str
    attachment: bytes | None


@dataclass(frozen=True)
class RestRequest:
    """One REST request carried to a cell's owner."""

    method: str
    path: str
    query: str = ""
    headers: dict[str, str] = field(default_factory=dict)
    body: bytes = b""
    sender: str = ""

    def attachment(self) -> bytes:
        return json.dumps(
            {"method": self.method, "path": self.path, "query": self.query, "headers": self.headers,
             "from": self.sender}
        ).encode()

    @classmethod
    def parse(cls, attachment: bytes | None, body: bytes) -> RestRequest:
        """Read a ``rest`` query; ValueError when the attachment is not the envelope."""
        try:
            meta = json.loads(attachment or b"")
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise ValueError("the rest query needs a JSON attachment {method, path, query, headers}") from None
        if not isinstance(meta, dict):
            raise ValueError("the rest query's attachment must be a JSON object")
        method, path = meta.get("method"), meta.get("path")
        query, headers, sender = meta.get("query", ""), meta.get("headers", {}), meta.get("from", "")
        if not isinstance(method, str) or method not in ("GET", "POST", "PUT", "DELETE", "HEAD"):
            raise ValueError(f"method {method!r} is not allowed")
        if not isinstance(path, str) or not path.startswith("/") or not isinstance(query, str):
            raise ValueError("path must be an absolute path and query a string")
        canonical_path(path)  # the owner's server would normalise /cells/a/../b into a request about b
        if not isinstance(headers, dict) or not all(isinstance(v, str) for v in headers.values()):
            raise ValueError("headers must map names to strings")
        kept = {k.lower(): v for k, v in headers.items() if k.lower() in FORWARDED_HEADERS}
        return cls(method, path, query, kept, body, str(sender)[:128])


@dataclass(frozen=True)
class RestResponse:
    """The owner's response to a :class:`RestRequest`."""

    status: int
    headers: dict[str, str]
    body: bytes
    served_by: str

    def attachment(self) -> bytes:
        return json.dumps({"status": self.status, "headers": self.headers, "served_by": self.served_by}).encode()

    @classmethod
    def from_reply(cls, reply: RemoteReply) -> RestResponse:
        """Read a ``rest`` reply; ValueError when it is not the envelope."""
        try:
            meta = json.loads(reply.attachment or b"")
            status = int(meta["status"])
            headers = {str(k): str(v) for k, v in dict(meta.get("headers", {})).items()}
            return cls(status, headers, reply.payload, str(meta.get("served_by", "")))
        except (ValueError, TypeError, KeyError, AttributeError):
            raise ValueError("the owner's reply is not a rest response envelope") from None


class Remote:
    """Gets from this instance's session to the queryables of other instances.

    Parameters
    ----------
    session
        The service's open Zenoh session.
    timeout
        Seconds to wait for the owner's answer.
    """

    def __init__(self, session: zenoh.Session, timeout: float = 60.0) -> None:
        self._session = session
        self.timeout = timeout

    def _get(
        self,
        key: str,
        payload: bytes | None,
        encoding: str | None,
        attachment: bytes | None,
        parameters: str,
        first_only: bool,
    ) -> asyncio.Future[list[RemoteReply]]:
        loop = asyncio.get_running_loop()
        done: asyncio.Future[list[RemoteReply]] = loop.create_future()
        replies: list[RemoteReply] = []

        def settle() -> None:
            if not done.done():
                done.set_result(list(replies))

        def on_reply(reply: zenoh.Reply) -> None:
            # Zenoh's thread: copy the bytes out, the loop does the rest.
            sample, err = reply.ok, reply.err
            if sample is not None:
                item = RemoteReply(
                    True, sample.payload.to_bytes(), str(sample.encoding),
                    sample.attachment.to_bytes() if sample.attachment is not None else None,
                )
            elif err is not None:
                item = RemoteReply(False, err.payload.to_bytes(), str(err.encoding), None)
            else:
                return
            replies.append(item)
            if first_only:
                with contextlib.suppress(RuntimeError):  # the loop has closed
                    loop.call_soon_threadsafe(settle)

        def on_done() -> None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(settle)

        selector = f"{key}?{parameters}" if parameters else key
        kwargs: dict[str, Any] = {"timeout": self.timeout}
        if payload:
            kwargs["payload"] = payload
        if encoding:
            kwargs["encoding"] = encoding
        if attachment:
            kwargs["attachment"] = attachment
        if not first_only:
            kwargs["target"] = zenoh.QueryTarget.ALL
            kwargs["consolidation"] = zenoh.ConsolidationMode.NONE
        self._session.get(selector, zenoh.handlers.Callback(on_reply, on_done), **kwargs)
        return done

    async def call(
        self,
        key: str,
        payload: bytes | None = None,
        *,
        encoding: str | None = None,
        attachment: bytes | None = None,
        parameters: str = "",
    ) -> RemoteReply:
        """The first reply of the queryable on ``key``.

        Raises
        ------
        NoReply
            Nobody answered (no live owner, or the owner went away mid-request, or the timeout passed).
        """
        replies = await self._get(key, payload, encoding, attachment, parameters, True)
        if not replies:
            raise NoReply(key)
        return replies[0]

    async def gather(self, key: str, attachment: bytes | None = None) -> list[RemoteReply]:
        """Every reply of every queryable matching the wildcard ``key``, once all have finished."""
        return await self._get(key, None, None, attachment, "", False)

    async def rest(self, cell: str, request: RestRequest) -> RestResponse:
        """Carry ``request`` to the owner of ``cell`` and return its response (NoReply, ValueError)."""
        reply = await self.call(cell_key(cell, Topic.REST), request.body or None, attachment=request.attachment())
        if not reply.ok:
            raise ValueError(reply.payload.decode(errors="replace")[:500])
        return RestResponse.from_reply(reply)
