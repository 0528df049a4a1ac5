"""Gets from this instance to the queryables of other instances: the first reply, or every reply of a wildcard.

Forwarded requests use it for ``artgrid/<cell>/call`` (the operations of :mod:`service.bus.calls`) and the
deployment-wide listing for ``artgrid/*/info``. Waiting never occupies a thread: the get's callbacks hand the
replies to the event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass
from typing import Any

import zenoh

__all__ = ["NoReply", "Remote", "RemoteReply"]


class NoReply(Exception):
    """No queryable answered: the owner is gone (or never was), or it did not answer within the timeout."""


@dataclass(frozen=True)
class RemoteReply:
    """The first reply to a get: ``ok`` tells a reply from an error reply."""

    ok: bool
    payload: bytes
    encoding: str
    attachment: bytes | None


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
