"""Messages of the arm link (UTF-8 lines of at most 254 bytes over TCP).

Requests are ``<seq> <VERB> k=v ...``; replies ``<seq> ACK``, ``<seq> DONE [k=v ...]`` or
``<seq> ERR <CODE> <text>``; unsolicited notices ``* EVT ESTOP|FAULT|READY`` and heartbeats ``* HB t=...``.
Units are millimetres and degrees in the robot base frame. These models only validate; the framing and the
line codec live in ``robot_bridge``.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Literal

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
