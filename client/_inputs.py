"""Turning what a caller hands the client (tuples, dicts, paths, bytes) into the ``schemas`` wire models.

Everything is validated here, before anything is sent, so a typo fails fast with :class:`InvalidInput` and a
learning event is never spent on a request the service would refuse.

The service takes numbers strictly (no ``"100"`` for 100, no ``true`` for 1), so numbers computed with numpy
(``numpy.int64`` type ids and indices, ``numpy.float32`` coordinates) are turned into the Python numbers they
hold first (:func:`plain`); a ``numpy.bool_`` stays a boolean and is refused where a number is due.
"""

from __future__ import annotations

import base64
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeAlias, get_args

from pydantic import ValidationError

from client._exceptions import InvalidInput
from schemas import CELL_PATTERN, CellConfig, Frame, ImageData, Mode, ObjectPose, Observation

__all__ = [
    "FrameLike",
    "ImageLike",
    "ObjectLike",
    "check_cell",
    "coerce_config",
    "coerce_frame",
    "coerce_objects",
    "frame_with_image",
    "image_bytes",
    "image_type",
    "plain",
]

#: One object: a model, a dict of its fields, or a tuple ``(type, x, y[, rotation[, scale]])``.
ObjectLike: TypeAlias = ObjectPose | Mapping[str, Any] | tuple[Any, ...]
#: An encoded PNG/JPEG image, or the path of one.
ImageLike: TypeAlias = bytes | bytearray | memoryview | str | os.PathLike[str]
#: One demonstration frame: an object list, an image, or a ``schemas.Frame`` (or a dict shaped like one).
FrameLike: TypeAlias = Sequence[ObjectLike] | ImageLike | Frame | Mapping[str, Any]

_CELL_RE = re.compile(CELL_PATTERN)
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8\xff"
_POSE_FIELDS = ("type", "x", "y", "rotation", "scale")


def _invalid(message: str, exc: ValidationError | None = None) -> InvalidInput:
    detail = None
    if exc is not None:
        detail = [{"loc": ".".join(str(p) for p in e["loc"]), "msg": e["msg"]} for e in exc.errors()]
    return InvalidInput.before_sending(message, detail=detail)


def _describe(exc: ValidationError) -> str:
    first = exc.errors()[0]
    loc = ".".join(str(p) for p in first["loc"])
    more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
    return f"{loc + ': ' if loc else ''}{first['msg']}{more}"


def check_cell(cell: str) -> str:
    """Return ``cell`` if it is a valid cell name, else raise :class:`InvalidInput`.

    A name outside the pattern would change the URL path (``a/b``) rather than be refused, so it is checked
    on the client.
    """
    if not isinstance(cell, str) or not _CELL_RE.match(cell):
        raise _invalid(f"invalid cell name {cell!r}: use 1-64 of A-Z a-z 0-9 _ -, starting with a letter or digit")
    return cell


def plain(value: Any) -> Any:
    """``value`` with numpy scalars (at any depth of dicts, lists and tuples) as Python scalars.

    Examples
    --------
    >>> import numpy as np
    >>> plain({"type": np.int64(100), "x": np.float32(90.5), "seq": (np.int16(0),)})
    {'type': 100, 'x': 90.5, 'seq': (0,)}
    """
    if type(value).__module__ == "numpy" and getattr(value, "shape", None) == () and hasattr(value, "item"):
        return value.item()
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return tuple(plain(v) for v in value)
    if isinstance(value, list):
        return [plain(v) for v in value]
    return value


def _coerce_object(obj: object, index: int) -> ObjectPose:
    if isinstance(obj, ObjectPose):
        return obj
    obj = plain(obj)
    try:
        if isinstance(obj, Mapping):
            return ObjectPose.model_validate(dict(obj))
        if isinstance(obj, tuple | list) and 3 <= len(obj) <= len(_POSE_FIELDS):
            return ObjectPose.model_validate(dict(zip(_POSE_FIELDS, obj, strict=False)))
    except ValidationError as exc:
        raise _invalid(f"objects[{index}]: {_describe(exc)}", exc) from None
    raise _invalid(
        f"objects[{index}]: expected an ObjectPose, a dict or a (type, x, y[, rotation[, scale]]) tuple, "
        f"got {type(obj).__name__}"
    )


