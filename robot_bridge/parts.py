"""What the bridge and the simulated arm know about the parts: rotational symmetry and grasp height.

The table of the design's types is :mod:`schemas.parts` (the service's catalog draws their footprints); the arm
side needs only how a part may be turned without changing it (to minimise wrist turns) and where a gripper takes
it. Unknown types are treated as asymmetric (a full 360-degree turn), which is always safe.
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.parts import DEFAULT_HEIGHT_MM
from schemas.parts import PART_TYPES as DESIGN_TYPES

__all__ = ["PART_TYPES", "PartType", "angle_diff", "part_type", "symmetric_rotation_error"]


@dataclass(frozen=True)
class PartType:
    """A part type as the arm sees it.

    ``symmetry`` is the smallest turn, in degrees, that maps the footprint onto itself (0: any turn, a disc).
    ``height_mm`` is the block's height; the gripper takes it at half height.
    """

    id: int
    name: str
    symmetry: float
    height_mm: float = DEFAULT_HEIGHT_MM

    @property
    def grasp_z(self) -> float:
        return self.height_mm / 2.0


#: The design's part types (:data:`schemas.parts.PART_TYPES`) by id.
PART_TYPES: dict[int, PartType] = {p.id: PartType(p.id, p.name, p.symmetry_deg, p.height_mm) for p in DESIGN_TYPES}


def part_type(type_id: int) -> PartType:
    """The part type for ``type_id``; unknown ids get an asymmetric 40 mm block."""
    return PART_TYPES.get(type_id, PartType(type_id, f"type-{type_id}", 360.0))


def angle_diff(a: float, b: float, period: float = 360.0) -> float:
    """``a - b`` wrapped into ``[-period/2, period/2)``; a period of 0 means every angle is the same (returns 0)."""
    if period <= 0:
        return 0.0
    return (a - b + period / 2.0) % period - period / 2.0


def symmetric_rotation_error(a: float, b: float, type_id: int) -> float:
    """Absolute rotation difference of two poses of a part, modulo the part's symmetry, in degrees."""
    return abs(angle_diff(a, b, part_type(type_id).symmetry))
