"""Demonstrations: a teacher adds blocks frame by frame; the order of appearance is the sequence.

Each frame is reduced to objects (detected from an image, or given as an object list). Objects
are tracked from frame to frame by optimal assignment (Hungarian method) on centre distance,
only between objects of the same type and within ``gate`` workspace units. A frame object with
no partner is a new block; a tracked block with no partner has disappeared (it is reported, and
if something of its type shows up again later it counts as a new block). A frame that neither
adds nor removes anything is ignored; tracked blocks still take their latest pose from it, so
small nudges during the demonstration end up in the final scene.

Blocks added in the same frame are ordered by y, then x (top to bottom, left to right in the
image), then type id.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from service.perception.calibration import Calibration
from service.perception.catalog import Catalog
from service.perception.detection import detect
from service.perception.errors import EmptySceneError, InvalidObjectError, UnknownObjectType
from service.perception.imageio import DEFAULT_LIMITS, ImageLimits
from service.perception.objects import DetectedObject, SceneObject, to_scene_objects

__all__ = ["DEFAULT_GATE", "Demonstration", "Disappearance", "sequence_from_frames"]

DEFAULT_GATE = 10.0
"""Largest centre displacement (workspace units) between frames for one block: half a cube."""

Frame = bytes | bytearray | memoryview | np.ndarray | Iterable[object]
TrackedObject = SceneObject | DetectedObject


@dataclass(frozen=True)
class Disappearance:
    """A block that was present in an earlier frame and missing from ``frame``."""

    frame: int
    object: TrackedObject


@dataclass(frozen=True)
class Demonstration:
    """What a demonstration produced.

    Attributes
    ----------
    objects : tuple
        The final scene: the blocks present in the last frame, with their latest poses, in the
        order they appeared.
    sequence : tuple of int
        Indices into ``objects`` in assembly order. Because ``objects`` is in order of
        appearance this is ``0 .. n-1``; it is kept explicit so consumers never rely on it.
    frames : tuple of int
        For each entry of ``objects``, the frame index in which it first appeared.
    disappeared : tuple of Disappearance
        Blocks that vanished, with the first frame in which each was missing.
    ignored_frames : tuple of int
        Frames that added and removed nothing.
    """

    objects: tuple[TrackedObject, ...]
    sequence: tuple[int, ...]
    frames: tuple[int, ...]
    disappeared: tuple[Disappearance, ...]
    ignored_frames: tuple[int, ...]


@dataclass
class _Track:
    obj: TrackedObject
    first_frame: int


def _is_image(frame: object) -> bool:
    return isinstance(frame, (bytes, bytearray, memoryview, np.ndarray))


def _frame_objects(
    frame: object, index: int, calibration: Calibration | None, catalog: Catalog, limits: ImageLimits
) -> list[TrackedObject]:
    if _is_image(frame):
        return list(detect(frame, calibration, catalog, limits=limits))  # type: ignore[arg-type]
    if isinstance(frame, (str, dict)) or not isinstance(frame, Iterable):
        raise InvalidObjectError(
            f"frame {index}: expected image bytes, a BGR array or a list of objects, got {type(frame).__name__}"
        )
    try:
        return list(to_scene_objects(frame, catalog))
    except (InvalidObjectError, UnknownObjectType) as exc:
        raise type(exc)(f"frame {index}: {exc}") from None


def _order_key(o: TrackedObject) -> tuple[float, float, int]:
    return (round(o.y, 6), round(o.x, 6), o.type)


def sequence_from_frames(
    frames: Sequence[Frame],
    calibration: Calibration | None = None,
    catalog: Catalog | None = None,
    *,
    gate: float = DEFAULT_GATE,
    limits: ImageLimits = DEFAULT_LIMITS,
) -> Demonstration:
    """Recover the assembly sequence of a demonstration.

    Parameters
    ----------
    frames : sequence
        Ordered frames; each is PNG/JPEG bytes, an HxWx3 BGR ``uint8`` array, or a list of
        objects (as accepted by :func:`render`). Kinds may be mixed.
    calibration : Calibration, optional
        Used for image frames.
    catalog : Catalog, optional
        Defaults to :meth:`Catalog.default`.
    gate : float
        Largest centre displacement between consecutive frames for one block.
    limits : ImageLimits
        Image size limits.

    Raises
    ------
    EmptySceneError
        No frames, or no block present at the end of the demonstration.
    """
    if _is_image(frames) or isinstance(frames, (str, dict)) or not isinstance(frames, Sequence):
        raise InvalidObjectError(f"frames must be a list of frames, got {type(frames).__name__}")
    if len(frames) == 0:
        raise EmptySceneError("a demonstration needs at least one frame; got none")
    if not gate > 0:
        raise InvalidObjectError(f"gate must be positive, got {gate!r}")
    cat = catalog or Catalog.default()

    # The list order of tracks is the order of appearance.
    tracks: list[_Track] = []
    alive: list[int] = []
    disappeared: list[Disappearance] = []
    ignored: list[int] = []
    for f, frame in enumerate(frames):
        objs = _frame_objects(frame, f, calibration, cat, limits)
        matched_obj: set[int] = set()
        matched_track: set[int] = set()
        if alive and objs:
            cost = np.full((len(alive), len(objs)), 1e9)
            for a, ti in enumerate(alive):
                prev = tracks[ti].obj
                for b, o in enumerate(objs):
                    if o.type == prev.type:
                        cost[a, b] = float(np.hypot(o.x - prev.x, o.y - prev.y))
            rows, cols = linear_sum_assignment(cost)
            for a, b in zip(rows, cols, strict=True):
                if cost[a, b] <= gate:
                    tracks[alive[a]].obj = objs[b]
                    matched_obj.add(int(b))
                    matched_track.add(alive[a])
        lost = [ti for ti in alive if ti not in matched_track]
        for ti in lost:
            disappeared.append(Disappearance(f, tracks[ti].obj))
        alive = [ti for ti in alive if ti in matched_track]
        new = sorted((o for b, o in enumerate(objs) if b not in matched_obj), key=_order_key)
        for o in new:
            tracks.append(_Track(o, f))
            alive.append(len(tracks) - 1)
        if not new and not lost:
            ignored.append(f)

    final = sorted(alive)
    if not final:
        raise EmptySceneError("the demonstration ends with no objects in the scene")
    objects = tuple(tracks[ti].obj for ti in final)
    first = tuple(tracks[ti].first_frame for ti in final)
    return Demonstration(
        objects=objects,
        sequence=tuple(range(len(objects))),
        frames=first,
        disappeared=tuple(disappeared),
        ignored_frames=tuple(ignored),
    )
