"""``artgrid watch [KEYEXPR]``: follow the Zenoh conversation, one line per sample.

Subscribes to ``KEYEXPR`` (default ``artgrid/**``: observations, results, errors, build orders, arm events) and
prints, per sample, the time, the key and a short summary of the payload: JSON as its top-level fields
(``cell=cell-1 mode=learn ga1=#0 ga2=#1 ...``, lists as their length), images as ``<image/png 12345 bytes>``,
other bytes as ``<N bytes>``. ``--json`` prints one JSON object per sample instead (``time``, ``key``, ``kind``,
``encoding``, ``attachment``, ``bytes`` and ``payload``: the parsed JSON, or the text, or null for binary data).

The session is a Zenoh client by default (``--connect`` the service or a router, default
``tcp/127.0.0.1:7447``); ``--mode peer`` makes it a peer. Multicast scouting is off. It runs until Ctrl-C
(exit 0: that is how a watch ends), ``--count`` samples or ``--duration`` seconds; exit 3 when the session cannot
open, 2 on bad usage.

Imports only the client side and zenoh; nothing of the service.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import json
import queue
import sys
import time
from dataclasses import dataclass
from typing import Any, Final

import zenoh

from client._zenoh_client import DEFAULT_ENDPOINT
from schemas import keys
from schemas.cli import CommandError, Exit, doc, parser, run
from schemas.session import zenoh_config

__all__ = ["Seen", "main", "summarise"]

DEFAULT_KEYEXPR: Final = keys.EVERYTHING
_SUMMARY_CHARS: Final = 160
_MAGIC: Final = {b"\x89PNG\r\n\x1a\n": "image/png", b"\xff\xd8\xff": "image/jpeg"}


@dataclass(frozen=True)
class Seen:
    """One sample as the watcher got it."""

    time: float
    key: str
    kind: str
    encoding: str
    attachment: str | None
    payload: bytes


def _image_type(encoding: str, payload: bytes) -> str | None:
    if encoding.startswith("image/"):
        return encoding.split(";")[0]
    return next((kind for magic, kind in _MAGIC.items() if payload.startswith(magic)), None)


def _scalar(value: Any) -> str:
    if isinstance(value, dict):
        if "category" in value:  # a level outcome of an ObserveReply
            return "-" if value["category"] is None else f"#{value['category']}"
        return "{…}"
    if isinstance(value, list):
        return f"[{len(value)}]"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, str):
        return value if value and " " not in value and len(value) <= 40 else json.dumps(value[:40])
    return json.dumps(value)


def _decode(seen: Seen) -> tuple[str, Any]:
    """("image", type) | ("json", value) | ("text", str) | ("bytes", None)."""
    image = _image_type(seen.encoding, seen.payload)
    if image is not None:
        return "image", image
    try:
        text = seen.payload.decode("utf-8")
    except UnicodeDecodeError:
        return "bytes", None
    try:
        return "json", json.loads(text)
    except ValueError:
        return "text", text


def summarise(seen: Seen) -> str:
    """The short text of a sample's payload (at most 160 characters)."""
    what, value = _decode(seen)
    size = len(seen.payload)
    if what == "image":
        return f"<{value} {size} bytes>"
    if what == "bytes":
        return f"<{size} bytes>"
    if what == "text":
        text = " ".join(value.split())
    elif isinstance(value, dict):
        text = " ".join(f"{k}={_scalar(v)}" for k, v in value.items() if v is not None and v != [] and v != "")
    else:
        text = _scalar(value)
    if seen.kind != "put":
        text = f"({seen.kind}) {text}"
    return text if len(text) <= _SUMMARY_CHARS else text[: _SUMMARY_CHARS - 1] + "…"


