"""Constrained field types shared by every model.

Every number that crosses a process boundary is finite and bounded, every string and list is bounded, and cell
names match a pattern that is safe in a URL path, a file name and a Zenoh key expression.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, Strict, StringConstraints

#: Largest workspace coordinate accepted, in workspace units (the workspace is 200 x 200; this leaves room for
#: supply areas and calibrated images while still rejecting absurd values).
MAX_COORD = 10_000.0
#: Largest rotation accepted, in degrees either way.
MAX_ANGLE = 3600.0
#: Smallest and largest object scale accepted.
MIN_SCALE = 0.25
MAX_SCALE = 4.0
#: Largest number of objects in one scene.
MAX_OBJECTS = 256
#: Largest number of frames in one demonstration.
MAX_FRAMES = 64
#: Largest encoded image accepted inside JSON (bytes, before base64).
MAX_IMAGE_BYTES = 20 * 1024 * 1024

#: Longest ``ErrorReply.message``; senders cut longer messages.
MAX_MESSAGE = 4000

CELL_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$"
#: A category id written out (a REST path segment, a Zenoh ``?id=`` parameter): ASCII digits only, so ``²``,
#: ``٣``, ``+1``, ``1_0`` or `` 1`` are no ids.
CATEGORY_ID_PATTERN = r"^[0-9]{1,10}$"
TYPE_NAME_PATTERN = r"^[a-z][a-z0-9_-]{0,31}$"

CellName = Annotated[
    str,
    StringConstraints(pattern=CELL_PATTERN),
    Field(description="Cell (robot workcell) name: 1-64 of A-Z a-z 0-9 _ -, starting with a letter or digit."),
]
Coordinate = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_COORD, le=MAX_COORD)]
Angle = Annotated[
    float,
    Field(allow_inf_nan=False, ge=-MAX_ANGLE, le=MAX_ANGLE, description="Degrees, counter-clockwise in the image."),
]
Unit = Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=1.0)]
Signed = Annotated[float, Field(allow_inf_nan=False, ge=-1.0, le=1.0)]
Scale = Annotated[float, Field(allow_inf_nan=False, ge=MIN_SCALE, le=MAX_SCALE)]
TypeId = Annotated[int, Field(ge=0, le=65_535)]
TypeName = Annotated[str, StringConstraints(pattern=TYPE_NAME_PATTERN)]
#: Inputs take numbers as numbers: no "100" for 100 and no true for 1 (pydantic's lax mode would coerce both).
StrictTypeId = Annotated[TypeId, Strict()]
StrictCoordinate = Annotated[Coordinate, Strict()]
StrictAngle = Annotated[Angle, Strict()]
StrictScale = Annotated[Scale, Strict()]
StrictIndex = Annotated[int, Strict(), Field(ge=0)]
StrictUnit = Annotated[Unit, Strict()]
StrictBool = Annotated[bool, Strict()]
StrictReal = Annotated[float, Strict(), Field(allow_inf_nan=False)]
StrictCategoryId = Annotated[int, Strict(), Field(ge=0, le=2**31 - 1)]
TypeRef = Annotated[
    StrictTypeId | TypeName,
    Field(description="Object type, by catalog id (e.g. 100) or name (e.g. 'cube')."),
]
CategoryId = Annotated[int, Field(ge=0, le=2**31 - 1)]
ShortText = Annotated[str, StringConstraints(max_length=1000)]
