"""Build orders for the robot bridge, and the progress it reports."""

from __future__ import annotations

from typing import Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas._types import (
    MAX_OBJECTS,
    Angle,
    CategoryId,
    CellName,
    Coordinate,
    ShortText,
    StrictAngle,
    StrictBool,
    StrictCategoryId,
    StrictCoordinate,
)
from schemas.objects import AssemblyStep, ObjectPose
from schemas.observe import ImageData

ORDER_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.:-]{0,63}$"
#: What a build order's state can be, as the service tracks it from the bridge's events.
BuildState = Literal["planned", "sent", "accepted", "running", "done", "failed", "aborted"]

#: What a :class:`BuildEvent` reports, in the order a build meets them (``reconnecting``/``resumed`` only when the
#: arm link drops; one of ``done``, ``aborted``, ``failed`` ends every order).
EventKind = Literal[
    "accepted", "planned", "step_started", "step_done", "reconnecting", "resumed", "done", "aborted", "failed"
]
#: Every event kind, in that order.
EVENT_KINDS: tuple[EventKind, ...] = get_args(EventKind)

_STEP: Any = {
    "step": 1,
    "mto_index": 0,
    "type": 101,
    "x": 100.0,
    "y": 110.0,
    "rotation": 0.0,
    "x_obs": 100.0,
    "y_obs": 110.0,
    "activity": 1.0,
}


class PlannedStep(BaseModel):
    """One step of a planned order: which loose part (index into ``parts``) goes to which pose (workspace)."""

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        json_schema_extra={"examples": [{"step": 1, "part": 0, "x": 100.0, "y": 110.0, "rotation": 0.0}]},
    )

    step: int = Field(ge=1, le=MAX_OBJECTS)
    part: int = Field(ge=0, lt=MAX_OBJECTS)
    x: Coordinate
    y: Coordinate
    rotation: Angle = 0.0


class BuildOrder(BaseModel):
    """Assemble a learned structure from loose parts.

    ``assembly_sequence`` comes from an observe reply (or a category); ``parts`` are the loose parts in the supply
    area, in workspace units (the ``objects`` of an observe reply of the supply area). The structure is built with
    its registered frame shifted by ``origin`` minus the grid centre, or at the steps' observation frame when
    ``origin`` is None.

    ``plan`` is what the service planned (``POST /cells/{cell}/build``): for each step the index of the part it
    takes and the pose it goes to (workspace units). The bridge then builds exactly that and only checks it;
    without a plan (an order written by hand) the bridge matches parts and maps poses itself.
    """

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "cell": "cell-1",
                    "order_id": "build-1",
                    "category": 4,
                    "assembly_sequence": [_STEP],
                    "parts": [{"type": 101, "x": 20.0, "y": 180.0, "rotation": 30.0}],
                    "origin": None,
                    "dry_run": False,
                }
            ]
        },
    )

    cell: CellName = "default"
    order_id: str = Field(default="build", pattern=ORDER_ID_PATTERN)
    category: CategoryId | None = None
    assembly_sequence: list[AssemblyStep] = Field(min_length=1, max_length=MAX_OBJECTS)
    parts: list[ObjectPose] = Field(max_length=MAX_OBJECTS)
    origin: tuple[Coordinate, Coordinate] | None = None
    dry_run: bool = False
    plan: list[PlannedStep] | None = Field(default=None, max_length=MAX_OBJECTS)

    @model_validator(mode="after")
    def _steps_numbered(self) -> BuildOrder:
        steps = [s.step for s in self.assembly_sequence]
        if steps != list(range(1, len(steps) + 1)):
            raise ValueError(f"assembly_sequence steps must be numbered 1..{len(steps)} in order, got {steps}")
        if self.plan is not None:
            if [p.step for p in self.plan] != steps:
                raise ValueError(f"plan must have one entry per step, numbered 1..{len(steps)} in order")
            used = [p.part for p in self.plan]
            if len(set(used)) != len(used) or any(i >= len(self.parts) for i in used):
                raise ValueError(f"plan parts must be distinct indices into parts (0..{len(self.parts) - 1})")
        return self


class Origin(BaseModel):
    """Where to build: the structure's centre (the centroid of its parts) goes to (x, y), turned by rotation."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, json_schema_extra={"examples": [{"x": 100.0, "y": 100.0, "rotation": 0.0}]}
    )

    x: StrictCoordinate
    y: StrictCoordinate
    rotation: StrictAngle = 0.0


class BuildRequest(BaseModel):
    """``POST /cells/{cell}/build``: what to build, from which parts, where.

    The structure is a Ga2 ``category`` id, or a scene to recognize first (``objects`` or ``image``; the
    recognized Ga2 category is built). The loose parts are an object list (``parts``) or an image of the supply
    area (``parts_image``, detected like an observation). ``origin`` defaults to where the recognized structure
    stands, or, for a category id, to the service's build area. ``publish`` false only plans (nothing is sent to
    the bridge); ``dry_run`` is passed to the bridge (it prints the commands and moves nothing).
    """

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "category": 1,
                    "parts": [
                        {"type": "beam", "x": 20.0, "y": 180.0, "rotation": 30.0},
                        {"type": "cube", "x": 170.0, "y": 20.0},
                        {"type": "cube", "x": 180.0, "y": 60.0},
                    ],
                    "origin": {"x": 100.0, "y": 100.0, "rotation": 0.0},
                }
            ]
        },
    )

    category: StrictCategoryId | None = None
    objects: list[ObjectPose] | None = Field(default=None, max_length=MAX_OBJECTS)
    image: ImageData | None = None
    parts: list[ObjectPose] | None = Field(default=None, max_length=MAX_OBJECTS)
    parts_image: ImageData | None = None
    origin: Origin | None = None
    order_id: str | None = Field(default=None, pattern=ORDER_ID_PATTERN)
    publish: StrictBool = True
    dry_run: StrictBool = False

    @model_validator(mode="after")
    def _one_of_each(self) -> BuildRequest:
        given = [n for n in ("category", "objects", "image") if getattr(self, n) is not None]
        if len(given) != 1:
            raise ValueError(f"name the structure by exactly one of category, objects, image (got {given or 'none'})")
        parts = [n for n in ("parts", "parts_image") if getattr(self, n) is not None]
        if len(parts) != 1:
            raise ValueError(f"give the loose parts as exactly one of parts, parts_image (got {parts or 'none'})")
        return self


class BuildEvent(BaseModel):
    """Progress of a build, published on `artgrid/<cell>/arm/events` and written to the bridge's log."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [{"order_id": "build-1", "cell": "cell-1", "kind": "step_done", "step": 1, "of": 3}]
        },
    )

    order_id: str = Field(max_length=64)
    cell: CellName
    kind: EventKind
    step: int | None = Field(default=None, ge=0)
    of: int | None = Field(default=None, ge=0)
    message: ShortText = ""


class BuildStatus(BaseModel):
    """``GET /cells/{cell}/builds/{order_id}``: how far a planned order got, from the bridge's events."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {"order_id": "build-1", "cell": "cell-1", "category": 1, "state": "running", "steps_done": 1, "of": 3}
            ]
        },
    )

    order_id: str = Field(max_length=64)
    cell: CellName
    category: CategoryId | None = None
    state: BuildState
    steps_done: int = Field(default=0, ge=0)
    of: int = Field(ge=0)
    error: ShortText | None = None
    events: list[BuildEvent] = Field(default_factory=list, max_length=100)
