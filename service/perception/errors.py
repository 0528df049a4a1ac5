"""Exceptions raised by the perception stage.

Every error is a :class:`PerceptionError`, itself a :class:`ValueError`, so callers that
treat bad input as a client error (HTTP 422, a CLI usage message) can catch one class. The
message always names the problem and, where there is one, the offending value.

Tree::

    PerceptionError(ValueError)
    ├── ImageDecodeError        not an image, truncated, zero-size, wrong channel layout
    │   └── ImageTooLargeError  over the pixel or byte limit
    ├── UnknownObjectType       a type id or name the catalog does not know
    ├── CatalogError            a catalog file or mapping that cannot be used
    ├── InvalidObjectError      an object that is not (type, x, y, rotation[, scale]) or has bad values
    ├── CalibrationError        degenerate or malformed calibration points
    └── EmptySceneError         no objects where a scene is required
"""

from __future__ import annotations

__all__ = [
    "CalibrationError",
    "CatalogError",
    "EmptySceneError",
    "ImageDecodeError",
    "ImageTooLargeError",
    "InvalidObjectError",
    "PerceptionError",
    "UnknownObjectType",
]


class PerceptionError(ValueError):
    """Root of all perception errors: the input could not be turned into objects or a grid."""


class ImageDecodeError(PerceptionError):
    """The bytes or array are not a usable colour image (format, truncation, size, channels)."""


class ImageTooLargeError(ImageDecodeError):
    """The image exceeds the configured pixel dimensions or encoded byte size."""


class UnknownObjectType(PerceptionError):
    """An object type id or name is not in the catalog."""


class CatalogError(PerceptionError):
    """A catalog definition is malformed (missing field, bad shape, duplicate id or name)."""


class InvalidObjectError(PerceptionError):
    """An object description cannot be interpreted or has non-finite or out-of-range values."""


class CalibrationError(PerceptionError):
    """Calibration points are malformed or degenerate (collinear, repeated)."""


class EmptySceneError(PerceptionError):
    """A scene with at least one object was required but none was given or found."""