def as_json(seen: Seen) -> dict[str, Any]:
    """The ``--json`` object of a sample."""
    what, value = _decode(seen)
    return {
        "time": dt.datetime.fromtimestamp(seen.time, dt.UTC).isoformat(timespec="milliseconds"),
        "key": seen.key,
        "kind": seen.kind,
        "encoding": value if what == "image" else seen.encoding,
        "attachment": seen.attachment,
        "bytes": len(seen.payload),
        "payload": value if what in ("json", "text") else None,
    }


def _line(seen: Seen) -> str:
    stamp = dt.datetime.fromtimestamp(seen.time).strftime("%H:%M:%S.%f")[:-3]
    return f"{stamp} {seen.key} {summarise(seen)}"


def _parser() -> argparse.ArgumentParser:
    p = parser(
        "artgrid watch",
        "Print every Zenoh sample on KEYEXPR: time, key and a short summary (images as <image/png N bytes>).",
    )
    p.add_argument("keyexpr", nargs="?", default=DEFAULT_KEYEXPR, help=doc("key expression"))
    p.add_argument(
        "--connect", action="append", help=doc("endpoint to connect to, repeatable", default=DEFAULT_ENDPOINT)
    )
    p.add_argument("--mode", choices=("client", "peer"), default="client", help=doc("Zenoh session mode"))
    p.add_argument("--json", action="store_true", help=doc("one JSON object per sample instead of a line of text"))
    p.add_argument("--count", type=int, help=doc("stop after this many samples", default="never"))
    p.add_argument("--duration", type=float, help=doc("stop after this many seconds", default="never"))
    return p


def _open(endpoints: list[str], mode: str) -> zenoh.Session:
    config = zenoh_config(mode, endpoints)
    zenoh.init_log_from_env_or("error")
    return zenoh.open(config)


def main(argv: list[str]) -> int:
    """Run ``artgrid watch``; see the module docstring."""
    return run("artgrid watch", lambda: _watch(argv))


def _watch(argv: list[str]) -> int:
    p = _parser()
    args = p.parse_args(argv)
    if (args.count is not None and args.count < 1) or (args.duration is not None and not args.duration > 0):
        p.error("--count and --duration must be positive")
    try:
        keyexpr = zenoh.KeyExpr(args.keyexpr)
    except zenoh.ZError as exc:
        p.error(f"{args.keyexpr!r} is not a key expression: {exc}")
    endpoints = args.connect or [DEFAULT_ENDPOINT]
    try:
        session = _open(endpoints, args.mode)
    except zenoh.ZError as exc:
        raise CommandError(f"cannot open a Zenoh session to {endpoints}: {exc}", Exit.UNREACHABLE) from exc
    samples: queue.Queue[Seen] = queue.Queue(maxsize=10_000)

    def on_sample(sample: zenoh.Sample) -> None:
        attachment = sample.attachment
        seen = Seen(
            time.time(),
            str(sample.key_expr),
            "put" if sample.kind == zenoh.SampleKind.PUT else "delete",
            str(sample.encoding),
            None if attachment is None else attachment.to_string(),
            sample.payload.to_bytes(),
        )
        with contextlib.suppress(queue.Full):  # a reader that cannot keep up loses samples, not memory
            samples.put_nowait(seen)

    deadline = None if args.duration is None else time.monotonic() + args.duration
    shown = 0
    try:
        subscriber = session.declare_subscriber(keyexpr, on_sample)
        print(f"watching {keyexpr} on {', '.join(endpoints)} ({args.mode} mode); Ctrl-C to stop", file=sys.stderr)
        while args.count is None or shown < args.count:
            wait = 0.2 if deadline is None else min(0.2, deadline - time.monotonic())
            if wait <= 0:
                break
            try:
                seen = samples.get(timeout=wait)
            except queue.Empty:
                continue
            print(json.dumps(as_json(seen), ensure_ascii=False) if args.json else _line(seen), flush=True)
            shown += 1
        subscriber.undeclare()  # type: ignore[no-untyped-call]
    except (KeyboardInterrupt, BrokenPipeError):  # Ctrl-C is how a watch ends; `artgrid watch | head` too
        pass
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return int(Exit.OK)
