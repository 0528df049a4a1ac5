"""The arm link, sans I/O: bytes in -> events out, commands in -> bytes out.

Nothing here touches a socket or a clock. The bridge's asyncio client (:mod:`robot_bridge.client`) and the
simulated arm's asyncio server (:mod:`robot_bridge.sim_arm`) both wrap one :class:`Connection` each, so the two
ends cannot drift apart.

Wire format (see ``schemas.arm``): UTF-8 lines ending in ``\\n`` (a ``\\r`` before it is tolerated). A line's
content, without its terminator, is at most :data:`MAX_LINE_BYTES` bytes.

- request ``<seq> <VERB> k=v ...``
- reply ``<seq> ACK`` | ``<seq> DONE [k=v ...]`` | ``<seq> ERR <CODE> <text>``
- notice ``* EVT ESTOP|FAULT|READY [k=v ...]`` | ``* HB t=<seconds>``

Decisions the design leaves open:

- Sequence ids start at 1 and grow by one per request on a connection. ``0`` is reserved for the arm's
  complaints about lines it could not attribute to a request (garbage, over-long lines): ``0 ERR E_PARSE ...``.
- Every request is answered by ``ACK`` then ``DONE``, or by ``ERR`` (before or after the ACK). ``DONE`` before
  ``ACK`` is a protocol violation.
- Before ``HELLO`` succeeds only ``HELLO``, ``PING``, ``STATUS`` and ``BYE`` are accepted; the arm answers any other
  verb with ``ERR E_PARSE``.
- One connection at a time controls the arm: the first to send a command that acts (``HOME``, ``MOVEJ``,
  ``MOVEL``, ``GRIP``, ``ABORT``, ``RESET``) holds control until it sends ``BYE`` or disconnects; any other
  connection may read (``PING``, ``STATUS``, the notices) and is answered ``ERR E_BUSY`` for those verbs.
  Take-over: ``HELLO proto=1 take=1`` makes the sender the controller at once and stops any motion of the
  previous one (as an ``ABORT`` would); the previous controller is then answered ``E_BUSY``.
- Parameters are checked per verb (:data:`VERB_PARAMS`): a missing or malformed parameter is ``E_PARSE``, an
  unknown verb ``E_UNKNOWN``. Whether a target can be reached is the arm's business (``E_REACH``/``E_LIMIT``).

Errors are split as in h11: :class:`LocalProtocolError` means this side misused the protocol (a bug here);
:class:`RemoteProtocolError` means the peer sent something the protocol forbids.
"""

from __future__ import annotations

import enum
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Literal

from pydantic import ValidationError

import schemas.arm
from schemas.arm import MAX_LINE_BYTES, ArmNotice, ArmReply, ArmRequest, ErrorCode, Verb

__all__ = [
    "MAX_LINE_BYTES",
    "VERB_PARAMS",
    "BadRequest",
    "ConnState",
    "Connection",
    "ConnectionClosed",
    "Event",
    "LineReader",
    "LineTooLong",
    "LocalProtocolError",
    "Notice",
    "NoticeReceived",
    "ProtocolError",
    "RemoteProtocolError",
    "Reply",
    "ReplyReceived",
    "Request",
    "RequestPhase",
    "RequestReceived",
    "Role",
    "format_number",
    "parse_line",
]


class ProtocolError(Exception):
    """Root of the protocol's errors. ``code`` is the arm error code that best describes it."""

    def __init__(self, message: str, code: ErrorCode = ErrorCode.E_PARSE) -> None:
        super().__init__(message)
        self.code = code


class LocalProtocolError(ProtocolError):
    """This side tried to do something the protocol forbids (a programming error, not the peer's fault)."""


class RemoteProtocolError(ProtocolError):
    """The peer sent something the protocol forbids."""


# --------------------------------------------------------------------------------------------------------- messages

Params = Mapping[str, str]

_NUM = re.compile(r"^[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?$")


def _digits(value: str) -> bool:
    # str.isdigit() also accepts superscripts and other scripts' digits, which int() then refuses
    return value.isascii() and value.isdigit()


def _number(value: str) -> bool:
    return bool(_NUM.match(value)) and math.isfinite(float(value))


Check = Callable[[str], bool]


