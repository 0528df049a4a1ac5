"""Build orders for the robot bridge, and the progress it reports."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas._types import MAX_OBJECTS, CategoryId, CellName, Coordinate, ShortText
from schemas.objects import AssemblyStep, ObjectPose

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


class BuildOrder(BaseModel):
    """Assemble a learned structure from loose parts.

    ``assembly_sequence`` comes from an observe reply (or a category); ``parts`` are the loose parts in the supply
    area, in workspace units (the ``objects`` of an observe reply of the supply area). The structure is built with
    its registered frame shifted by ``origin`` minus the grid centre, or at the steps' observation frame when
    ``origin`` is None.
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
    order_id: str = Field(default="build", pattern=r"^[A-Za-z0-9][A-Za-z0-9_.:-]{0,63}$")
    category: CategoryId | None = None
    assembly_sequence: list[AssemblyStep] = Field(min_length=1, max_length=MAX_OBJECTS)
    parts: list[ObjectPose] = Field(max_length=MAX_OBJECTS)
    origin: tuple[Coordinate, Coordinate] | None = None
    dry_run: bool = False

    @model_validator(mode="after")
    def _steps_numbered(self) -> BuildOrder:
        steps = [s.step for s in self.assembly_sequence]
        if steps != list(range(1, len(steps) + 1)):
            raise ValueError(f"assembly_sequence steps must be numbered 1..{len(steps)} in order, got {steps}")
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
    kind: Literal[
        "accepted", "planned", "step_started", "step_done", "reconnecting", "resumed", "done", "aborted", "failed"
    ]
    step: int | None = Field(default=None, ge=0)
    of: int | None = Field(default=None, ge=0)
    message: ShortText = ""
