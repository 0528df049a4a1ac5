"""Perception: object catalog, rendering, images to objects, demonstrations to assembly sequences.

Workspace units are the 200 x 200 grid's cells; poses are footprint centroids ``(x, y)`` with x
right and y down, and rotations in degrees counter-clockwise as seen in the image. Image arrays
are HxWx3 ``uint8`` in OpenCV's BGR channel order.

An image observation and the equivalent object list give the same grid because the grid for
an image is rendered from the detected objects: ``render(detect(image))``.

The package imports nothing else of the project.
"""

from service.perception.calibration import DEFAULT_WORKSPACE, Calibration
from service.perception.camera import render_image
from service.perception.catalog import Catalog, ObjectType
from service.perception.demonstration import Demonstration, Disappearance, sequence_from_frames
from service.perception.detection import detect
from service.perception.errors import (
    CalibrationError,
    CatalogError,
    EmptySceneError,
    ImageDecodeError,
    ImageTooLargeError,
    InvalidObjectError,
    PerceptionError,
    UnknownObjectType,
)
from service.perception.grid import GRID_SIZE, render
from service.perception.imageio import ImageLimits, encode_image, load_image
from service.perception.objects import DetectedObject, SceneObject
from service.perception.scenes import random_scene

__all__ = [
    "DEFAULT_WORKSPACE",
    "GRID_SIZE",
    "Calibration",
    "CalibrationError",
    "Catalog",
    "CatalogError",
    "Demonstration",
    "DetectedObject",
    "Disappearance",
    "EmptySceneError",
    "ImageDecodeError",
    "ImageLimits",
    "ImageTooLargeError",
    "InvalidObjectError",
    "ObjectType",
    "PerceptionError",
    "SceneObject",
    "UnknownObjectType",
    "detect",
    "encode_image",
    "load_image",
    "random_scene",
    "render",
    "render_image",
    "sequence_from_frames",
]