def _choice(*allowed: str) -> Check:
    return lambda value: value in allowed


_MOTION: dict[str, Check] = {"x": _number, "y": _number, "z": _number, "rz": _number}
_SPEED: dict[str, Check] = {"v": _number, "a": _number}

#: Per verb: (required parameters, optional parameters), each a name -> value check.
VERB_PARAMS: dict[Verb, tuple[dict[str, Check], dict[str, Check]]] = {
    Verb.HELLO: ({"proto": _digits}, {"take": _choice("1")}),
    Verb.PING: ({}, {}),
    Verb.STATUS: ({}, {}),
    Verb.HOME: ({}, dict(_SPEED)),
    Verb.MOVEJ: (dict(_MOTION), dict(_SPEED)),
    Verb.MOVEL: (dict(_MOTION), dict(_SPEED)),
    Verb.GRIP: ({"state": _choice("open", "close")}, {}),
    Verb.ABORT: ({}, {}),
    Verb.RESET: ({}, {}),
    Verb.BYE: ({}, {}),
}


def _check_params(verb: Verb, params: Params) -> str | None:
    """Return a description of what is wrong with ``params`` for ``verb``, or None."""
    required, optional = VERB_PARAMS[verb]
    missing = [k for k in required if k not in params]
    if missing:
        return f"{verb} needs {', '.join(k + '=' for k in missing)}"
    for key, value in params.items():
        check = required.get(key, optional.get(key))
        if check is None:
            return f"{verb} takes no parameter {key!r}"
        if not check(value):
            return f"{verb}: bad value {key}={value}"
    return None


def format_number(value: float, digits: int = 3) -> str:
    """A float as a compact wire token (fixed point, no exponent, no ``-0``)."""
    text = f"{value:.{digits}f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _params_text(params: Params) -> str:
    return "".join(f" {k}={v}" for k, v in params.items())


def _encode(text: str) -> bytes:
    data = text.encode("utf-8")
    if len(data) > MAX_LINE_BYTES:
        raise LocalProtocolError(f"line of {len(data)} bytes exceeds the {MAX_LINE_BYTES}-byte limit: {text[:40]}...")
    return data + b"\n"


@dataclass(frozen=True)
class Request:
    """``<seq> <VERB> k=v ...``; validated through :class:`schemas.arm.ArmRequest`."""

    seq: int
    verb: Verb
    params: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        try:
            ArmRequest(seq=self.seq, verb=self.verb, params=dict(self.params))
        except ValidationError as exc:
            raise ValueError(_first_error(exc)) from None
        problem = _check_params(self.verb, self.params)
        if problem:
            raise ValueError(problem)

    def serialize(self) -> bytes:
        return _encode(f"{self.seq} {self.verb.value}{_params_text(self.params)}")

    def to_model(self) -> ArmRequest:
        return ArmRequest(seq=self.seq, verb=self.verb, params=dict(self.params))


@dataclass(frozen=True)
class Reply:
    """``<seq> ACK`` | ``<seq> DONE k=v ...`` | ``<seq> ERR <CODE> <text>``; validated through ``ArmReply``."""

    seq: int
    kind: Literal["ACK", "DONE", "ERR"]
    code: ErrorCode | None = None
    text: str = ""
    params: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        try:
            ArmReply(seq=self.seq, kind=self.kind, code=self.code, text=self.text, params=dict(self.params))
        except ValidationError as exc:
            raise ValueError(_first_error(exc)) from None
        if (self.kind == "ERR") != (self.code is not None):
            raise ValueError("an ERR reply carries a code, and only an ERR reply does")
        if self.kind != "DONE" and self.params:
            raise ValueError("only DONE replies carry parameters")
        if "\n" in self.text or "\r" in self.text:
            raise ValueError("reply text must be a single line")

    def serialize(self) -> bytes:
        if self.kind == "ERR":
            assert self.code is not None
            text = f" {self.text}" if self.text else ""
            return _encode(f"{self.seq} ERR {self.code.value}{text}")
        return _encode(f"{self.seq} {self.kind}{_params_text(self.params)}")

    def to_model(self) -> ArmReply:
        return ArmReply(seq=self.seq, kind=self.kind, code=self.code, text=self.text, params=dict(self.params))


