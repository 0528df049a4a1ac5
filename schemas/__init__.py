"""Everything that crosses a process boundary of the ARTgrid service: the pydantic models and the contract tables.

The tables, each the only place its contract is spelled: error codes with their HTTP status and retryability
(:mod:`schemas.errors`), the Zenoh keys with their builders and the one parser (:mod:`schemas.keys`), the arm
verbs and their traits (:mod:`schemas.arm`), the part types (:mod:`schemas.parts`), the build event kinds
(:mod:`schemas.build`), the conventions every `artgrid` command keeps (:mod:`schemas.cli`: exit codes, one-line
errors, option help). Shared file and session helpers: :mod:`schemas.files`, :mod:`schemas.session`. Imports
nothing of the project; holds no logic beyond validation, the tables' look-ups and those helpers.
"""

from schemas._types import (
    CATEGORY_ID_PATTERN,
    CELL_PATTERN,
    MAX_ANGLE,
    MAX_COORD,
    MAX_FRAMES,
    MAX_IMAGE_BYTES,
    MAX_MESSAGE,
    MAX_OBJECTS,
    MAX_SCALE,
    MIN_SCALE,
)
from schemas.arm import MAX_LINE_BYTES, ArmNotice, ArmReply, ArmRequest, ErrorCode, Verb
from schemas.build import BuildEvent, BuildOrder, BuildRequest, BuildState, BuildStatus, Origin, PlannedStep
from schemas.camera import CameraInfo, CameraSettings
from schemas.cells import CategoryInfo, CategoryTree, CellConfig, CellInfo, Ga1Node, LevelParams
from schemas.errors import ERRORS, ErrorSpec
from schemas.objects import AssemblyStep, MTOObject, ObjectPose, SeenObject
from schemas.observe import (
    CandidateOutcome,
    Demonstration,
    ErrorReply,
    Frame,
    ImageData,
    LevelOutcome,
    Mode,
    Observation,
    ObserveReply,
)

__all__ = [
    "CATEGORY_ID_PATTERN",
    "CELL_PATTERN",
    "ERRORS",
    "MAX_ANGLE",
    "MAX_COORD",
    "MAX_FRAMES",
    "MAX_IMAGE_BYTES",
    "MAX_LINE_BYTES",
    "MAX_MESSAGE",
    "MAX_OBJECTS",
    "MAX_SCALE",
    "MIN_SCALE",
    "ArmNotice",
    "ArmReply",
    "ArmRequest",
    "AssemblyStep",
    "BuildEvent",
    "BuildOrder",
    "BuildRequest",
    "BuildState",
    "BuildStatus",
    "CameraInfo",
    "CameraSettings",
    "CandidateOutcome",
    "CategoryInfo",
    "CategoryTree",
    "CellConfig",
    "CellInfo",
    "Demonstration",
    "ErrorCode",
    "ErrorReply",
    "ErrorSpec",
    "Frame",
    "Ga1Node",
    "ImageData",
    "LevelOutcome",
    "LevelParams",
    "MTOObject",
    "Mode",
    "ObjectPose",
    "Observation",
    "ObserveReply",
    "Origin",
    "PlannedStep",
    "SeenObject",
    "Verb",
]
