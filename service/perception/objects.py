"""Object poses: the scene objects callers give and the detected objects the camera path returns.

Anything with ``type``, ``x``, ``y``, ``rotation`` (and optionally ``scale``) attributes, or a
tuple ``(type, x, y, rotation[, scale])``, is accepted wherever objects are taken; the type may
be an id or a name and is resolved through the catalog.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, TypeAlias, runtime_checkable

import numpy as np

from service.perception.catalog import Catalog
from service.perception.errors import InvalidObjectError, UnknownObjectType

__all__ = ["DetectedObject", "ObjectLike", "PoseLike", "Scene", "SceneObject", "to_scene_objects"]

# Generous bounds: far beyond the paper's +-15 %, tight enough to stop a unit mix-up drawing a
# block the size of the workspace.
MIN_SCALE = 0.1
MAX_SCALE = 10.0


@dataclass(frozen=True)
class SceneObject:
    """An object pose in workspace units.

    Parameters
    ----------
    type : int
        Catalog type id.
    x, y : float
        Footprint centroid, x right, y down.
    rotation : float
        Degrees counter-clockwise as seen in the image.
    scale : float
        Uniform size factor relative to the catalog footprint.
    """

    type: int
    x: float
    y: float
    rotation: float = 0.0
    scale: float = 1.0


@dataclass(frozen=True)
class DetectedObject:
    """An object found in an image, in workspace units.

    ``rotation`` is normalised to ``[0, symmetry)`` of its type (0 for a disc). ``confidence``
    in ``[0, 1]`` is the overlap (intersection over union) of the fitted footprint with the
    segmented region, lowered when the region's colour matches the type poorly.
    """

    type: int
    x: float
    y: float
    rotation: float
    scale: float
    confidence: float


#: The objects of one observation as the service carries them from input to network: resolved from an object
#: list or detected in an image.
Scene = Sequence[SceneObject | DetectedObject]


@runtime_checkable
class PoseLike(Protocol):
    """Any object with a type and a pose; ``scale`` is optional."""

    @property
    def type(self) -> int | str: ...

    @property
    def x(self) -> float: ...

    @property
    def y(self) -> float: ...

    @property
    def rotation(self) -> float: ...


ObjectLike: TypeAlias = (
    SceneObject
    | DetectedObject
    | PoseLike
    | tuple[int | str, float, float, float]
    | tuple[int | str, float, float, float, float]
)


def _number(value: object, what: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidObjectError(f"{where}: {what} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise InvalidObjectError(f"{where}: {what} must be finite, got {value!r}")
    return v


def to_scene_object(obj: object, catalog: Catalog, index: int = 0) -> SceneObject:
    """Normalise one object description to a :class:`SceneObject` with a resolved type id."""
    where = f"object #{index}"
    raw: tuple[Any, ...]
    if isinstance(obj, (tuple, list)):
        if len(obj) not in (4, 5):
            raise InvalidObjectError(
                f"{where}: a tuple object must be (type, x, y, rotation[, scale]), got {len(obj)} values"
            )
        raw = tuple(obj) if len(obj) == 5 else (*obj, 1.0)
    elif all(hasattr(obj, a) for a in ("type", "x", "y", "rotation")):
        raw = (obj.type, obj.x, obj.y, obj.rotation, getattr(obj, "scale", 1.0))  # type: ignore[attr-defined]
    else:
        raise InvalidObjectError(
            f"{where}: expected an object with type/x/y/rotation or a tuple, got {type(obj).__name__}"
        )
    try:
        tid = catalog.resolve(raw[0])
    except UnknownObjectType as exc:
        raise UnknownObjectType(f"{where}: {exc}") from None
    x = _number(raw[1], "x", where)
    y = _number(raw[2], "y", where)
    rot = _number(raw[3], "rotation", where)
    scale = _number(raw[4], "scale", where)
    if not MIN_SCALE <= scale <= MAX_SCALE:
        raise InvalidObjectError(f"{where}: scale must be in [{MIN_SCALE}, {MAX_SCALE}], got {scale!r}")
    return SceneObject(tid, x, y, rot, scale)


def to_scene_objects(objects: Iterable[object], catalog: Catalog) -> list[SceneObject]:
    """Normalise an iterable of object descriptions; errors name the offending object's index."""
    if isinstance(objects, (str, bytes, bytearray)) or not isinstance(objects, Iterable):
        raise InvalidObjectError(f"objects must be a list of objects, got {type(objects).__name__}")
    return [to_scene_object(o, catalog, i) for i, o in enumerate(objects)]
