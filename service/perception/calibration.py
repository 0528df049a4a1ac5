"""Mapping between image pixels and workspace units.

Image coordinates are continuous: pixel (column u, row v) covers ``[u, u+1) x [v, v+1)``, so
its centre is ``(u + 0.5, v + 0.5)`` and the image's top-left corner is ``(0, 0)``. The map is a
plane homography ``H`` (image -> workspace); the default, :meth:`Calibration.identity`, scales
the whole image onto the workspace, so a 640 x 480 image has 3.2 x 2.4 pixels per unit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from service.perception.errors import CalibrationError

__all__ = ["DEFAULT_WORKSPACE", "Calibration"]

DEFAULT_WORKSPACE: tuple[int, int] = (200, 200)
"""Workspace extent ``(width along x, height along y)`` in units, the paper's grid."""


def _as_points(pts: object, what: str, count: int | None = None) -> np.ndarray:
    try:
        a = np.asarray(pts, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{what} must be numbers shaped (N, 2): {exc}") from None
    if a.ndim == 1 and a.shape == (2,):
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 2:
        raise CalibrationError(f"{what} must be shaped (N, 2), got {a.shape}")
    if count is not None and a.shape[0] != count:
        raise CalibrationError(f"{what} must hold exactly {count} points, got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        raise CalibrationError(f"{what} contain non-finite values")
    return a


def _apply(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    hom = pts @ h[:, :2].T + h[:, 2]
    z = hom[:, 2:3]
    if np.any(np.abs(z) < 1e-12):
        raise CalibrationError("point maps to infinity under the calibration (on the horizon line)")
    out: np.ndarray = hom[:, :2] / z
    return out


@dataclass(frozen=True)
class Calibration:
    """A homography from image coordinates to workspace units.

    Parameters
    ----------
    homography : numpy.ndarray
        3 x 3 matrix mapping homogeneous image points to workspace points.
    workspace : tuple of int
        Workspace extent ``(width, height)`` in units, used by the synthetic camera to know
        which region is the table top.
    """

    homography: np.ndarray
    workspace: tuple[int, int] = DEFAULT_WORKSPACE
    _inverse: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        h = np.asarray(self.homography, dtype=np.float64)
        if h.shape != (3, 3) or not np.all(np.isfinite(h)):
            raise CalibrationError(f"homography must be a finite 3 x 3 matrix, got shape {h.shape}")
        if abs(np.linalg.det(h)) < 1e-12:
            raise CalibrationError("homography is singular")
        h = h / h[2, 2] if abs(h[2, 2]) > 1e-12 else h
        h.setflags(write=False)
        object.__setattr__(self, "homography", h)
        inv = np.linalg.inv(h)
        inv.setflags(write=False)
        object.__setattr__(self, "_inverse", inv)
        ws = tuple(int(v) for v in self.workspace)
        if len(ws) != 2 or min(ws) <= 0:
            raise CalibrationError(f"workspace must be (width, height) > 0, got {self.workspace!r}")
        object.__setattr__(self, "workspace", ws)

    @classmethod
    def identity(cls, width: int, height: int, workspace: tuple[int, int] = DEFAULT_WORKSPACE) -> Calibration:
        """The whole ``width x height`` image spans the workspace (axis-aligned scaling)."""
        if width <= 0 or height <= 0:
            raise CalibrationError(f"image size must be positive, got {width} x {height}")
        sx = workspace[0] / width
        sy = workspace[1] / height
        return cls(np.array([[sx, 0.0, 0.0], [0.0, sy, 0.0], [0.0, 0.0, 1.0]]), workspace)

    @classmethod
    def from_points(
        cls,
        image_pts: Sequence[Sequence[float]] | np.ndarray,
        workspace_pts: Sequence[Sequence[float]] | np.ndarray,
        workspace: tuple[int, int] = DEFAULT_WORKSPACE,
    ) -> Calibration:
        """Homography from exactly 4 point pairs, image ``(u, v)`` -> workspace ``(x, y)``.

        No three points of either set may be collinear.
        """
        src = _as_points(image_pts, "image points", 4)
        dst = _as_points(workspace_pts, "workspace points", 4)
        for name, p in (("image points", src), ("workspace points", dst)):
            for i in range(4):
                a, b, c = (p[j] for j in range(4) if j != i)
                cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
                span = max(float(np.ptp(p[:, 0])), float(np.ptp(p[:, 1])), 1e-12)
                if abs(cross) < 1e-6 * span * span:
                    raise CalibrationError(f"{name}: three of the four points are collinear or repeated")
        h = cv2.getPerspectiveTransform(src.astype(np.float32), dst.astype(np.float32))
        return cls(np.asarray(h, dtype=np.float64), workspace)

    @property
    def is_affine(self) -> bool:
        """True when the map has no perspective part (pixel area is constant)."""
        return bool(abs(self.homography[2, 0]) < 1e-15 and abs(self.homography[2, 1]) < 1e-15)

    @property
    def inverse(self) -> np.ndarray:
        """The workspace -> image homography (read-only 3 x 3)."""
        return self._inverse

    def to_workspace(self, pts: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
        """Map image points ``(N, 2)`` to workspace units."""
        return _apply(self.homography, _as_points(pts, "image points"))

    def to_image(self, pts: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
        """Map workspace points ``(N, 2)`` to image coordinates."""
        return _apply(self._inverse, _as_points(pts, "workspace points"))

    def pixel_area(self, pts: np.ndarray) -> np.ndarray:
        """Workspace area covered by one image pixel around each image point ``(N, 2)``.

        For a homography the Jacobian determinant is ``det(H) / w**3`` with ``w`` the
        homogeneous coordinate of the point.
        """
        h = self.homography
        w = pts[:, 0] * h[2, 0] + pts[:, 1] * h[2, 1] + h[2, 2]
        area: np.ndarray = np.abs(np.linalg.det(h) / (w**3))
        return area

    def units_per_pixel(self, width: int, height: int) -> float:
        """Typical linear size of a pixel in workspace units (square root of the mean pixel area)."""
        c = np.array([[width / 2.0, height / 2.0]])
        return math.sqrt(float(self.pixel_area(c)[0]))