@dataclass(frozen=True)
class Notice:
    """``* EVT <event> [k=v ...]`` or ``* HB t=...``; validated through ``ArmNotice``."""

    kind: Literal["EVT", "HB"]
    event: Literal["ESTOP", "FAULT", "READY"] | None = None
    params: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        try:
            ArmNotice(kind=self.kind, event=self.event, params=dict(self.params))
        except ValidationError as exc:
            raise ValueError(_first_error(exc)) from None
        if (self.kind == "EVT") != (self.event is not None):
            raise ValueError("an EVT notice names its event, a heartbeat does not")

    def serialize(self) -> bytes:
        head = f"* EVT {self.event}" if self.kind == "EVT" else "* HB"
        return _encode(head + _params_text(self.params))

    def to_model(self) -> ArmNotice:
        return ArmNotice(kind=self.kind, event=self.event, params=dict(self.params))


def _first_error(exc: ValidationError) -> str:
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"])
    return f"{where}: {err['msg']}" if where else str(err["msg"])


def _split_params(tokens: list[str]) -> dict[str, str]:
    params: dict[str, str] = {}
    for token in tokens:
        key, sep, value = token.partition("=")
        if not sep:
            raise ValueError(f"expected key=value, got {token[:32]!r}")
        if key in params:
            raise ValueError(f"parameter {key!r} given twice")
        params[key] = value
    return params


def parse_line(line: bytes) -> Request | Reply | Notice:
    """Parse one line (without its terminator) into a message.

    Raises
    ------
    RemoteProtocolError
        With ``code`` E_PARSE (and ``seq`` when one could be read) or E_UNKNOWN for an unknown verb.
    """
    seq: int | None = None
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError:
        raise _bad(None, "line is not valid UTF-8") from None
    if any(ord(c) < 32 and c != "\t" for c in text):
        raise _bad(None, "control characters in line")
    tokens = text.split()
    if not tokens:
        raise _bad(None, "empty line")
    head = tokens[0]
    if head == "*":
        return _parse_notice(tokens[1:])
    if not _digits(head) or len(head) > 9:
        raise _bad(None, f"line does not start with a sequence id: {text[:32]!r}")
    seq = int(head)
    if len(tokens) < 2:
        raise _bad(seq, "missing verb")
    word = tokens[1]
    try:
        if word in ("ACK", "DONE"):
            return Reply(seq, word, params=_split_params(tokens[2:]))  # type: ignore[arg-type]
        if word == "ERR":
            if len(tokens) < 3 or tokens[2] not in ErrorCode.__members__:
                raise ValueError("ERR without a known error code")
            return Reply(seq, "ERR", ErrorCode(tokens[2]), " ".join(tokens[3:])[:200])
        if word not in Verb.__members__:
            raise RemoteProtocolError(f"unknown verb {word[:24]!r}", ErrorCode.E_UNKNOWN)
        return Request(seq, Verb(word), _split_params(tokens[2:]))
    except RemoteProtocolError as exc:
        exc.seq = seq  # type: ignore[attr-defined]
        raise
    except ValueError as exc:
        raise _bad(seq, str(exc)) from None


def _parse_notice(tokens: list[str]) -> Notice:
    try:
        if tokens[:1] == ["HB"]:
            return Notice("HB", params=_split_params(tokens[1:]))
        if tokens[:1] == ["EVT"] and len(tokens) >= 2 and tokens[1] in ("ESTOP", "FAULT", "READY"):
            return Notice("EVT", tokens[1], _split_params(tokens[2:]))  # type: ignore[arg-type]
    except ValueError as exc:
        raise _bad(None, str(exc)) from None
    raise _bad(None, f"unknown notice {' '.join(tokens)[:32]!r}")


def _bad(seq: int | None, message: str) -> RemoteProtocolError:
    exc = RemoteProtocolError(message, ErrorCode.E_PARSE)
    exc.seq = seq  # type: ignore[attr-defined]
    return exc


# ------------------------------------------------------------------------------------------------------ line reader


@dataclass(frozen=True)
class LineTooLong:
    """Marker for a line that overran the limit; its bytes were discarded up to the next newline."""

    length: int