def coerce_objects(objects: Iterable[ObjectLike]) -> list[ObjectPose]:
    """Validate an object list into ``ObjectPose`` models.

    Examples
    --------
    >>> [o.type for o in coerce_objects([("cube", 90, 100), {"type": "beam", "x": 100, "y": 120}])]
    ['cube', 'beam']
    """
    if isinstance(objects, str | bytes | Mapping):
        raise _invalid("objects must be a list of objects")
    return [_coerce_object(o, i) for i, o in enumerate(objects)]


def image_type(data: bytes) -> str:
    """The MIME type of an encoded image from its first bytes; :class:`InvalidInput` if not PNG or JPEG."""
    if data.startswith(_PNG_MAGIC):
        return "image/png"
    if data.startswith(_JPEG_MAGIC):
        return "image/jpeg"
    raise _invalid("the image is neither PNG nor JPEG")


def image_bytes(image: ImageLike) -> tuple[bytes, str, str]:
    """Read an image argument: ``(bytes, MIME type, file name)``; a ``str`` or path is a file to read."""
    if isinstance(image, bytes | bytearray | memoryview):
        data = bytes(image)
        kind = image_type(data)
        return data, kind, "image.png" if kind == "image/png" else "image.jpg"
    if isinstance(image, str | os.PathLike):
        path = Path(image)
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise _invalid(f"cannot read image {path}: {exc.strerror or exc}") from None
        try:
            kind = image_type(data)
        except InvalidInput:
            raise _invalid(f"{path} is neither a PNG nor a JPEG image") from None
        return data, kind, path.name
    raise _invalid(f"an image is bytes or a file path, got {type(image).__name__}")


def _is_image(frame: object) -> bool:
    return isinstance(frame, bytes | bytearray | memoryview | str | os.PathLike)


def coerce_frame(frame: FrameLike, index: int) -> Frame | tuple[bytes, str, str]:
    """One demonstration frame: a ``Frame`` of objects, or an image as ``(bytes, MIME type, file name)``."""
    try:
        if isinstance(frame, Frame):
            return frame
        if _is_image(frame):
            return image_bytes(frame)  # type: ignore[arg-type]
        if isinstance(frame, Mapping):
            return Frame.model_validate(plain(frame))
        return Frame(objects=coerce_objects(frame))  # type: ignore[arg-type]
    except InvalidInput as exc:
        raise _invalid(f"frames[{index}]: {exc.message}") from None
    except ValidationError as exc:
        raise _invalid(f"frames[{index}]: {_describe(exc)}", exc) from None


def frame_with_image(data: bytes, kind: str) -> Frame:
    """A ``Frame`` carrying an image inline (base64 in JSON)."""
    return Frame(image=ImageData.model_validate({"encoding": kind, "data": _b64(data)}))


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def coerce_config(config: CellConfig | Mapping[str, Any] | None) -> CellConfig:
    """Validate a cell configuration; ``None`` is the all-defaults configuration."""
    if config is None:
        return CellConfig()
    if isinstance(config, CellConfig):
        return config
    try:
        return CellConfig.model_validate(plain(dict(config)))
    except ValidationError as exc:
        raise _invalid(f"config: {_describe(exc)}", exc) from None
    except (TypeError, ValueError):
        raise _invalid("config must be a CellConfig or a dict") from None


MODES: tuple[str, ...] = get_args(Mode)


def first_error(exc: ValidationError) -> str:
    """The first problem pydantic found, as ``location: message``."""
    first = exc.errors()[0]
    loc = ".".join(str(p) for p in first["loc"])
    return f"{loc + ': ' if loc else ''}{first['msg']}"


def observation_parts(
    objects: Iterable[ObjectLike] | None,
    image: ImageLike | None,
    cell: str,
    mode: Mode,
    sequence: Sequence[int] | None,
) -> Observation | tuple[bytes, str, str]:
    """Check one observation before it is sent, over REST or Zenoh alike.

    Returns the validated ``Observation`` of an object list, or ``(bytes, media type, file name)`` of an image;
    raises :class:`InvalidInput` (status 0: nothing was sent) naming the problem.
    """
    check_cell(cell)
    if mode not in MODES:
        raise InvalidInput.before_sending(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if (objects is None) == (image is None):
        raise InvalidInput.before_sending("give exactly one of 'objects' or 'image'")
    if image is not None:
        if sequence is not None:
            raise InvalidInput.before_sending("'sequence' refers to objects; for images, send a demonstration")
        return image_bytes(image)
    assert objects is not None
    try:
        return Observation(
            cell=cell, mode=mode, objects=coerce_objects(objects),
            sequence=None if sequence is None else plain(list(sequence)),
        )
    except ValidationError as exc:
        raise InvalidInput.before_sending(first_error(exc)) from None
