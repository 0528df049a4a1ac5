"""A cell's camera setup: calibration, empty-table image and confidence threshold, and their stored form.

Decisions:

- The setup is per cell and durable (the store keeps it beside the cell); reset and import keep it (the camera
  is not memory), delete removes it.
- Calibrating or storing an empty-table image for a cell that does not exist creates the cell with the default
  configuration (setting up the camera is usually the first thing done at a new workcell).
- Every image of the cell goes through the setup: observations and demonstrations over REST and Zenoh, and
  supply images of build requests.
- An empty-table image must show no objects (a block left on the table would become part of the table); it
  must have the size of the images that follow, which is checked when they arrive.
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

import schemas
from service.perception.calibration import Calibration
from service.perception.imageio import ImageLimits, load_image

__all__ = ["DEFAULT_MIN_CONFIDENCE", "NO_CAMERA", "CameraSetup"]

DEFAULT_MIN_CONFIDENCE = 0.5
"""Objects detected with a lower confidence are doubtful: a learn observation containing one is refused."""


@dataclass(frozen=True)
class CameraSetup:
    """One cell's camera; immutable, replaced as a whole when it changes."""

    calibration: Calibration | None = None
    markers_found: tuple[int, ...] = ()
    residual: float | None = None
    background: bytes | None = None
    min_confidence: float = DEFAULT_MIN_CONFIDENCE
    _image: np.ndarray | None = field(default=None, compare=False, repr=False)

    def with_background(self, data: bytes | None, limits: ImageLimits) -> CameraSetup:
        """The same setup with another (or no) empty-table image; decodes it once."""
        image = None if data is None else load_image(data, limits)
        return replace(self, background=data, _image=image)

    def background_image(self) -> np.ndarray | None:
        """The decoded empty-table image (BGR), or None."""
        return self._image

    def to_bytes(self) -> bytes:
        """The stored form: JSON (the image as base64)."""
        cal = self.calibration
        doc: dict[str, Any] = {
            "homography": None if cal is None else cal.homography.tolist(),
            "workspace": None if cal is None else list(cal.workspace),
            "markers_found": list(self.markers_found),
            "residual": self.residual,
            "background": None if self.background is None else base64.b64encode(self.background).decode(),
            "min_confidence": self.min_confidence,
        }
        return json.dumps(doc).encode()

    @classmethod
    def from_bytes(cls, data: bytes, limits: ImageLimits) -> CameraSetup:
        """Read the stored form back (raises ValueError if it is not one)."""
        doc = json.loads(data)
        h = doc.get("homography")
        cal = None if h is None else Calibration(np.array(h, dtype=np.float64), tuple(doc["workspace"]))
        bg = doc.get("background")
        setup = cls(
            calibration=cal,
            markers_found=tuple(int(m) for m in doc.get("markers_found", [])),
            residual=doc.get("residual"),
            min_confidence=float(doc.get("min_confidence", DEFAULT_MIN_CONFIDENCE)),
        )
        return setup.with_background(None if bg is None else base64.b64decode(bg), limits)

    def info(self, cell: str, image_size: tuple[int, int] | None = None) -> schemas.CameraInfo:
        """The wire view; ``image_size`` (width, height) locates the workspace corners without a background."""
        cal = self.calibration
        bg = self._image
        corners = None
        if cal is not None:
            w, h = cal.workspace
            corners = cal.to_image(np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])).round(2).tolist()
        return schemas.CameraInfo(
            cell=cell,
            calibrated=cal is not None,
            homography=None if cal is None else cal.homography.tolist(),
            workspace_corners=corners,
            markers_found=list(self.markers_found) if cal is not None else None,
            residual=None if self.residual is None else round(self.residual, 4),
            background=bg is not None,
            background_size=None if bg is None else [int(bg.shape[1]), int(bg.shape[0])],
            min_confidence=self.min_confidence,
        )


#: The setup of a cell without a camera configured (immutable, so one instance serves every such lookup).
NO_CAMERA = CameraSetup()