class LineReader:
    """Split a byte stream into lines of at most ``max_bytes``, holding at most ``max_bytes`` (and a CR) in memory.

    An over-long line is reported once as :class:`LineTooLong` and skipped up to its newline, so one bad line
    does not desynchronise the stream. :meth:`feed_eof` fails on a partial last line.
    """

    def __init__(self, max_bytes: int = MAX_LINE_BYTES) -> None:
        self.max_bytes = max_bytes
        self._buf = bytearray()
        self._discarding = 0  # bytes skipped so far of an over-long line; 0 when not skipping

    def feed(self, data: bytes) -> list[bytes | LineTooLong]:
        out: list[bytes | LineTooLong] = []
        start = 0
        while start < len(data):
            nl = data.find(b"\n", start)
            chunk = data[start:] if nl < 0 else data[start:nl]
            if self._discarding:
                self._discarding += len(chunk)
                if nl >= 0:
                    out.append(LineTooLong(self._discarding))
                    self._discarding = 0
            else:
                self._buf += chunk
                # a CR just before the newline is not content, even when the newline has not arrived yet
                if len(self._buf) - self._buf.endswith(b"\r") > self.max_bytes:
                    if nl >= 0:
                        out.append(LineTooLong(len(self._buf)))
                    else:
                        self._discarding = len(self._buf)
                    self._buf.clear()
                elif nl >= 0:
                    line = bytes(self._buf)
                    self._buf.clear()
                    out.append(line[:-1] if line.endswith(b"\r") else line)
            if nl < 0:
                break
            start = nl + 1
        return out

    def feed_eof(self) -> None:
        """Signal end of stream. Raises RemoteProtocolError if it cut a line short."""
        if self._buf or self._discarding:
            pending = len(self._buf) or self._discarding
            self._buf.clear()
            self._discarding = 0
            raise RemoteProtocolError(f"connection closed in the middle of a line ({pending} bytes without newline)")


# ------------------------------------------------------------------------------------------------- state machines


class Role(enum.Enum):
    CLIENT = "client"  # the bridge: sends requests
    SERVER = "server"  # the arm controller: sends replies and notices


class ConnState(enum.Enum):
    HANDSHAKE = "handshake"  # before HELLO succeeded
    OPEN = "open"
    CLOSING = "closing"  # BYE sent/received
    CLOSED = "closed"


class RequestPhase(enum.Enum):
    SENT = "sent"
    ACKED = "acked"
    DONE = "done"
    FAILED = "failed"


class _Trigger(enum.Enum):
    HELLO_DONE = "hello_done"
    BYE = "bye"
    EOF = "eof"


# All state transitions of the link, in one place. A pair missing from a table is a protocol violation.
CONN_TRANSITIONS: dict[tuple[ConnState, _Trigger], ConnState] = {
    (ConnState.HANDSHAKE, _Trigger.HELLO_DONE): ConnState.OPEN,
    (ConnState.OPEN, _Trigger.HELLO_DONE): ConnState.OPEN,
    (ConnState.HANDSHAKE, _Trigger.BYE): ConnState.CLOSING,
    (ConnState.OPEN, _Trigger.BYE): ConnState.CLOSING,
    (ConnState.HANDSHAKE, _Trigger.EOF): ConnState.CLOSED,
    (ConnState.OPEN, _Trigger.EOF): ConnState.CLOSED,
    (ConnState.CLOSING, _Trigger.EOF): ConnState.CLOSED,
}
REQUEST_TRANSITIONS: dict[tuple[RequestPhase, str], RequestPhase] = {
    (RequestPhase.SENT, "ACK"): RequestPhase.ACKED,
    (RequestPhase.SENT, "ERR"): RequestPhase.FAILED,
    (RequestPhase.ACKED, "DONE"): RequestPhase.DONE,
    (RequestPhase.ACKED, "ERR"): RequestPhase.FAILED,
}
#: Verbs accepted before the handshake (the verb table's ``handshake`` trait).
HANDSHAKE_VERBS = schemas.arm.HANDSHAKE_VERBS


# ----------------------------------------------------------------------------------------------------------- events


@dataclass(frozen=True)
class RequestReceived:
    """Server side: a well-formed request to act on."""

    request: Request


