"""Observations sent to the service and the replies it gives."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Base64Bytes, BaseModel, ConfigDict, Field, model_validator

from schemas._types import (
    MAX_FRAMES,
    MAX_IMAGE_BYTES,
    MAX_MESSAGE,
    MAX_OBJECTS,
    CategoryId,
    CellName,
    Coordinate,
    StrictIndex,
    Unit,
)
from schemas.objects import AssemblyStep, MTOObject, ObjectPose, SeenObject

Mode = Literal["learn", "recognize"]
ImageEncoding = Literal["image/png", "image/jpeg"]

_LEVEL_EXAMPLE: Any = {
    "category": 3,
    "resonance": 0.71,
    "gain": 0.05,
    "score": 0.76,
    "vigilance": 0.58,
    "created": False,
    "passed": True,
}

_SCENE_EXAMPLE: Any = [
    {"type": "beam", "x": 100.0, "y": 110.0, "rotation": 0.0},
    {"type": "cube", "x": 90.0, "y": 90.0, "rotation": 0.0},
    {"type": "cube", "x": 110.0, "y": 90.0, "rotation": 0.0},
]


class ImageData(BaseModel):
    """An encoded camera image carried inside JSON (base64)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"encoding": "image/png", "data": "iVBORw0KGgo="}]},
    )

    encoding: ImageEncoding = "image/png"
    data: Base64Bytes = Field(max_length=MAX_IMAGE_BYTES, description="PNG or JPEG bytes, base64-encoded.")


class Observation(BaseModel):
    """One scene for a cell: an object list or an image, to learn from or only to recognize.

    ``sequence`` is the assembly order as indices into ``objects`` (only with an object list: the order of
    detected objects in an image is not known to the sender; use a demonstration for images).
    """

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [{"cell": "cell-1", "mode": "learn", "objects": _SCENE_EXAMPLE, "sequence": [0, 1, 2]}]
        },
    )

    cell: CellName = "default"
    mode: Mode = "learn"
    objects: list[ObjectPose] | None = Field(default=None, max_length=MAX_OBJECTS)
    image: ImageData | None = None
    sequence: list[StrictIndex] | None = Field(default=None, max_length=MAX_OBJECTS)

    @model_validator(mode="after")
    def _one_source(self) -> Observation:
        if (self.objects is None) == (self.image is None):
            raise ValueError("give exactly one of 'objects' or 'image'")
        if self.sequence is not None:
            if self.objects is None:
                raise ValueError("'sequence' refers to 'objects'; it cannot go with an image")
            n = len(self.objects)
            bad = [i for i in self.sequence if not 0 <= i < n]
            if bad:
                raise ValueError(f"'sequence' refers to missing objects {bad} (there are {n} objects)")
            if len(set(self.sequence)) != len(self.sequence):
                raise ValueError("'sequence' names an object more than once")
        return self


class Frame(BaseModel):
    """One frame of a demonstration: the whole scene at that moment."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"objects": _SCENE_EXAMPLE[:1]}]})

    objects: list[ObjectPose] | None = Field(default=None, max_length=MAX_OBJECTS)
    image: ImageData | None = None

    @model_validator(mode="after")
    def _one_source(self) -> Frame:
        if (self.objects is None) == (self.image is None):
            raise ValueError("a frame gives exactly one of 'objects' or 'image'")
        return self


class Demonstration(BaseModel):
    """An assembly shown frame by frame; the order in which objects appear becomes the stored sequence."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "cell": "cell-1",
                    "frames": [
                        {"objects": _SCENE_EXAMPLE[:1]},
                        {"objects": _SCENE_EXAMPLE[:2]},
                        {"objects": _SCENE_EXAMPLE},
                    ],
                }
            ]
        },
    )

    cell: CellName = "default"
    mode: Mode = "learn"
    frames: list[Frame] = Field(min_length=1, max_length=MAX_FRAMES)


class LevelOutcome(BaseModel):
    """What one level (Ga1 or Ga2) decided; the names are those of the network's result."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [_LEVEL_EXAMPLE]},
    )

    category: CategoryId | None = Field(description="Resonating (or best, in recognize) category; None if none.")
    resonance: Unit = Field(description="m = |I ^ W| / |I v W| before the RAS gain.")
    gain: float = Field(allow_inf_nan=False, ge=-1.0, le=1.0, description="m' - m, added by the RAS.")
    score: Unit = Field(description="m' = m + gain, tested against the vigilance.")
    vigilance: Unit
    created: bool
    passed: bool


class CandidateOutcome(BaseModel):
    """A ranked runner-up of a level's search."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [{"category": 5, "resonance": 0.52, "gain": -0.02, "score": 0.5, "passed": False}]
        },
    )

    category: CategoryId
    resonance: Unit
    gain: float = Field(allow_inf_nan=False, ge=-1.0, le=1.0)
    score: Unit
    passed: bool


class ObserveReply(BaseModel):
    """The service's answer to one observation."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "cell": "cell-1",
                    "observation_id": 12,
                    "mode": "learn",
                    "cell_created": False,
                    "recognized": True,
                    "ga1": _LEVEL_EXAMPLE,
                    "ga2": {
                        "category": 4,
                        "resonance": 0.83,
                        "gain": 0.03,
                        "score": 0.86,
                        "vigilance": 0.81,
                        "created": False,
                        "passed": True,
                    },
                    "ga1_candidates": [],
                    "ga2_candidates": [],
                    "objects": [],
                    "offset": [0.0, 0.0],
                    "mto": [],
                    "assembly_sequence": [],
                }
            ]
        },
    )

    cell: CellName
    observation_id: int | None = Field(ge=0, description="Row of the observation log (learn mode), else None.")
    mode: Mode
    cell_created: bool = Field(description="True when this observation created the cell with default settings.")
    recognized: bool = Field(description="Both levels passed vigilance with existing categories.")
    ga1: LevelOutcome
    ga2: LevelOutcome
    ga1_candidates: list[CandidateOutcome] = Field(default_factory=list, max_length=64)
    ga2_candidates: list[CandidateOutcome] = Field(default_factory=list, max_length=64)
    objects: list[SeenObject] = Field(max_length=MAX_OBJECTS, description="The objects seen, observation frame.")
    offset: tuple[Coordinate, Coordinate] = Field(
        description="(dx, dy) added to observation coordinates to reach the registered frame."
    )
    mto: list[MTOObject] = Field(max_length=4 * MAX_OBJECTS)
    assembly_sequence: list[AssemblyStep] = Field(max_length=4 * MAX_OBJECTS)
    disappeared: list[SeenObject] = Field(
        default_factory=list, max_length=MAX_OBJECTS, description="Demonstrations: objects that vanished."
    )
    served_by: str | None = Field(default=None, max_length=128, description="Instance that answered.")


class ErrorReply(BaseModel):
    """Every error the service returns, over REST or Zenoh."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [{"error": "bad_input", "message": "objects.0.x: Input should be a finite number"}]
        },
    )

    error: str = Field(max_length=64)
    message: str = Field(max_length=MAX_MESSAGE)
    detail: list[dict[str, str]] | None = None


__all__ = [
    "CandidateOutcome",
    "Demonstration",
    "ErrorReply",
    "Frame",
    "ImageData",
    "LevelOutcome",
    "Mode",
    "Observation",
    "ObserveReply",
]
