"""Messages of the arm link (UTF-8 lines of at most 254 bytes over TCP).

Requests are ``<seq> <VERB> k=v ...``; replies ``<seq> ACK``, ``<seq> DONE [k=v ...]`` or
``<seq> ERR <CODE> <text>``; unsolicited notices ``* EVT ESTOP|FAULT|READY`` and heartbeats ``* HB t=...``.
Units are millimetres and degrees in the robot base frame. :data:`VERBS` is the verb table: each verb's traits
(handshake, action, served during e-stop, motion, takes control). These models only validate; the framing and the
line codec live in ``robot_bridge``.
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import StrEnum
from types import MappingProxyType
from typing import Annotated, Final, Literal, NamedTuple

from pydantic import BaseModel, ConfigDict, Field, StringConstraints

MAX_LINE_BYTES = 254

ParamKey = Annotated[str, StringConstraints(pattern=r"^[a-z][a-z0-9_]{0,15}$")]
ParamValue = Annotated[str, StringConstraints(pattern=r"^[^\s=]{1,64}$")]


class Verb(StrEnum):
    HELLO = "HELLO"
    PING = "PING"
    STATUS = "STATUS"
    HOME = "HOME"
    MOVEJ = "MOVEJ"
    MOVEL = "MOVEL"
    GRIP = "GRIP"
    ABORT = "ABORT"
    RESET = "RESET"
    BYE = "BYE"


class VerbTraits(NamedTuple):
    """What kind of command a verb is; the protocol, the bridge's client, the planner and the simulated arm read it.

    Attributes
    ----------
    handshake : bool
        Accepted before the ``HELLO`` handshake has completed.
    action : bool
        Acts on the arm (moves it or the gripper): refused while moving (``E_BUSY``) or in e-stop (``E_ESTOP``),
        counted by the simulated arm's fault injection.
    during_estop : bool
        Served while the e-stop is active; an ``* EVT ESTOP`` does not fail a request of this verb.
    motion : bool
        Moves the tool to a target pose given as ``x y z rz`` (checked against the arm's limits).
    controls : bool
        Takes control of the arm (one connection at a time holds it, until ``BYE`` or disconnect; another
        connection's request of such a verb is ``E_BUSY``): every action, and ``ABORT`` and ``RESET``.
    """

    handshake: bool
    action: bool
    during_estop: bool
    motion: bool
    controls: bool


#: Every verb's traits (a test checks every verb has an entry).
VERBS: Final[Mapping[Verb, VerbTraits]] = MappingProxyType({
    Verb.HELLO: VerbTraits(handshake=True, action=False, during_estop=False, motion=False, controls=False),
    Verb.PING: VerbTraits(handshake=True, action=False, during_estop=True, motion=False, controls=False),
    Verb.STATUS: VerbTraits(handshake=True, action=False, during_estop=True, motion=False, controls=False),
    Verb.HOME: VerbTraits(handshake=False, action=True, during_estop=False, motion=False, controls=True),
    Verb.MOVEJ: VerbTraits(handshake=False, action=True, during_estop=False, motion=True, controls=True),
    Verb.MOVEL: VerbTraits(handshake=False, action=True, during_estop=False, motion=True, controls=True),
    Verb.GRIP: VerbTraits(handshake=False, action=True, during_estop=False, motion=False, controls=True),
    Verb.ABORT: VerbTraits(handshake=False, action=False, during_estop=True, motion=False, controls=True),
    Verb.RESET: VerbTraits(handshake=False, action=False, during_estop=True, motion=False, controls=True),
    Verb.BYE: VerbTraits(handshake=True, action=False, during_estop=False, motion=False, controls=False),
})
#: Verbs accepted before the handshake.
HANDSHAKE_VERBS: Final = frozenset(v for v, t in VERBS.items() if t.handshake)
#: Verbs that act on the arm.
ACTION_VERBS: Final = frozenset(v for v, t in VERBS.items() if t.action)
#: Verbs served (and not failed) while the e-stop is active.
ESTOP_VERBS: Final = frozenset(v for v, t in VERBS.items() if t.during_estop)
#: Verbs that move the tool to a target pose.
MOTION_VERBS: Final = frozenset(v for v, t in VERBS.items() if t.motion)


class ErrorCode(StrEnum):
    E_PARSE = "E_PARSE"
    E_UNKNOWN = "E_UNKNOWN"
    E_REACH = "E_REACH"
    E_LIMIT = "E_LIMIT"
    E_BUSY = "E_BUSY"
    E_ESTOP = "E_ESTOP"
    E_TIMEOUT = "E_TIMEOUT"


class ArmRequest(BaseModel):
    """A command to the arm."""

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        json_schema_extra={
            "examples": [{"seq": 7, "verb": "MOVEL", "params": {"x": "350.0", "y": "-20.0", "z": "80.0"}}]
        },
    )

    seq: int = Field(ge=0, le=999_999_999)
    verb: Verb
    params: dict[ParamKey, ParamValue] = Field(default_factory=dict, max_length=12)


class ArmReply(BaseModel):
    """The arm's answer to one request."""

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        json_schema_extra={"examples": [{"seq": 7, "kind": "DONE", "params": {"t": "1.20"}}]},
    )

    seq: int = Field(ge=0, le=999_999_999)
    kind: Literal["ACK", "DONE", "ERR"]
    code: ErrorCode | None = None
    text: str = Field(default="", max_length=200)
    params: dict[ParamKey, ParamValue] = Field(default_factory=dict, max_length=12)


class ArmNotice(BaseModel):
    """An unsolicited line from the arm: an event or a heartbeat."""

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        json_schema_extra={"examples": [{"kind": "EVT", "event": "ESTOP"}, {"kind": "HB", "params": {"t": "12.5"}}]},
    )

    kind: Literal["EVT", "HB"]
    event: Literal["ESTOP", "FAULT", "READY"] | None = None
    params: dict[ParamKey, ParamValue] = Field(default_factory=dict, max_length=12)