@dataclass(frozen=True)
class BadRequest:
    """Server side: a line that is not an acceptable request; ``reply`` is the ERR to send back."""

    reply: Reply
    reason: str


@dataclass(frozen=True)
class ReplyReceived:
    """Client side: a reply to one of our requests (``seq`` 0 is the arm's complaint about an unreadable line)."""

    reply: Reply
    phase: RequestPhase


@dataclass(frozen=True)
class NoticeReceived:
    """Client side: an unsolicited event or heartbeat."""

    notice: Notice


@dataclass(frozen=True)
class ConnectionClosed:
    """The peer closed the stream at a line boundary."""


Event = RequestReceived | BadRequest | ReplyReceived | NoticeReceived | ConnectionClosed


class Connection:
    """One end of an arm link. Feed it received bytes, ask it for bytes to send; it keeps the state.

    Parameters
    ----------
    role
        ``Role.CLIENT`` for the bridge, ``Role.SERVER`` for the arm.
    max_line_bytes
        Longest line content accepted and produced.

    Examples
    --------
    >>> client, server = Connection(Role.CLIENT), Connection(Role.SERVER)
    >>> seq, data = client.send_request(Verb.HELLO, {"proto": "1"})
    >>> data
    b'1 HELLO proto=1\\n'
    >>> [ev] = server.receive_data(data)
    >>> ev.request.verb
    <Verb.HELLO: 'HELLO'>
    >>> wire = server.send_reply(Reply(seq, "ACK")) + server.send_reply(Reply(seq, "DONE", params={"proto": "1"}))
    >>> [e.phase.value for e in client.receive_data(wire)], client.state.value
    (['acked', 'done'], 'open')
    """

    def __init__(self, role: Role, max_line_bytes: int = MAX_LINE_BYTES) -> None:
        self.role = role
        self.state = ConnState.HANDSHAKE
        self._reader = LineReader(max_line_bytes)
        self._pending: dict[int, tuple[Verb, RequestPhase]] = {}
        self._next_seq = 1

    # -- introspection
    @property
    def pending(self) -> dict[int, RequestPhase]:
        """Requests not yet answered by DONE or ERR, by sequence id."""
        return {seq: phase for seq, (_, phase) in self._pending.items()}

    def _move(self, trigger: _Trigger, error: type[ProtocolError]) -> None:
        new = CONN_TRANSITIONS.get((self.state, trigger))
        if new is None:
            raise error(f"{trigger.value} not allowed in state {self.state.value}")
        self.state = new

    def _advance(self, seq: int, kind: str, error: type[ProtocolError]) -> RequestPhase:
        entry = self._pending.get(seq)
        if entry is None:
            raise error(f"{kind} for sequence id {seq}, which has no open request")
        verb, phase = entry
        new = REQUEST_TRANSITIONS.get((phase, kind))
        if new is None:
            raise error(f"{kind} for request {seq} ({verb}) in phase {phase.value}")
        if new in (RequestPhase.DONE, RequestPhase.FAILED):
            del self._pending[seq]
            if verb is Verb.HELLO and new is RequestPhase.DONE:
                self._move(_Trigger.HELLO_DONE, error)
            if verb is Verb.BYE and new is RequestPhase.DONE and self.state is not ConnState.CLOSING:
                self._move(_Trigger.BYE, error)
        else:
            self._pending[seq] = (verb, new)
        return new

    # -- client side
    def send_request(self, verb: Verb, params: Params | None = None) -> tuple[int, bytes]:
        """Allocate a sequence id and serialize a request. Returns ``(seq, bytes)``."""
        if self.role is not Role.CLIENT:
            raise LocalProtocolError("only the client sends requests")
        if self.state in (ConnState.CLOSING, ConnState.CLOSED):
            raise LocalProtocolError(f"cannot send {verb} on a {self.state.value} connection")
        if self.state is ConnState.HANDSHAKE and verb not in HANDSHAKE_VERBS:
            raise LocalProtocolError(f"{verb} before HELLO succeeded")
        seq = self._next_seq
        try:
            data = Request(seq, verb, dict(params or {})).serialize()
        except ValueError as exc:
            raise LocalProtocolError(str(exc)) from None
        self._next_seq += 1
        self._pending[seq] = (verb, RequestPhase.SENT)
        return seq, data

    # -- server side
    def send_reply(self, reply: Reply) -> bytes:
        """Serialize a reply, checking it answers an open request in the right phase."""
        if self.role is not Role.SERVER:
            raise LocalProtocolError("only the server sends replies")
        if self.state is ConnState.CLOSED:
            raise LocalProtocolError("connection is closed")
        if reply.seq != 0 or reply.seq in self._pending:
            self._advance(reply.seq, reply.kind, LocalProtocolError)
        elif reply.kind != "ERR":
            raise LocalProtocolError("sequence id 0 is only for ERR replies to unreadable lines")
        return reply.serialize()

    def send_notice(self, notice: Notice) -> bytes:
        if self.role is not Role.SERVER:
            raise LocalProtocolError("only the server sends notices")
        return notice.serialize()

    # -- both sides
    def receive_data(self, data: bytes) -> list[Event]:
        """Feed received bytes; returns the events they complete.

        The server never raises on bad input: it turns it into :class:`BadRequest` events carrying the ERR to
        send. The client raises :class:`RemoteProtocolError`, since an arm that breaks the protocol cannot be
        trusted with the next move.
        """
        if self.state is ConnState.CLOSED:
            raise LocalProtocolError("data received after the connection closed")
        events: list[Event] = []
        for item in self._reader.feed(data):
            events.append(self._server_line(item) if self.role is Role.SERVER else self._client_line(item))
        return events

    def receive_eof(self) -> list[Event]:
        """The peer closed its side. Raises RemoteProtocolError if it did so in the middle of a line."""
        try:
            self._reader.feed_eof()
        finally:
            if self.state is not ConnState.CLOSED:
                self._move(_Trigger.EOF, RemoteProtocolError)
        return [ConnectionClosed()]

    def _server_line(self, item: bytes | LineTooLong) -> Event:
        if isinstance(item, LineTooLong):
            reason = f"line of {item.length} bytes exceeds the {self._reader.max_bytes}-byte limit"
            return BadRequest(Reply(0, "ERR", ErrorCode.E_PARSE, reason), reason)
        try:
            msg = parse_line(item)
        except RemoteProtocolError as exc:
            return self._reject(getattr(exc, "seq", None), exc.code, str(exc))
        if not isinstance(msg, Request):
            return self._reject(getattr(msg, "seq", None), ErrorCode.E_PARSE, "expected a request")
        if msg.seq == 0:
            return self._reject(None, ErrorCode.E_PARSE, "sequence id 0 is reserved")
        if msg.seq in self._pending:
            return self._reject(None, ErrorCode.E_PARSE, f"sequence id {msg.seq} is still in use")
        if self.state is ConnState.HANDSHAKE and msg.verb not in HANDSHAKE_VERBS:
            return self._reject(msg.seq, ErrorCode.E_PARSE, f"{msg.verb} before HELLO; send HELLO proto=1 first")
        if self.state is ConnState.CLOSING:
            return self._reject(msg.seq, ErrorCode.E_PARSE, "connection is closing")
        self._pending[msg.seq] = (msg.verb, RequestPhase.SENT)
        if msg.verb is Verb.BYE:
            self._move(_Trigger.BYE, RemoteProtocolError)
        return RequestReceived(msg)

    def _reject(self, seq: int | None, code: ErrorCode, reason: str) -> BadRequest:
        # A rejected line never becomes an open request, so its ERR is not tracked (and seq may repeat).
        return BadRequest(Reply(seq or 0, "ERR", code, reason[:200]), reason)

    def _client_line(self, item: bytes | LineTooLong) -> Event:
        if isinstance(item, LineTooLong):
            raise RemoteProtocolError(f"arm sent a line of {item.length} bytes (limit {self._reader.max_bytes})")
        msg = parse_line(item)
        if isinstance(msg, Notice):
            return NoticeReceived(msg)
        if isinstance(msg, Request):
            raise RemoteProtocolError(f"arm sent a request ({msg.verb})")
        if msg.seq == 0 and msg.kind == "ERR" and 0 not in self._pending:
            return ReplyReceived(msg, RequestPhase.FAILED)
        return ReplyReceived(msg, self._advance(msg.seq, msg.kind, RemoteProtocolError))
