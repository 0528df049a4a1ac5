"""The part (object) types of the design: the one table the service's catalog and the robot bridge both read.

Each type has a numeric id (used in object lists, MTOs and build orders) and a unique lower-case name (accepted
wherever an id is); the footprint (shape, size at scale 1, colour in synthetic images) is what the service's
perception draws and detects, the rotational symmetry and height are what the arm side needs. A service with a
custom catalog file (``service.perception.catalog``) may define other types; the bridge treats a type it does not
know as an asymmetric 40 mm block, which is always safe.

>>> [(p.id, p.name) for p in PART_TYPES]
[(100, 'cube'), (101, 'beam'), (102, 'cylinder'), (103, 'prism')]
>>> part_by_name("beam").symmetry_deg
180.0
"""

from __future__ import annotations

import math
from typing import Final, Literal, NamedTuple

__all__ = ["DEFAULT_HEIGHT_MM", "PART_TYPES", "PartSpec", "Shape", "part_by_id", "part_by_name"]

Shape = Literal["square", "rectangle", "disc", "triangle"]
#: Height of a block, in millimetres, when a type does not say.
DEFAULT_HEIGHT_MM: Final = 40.0


class PartSpec(NamedTuple):
    """One part type.

    Attributes
    ----------
    id, name
        Type id and unique lower-case name.
    shape, size
        Footprint shape and its extent at rotation 0 and scale 1, ``(along x, along y)``, workspace units.
    colour
        Fill colour in synthetic images, RGB 0-255.
    symmetry_deg
        Smallest turn, in degrees, that maps the footprint onto itself (0: any turn, a disc).
    height_mm
        The block's height; a gripper takes it at half height.
    """

    id: int
    name: str
    shape: Shape
    size: tuple[float, float]
    colour: tuple[int, int, int]
    symmetry_deg: float
    height_mm: float = DEFAULT_HEIGHT_MM


_TRIANGLE_SIDE: Final = 24.0

#: The four blocks of the design.
PART_TYPES: Final[tuple[PartSpec, ...]] = (
    PartSpec(100, "cube", "square", (20.0, 20.0), (220, 40, 40), 90.0),
    PartSpec(101, "beam", "rectangle", (40.0, 20.0), (40, 80, 220), 180.0),
    PartSpec(102, "cylinder", "disc", (20.0, 20.0), (40, 170, 60), 0.0),
    PartSpec(103, "prism", "triangle", (_TRIANGLE_SIDE, _TRIANGLE_SIDE * math.sqrt(3.0) / 2.0), (235, 200, 40), 120.0),
)
_BY_ID: Final = {p.id: p for p in PART_TYPES}
_BY_NAME: Final = {p.name: p for p in PART_TYPES}


def part_by_id(type_id: int) -> PartSpec | None:
    """The design's type with id ``type_id``, or None."""
    return _BY_ID.get(type_id)


def part_by_name(name: str) -> PartSpec | None:
    """The design's type named ``name`` (any case), or None."""
    return _BY_NAME.get(name.lower())
