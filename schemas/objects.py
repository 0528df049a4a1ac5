"""Objects on the table: what a client sends and what the service saw."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from schemas._types import (
    Angle,
    Coordinate,
    Scale,
    StrictAngle,
    StrictCoordinate,
    StrictScale,
    TypeId,
    TypeRef,
    Unit,
)


class ObjectPose(BaseModel):
    """One object of a scene, in workspace units (x right, y down, rotation counter-clockwise in degrees)."""

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        json_schema_extra={"examples": [{"type": "cube", "x": 90.0, "y": 100.0, "rotation": 0.0}]},
    )

    type: TypeRef
    x: StrictCoordinate
    y: StrictCoordinate
    rotation: StrictAngle = 0.0
    scale: StrictScale = 1.0


class SeenObject(BaseModel):
    """An object as the service understood it: type resolved to its id, with detection confidence."""

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        json_schema_extra={
            "examples": [
                {"type": 100, "name": "cube", "x": 90.0, "y": 100.0, "rotation": 0.0, "scale": 1.0, "confidence": 1.0}
            ]
        },
    )

    type: TypeId
    name: str = Field(max_length=64)
    x: Coordinate
    y: Coordinate
    rotation: Angle = 0.0
    scale: Scale = 1.0
    confidence: Unit = 1.0
    #: Detected below the cell's confidence threshold (recognize answers; learning refuses the image).
    doubtful: bool = False


class MTOObject(BaseModel):
    """One row of a category's object matrix (MTO), in the registered (centred) frame."""

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        json_schema_extra={
            "examples": [{"index": 0, "type": 100, "x": 91.8, "y": 127.5, "rotation": 2.6, "activity": 0.72}]
        },
    )

    index: int = Field(ge=0)
    type: TypeId
    x: Coordinate
    y: Coordinate
    rotation: Angle
    activity: Unit


class AssemblyStep(BaseModel):
    """One step of a stored assembly sequence: which object goes where, in both frames.

    ``x``/``y`` are in the registered frame of the category (structure centred on the grid centre);
    ``x_obs``/``y_obs`` are the same place in the frame of the observation that produced the reply
    (registered minus the reply's offset), so a robot can rebuild the structure where it was seen.
    """

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        json_schema_extra={
            "examples": [
                {
                    "step": 1,
                    "mto_index": 0,
                    "type": 101,
                    "x": 100.0,
                    "y": 110.0,
                    "rotation": 0.0,
                    "x_obs": 60.0,
                    "y_obs": 150.0,
                    "activity": 1.0,
                }
            ]
        },
    )

    step: int = Field(ge=1)
    mto_index: int = Field(ge=0)
    type: TypeId
    x: Coordinate
    y: Coordinate
    rotation: Angle
    x_obs: Coordinate
    y_obs: Coordinate
    activity: Unit = 1.0
