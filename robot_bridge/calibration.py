"""Workspace units <-> robot millimetres: a planar homography of the table, loaded from JSON or YAML.

A calibration file gives either a 3x3 ``matrix`` (workspace ``(u, v, 1)`` -> robot ``(x, y, w)``) or four or
more ``points`` pairs (fitted by least squares with OpenCV), plus optional ``table_z`` (mm, the table top in the
robot base frame) and ``bounds`` (``[u_min, v_min, u_max, v_max]``, the workspace rectangle parts and targets
must lie in)::

    points:
      - {workspace: [0, 0], robot: [600, 200]}
      - {workspace: [200, 0], robot: [600, -200]}
      - {workspace: [200, 200], robot: [200, -200]}
      - {workspace: [0, 200], robot: [200, 200]}
    table_z: 0
    bounds: [0, 0, 200, 200]

Rotations: a workspace rotation ``theta`` (counter-clockwise as seen in the image, y down) is the direction
``(cos theta, -sin theta)`` in workspace coordinates; its robot ``rz`` is the angle of that direction after the
homography, taken at the part's position, so perspective and mirrored mounts are handled alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from schemas.files import load_structured

__all__ = ["DEFAULT_MATRIX", "Calibration", "CalibrationError"]

#: The simulated arm's default mount: the robot stands below the workspace's bottom edge looking up the image;
#: 1 workspace unit = 2 mm; robot x = 600 - 2 v, y = 200 - 2 u (so the 200 x 200 workspace spans x 200..600 and
#: y -200..200 mm, wholly inside the default reach).
DEFAULT_MATRIX = ((0.0, -2.0, 600.0), (-2.0, 0.0, 200.0), (0.0, 0.0, 1.0))


class CalibrationError(ValueError):
    """A calibration file or matrix that cannot be used."""


@dataclass(frozen=True)
class Calibration:
    """A homography from workspace units to robot millimetres.

    Examples
    --------
    >>> cal = Calibration.default()
    >>> cal.to_robot(100.0, 100.0)
    (400.0, 0.0)
    >>> round(cal.rz_to_robot(100.0, 100.0, 0.0), 6)
    -90.0
    """

    matrix: np.ndarray
    table_z: float = 0.0
    bounds: tuple[float, float, float, float] = (0.0, 0.0, 200.0, 200.0)
    _inverse: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        m = np.asarray(self.matrix, dtype=np.float64)
        if m.shape != (3, 3) or not np.all(np.isfinite(m)):
            raise CalibrationError("calibration matrix must be 3x3 and finite")
        if abs(np.linalg.det(m)) < 1e-12 or abs(m[2, 2]) < 1e-12:
            raise CalibrationError("calibration matrix is singular")
        m = m / m[2, 2]
        object.__setattr__(self, "matrix", m)
        object.__setattr__(self, "_inverse", np.linalg.inv(m))
        u0, v0, u1, v1 = self.bounds
        if not (math.isfinite(self.table_z) and u0 < u1 and v0 < v1):
            raise CalibrationError(f"bad bounds {self.bounds} or table_z {self.table_z}")

    # -- construction
    @classmethod
    def default(cls) -> Calibration:
        return cls(np.array(DEFAULT_MATRIX))

    @classmethod
    def from_points(cls, workspace: Any, robot: Any, **kw: Any) -> Calibration:
        src = np.asarray(workspace, dtype=np.float64).reshape(-1, 2)
        dst = np.asarray(robot, dtype=np.float64).reshape(-1, 2)
        if len(src) < 4 or len(src) != len(dst):
            raise CalibrationError(f"need 4 or more point pairs, got {len(src)} workspace and {len(dst)} robot")
        if not (np.all(np.isfinite(src)) and np.all(np.isfinite(dst))):
            raise CalibrationError("calibration points must be finite numbers")
        matrix, _ = cv2.findHomography(src, dst, 0)
        if matrix is None:
            raise CalibrationError("calibration points are degenerate (three or more on a line?)")
        return cls(matrix, **kw)

    @classmethod
    def from_dict(cls, data: Any) -> Calibration:
        if not isinstance(data, dict):
            raise CalibrationError("calibration must be a mapping with 'matrix' or 'points'")
        unknown = set(data) - {"matrix", "points", "table_z", "bounds"}
        if unknown:
            raise CalibrationError(f"unknown calibration keys: {sorted(unknown)}")
        kw: dict[str, Any] = {}
        try:
            if "table_z" in data:
                kw["table_z"] = float(data["table_z"])
            if "bounds" in data:
                b = [float(x) for x in data["bounds"]]
                if len(b) != 4:
                    raise CalibrationError("bounds must be [u_min, v_min, u_max, v_max]")
                kw["bounds"] = (b[0], b[1], b[2], b[3])
            if ("matrix" in data) == ("points" in data):
                raise CalibrationError("give exactly one of 'matrix' or 'points'")
            if "matrix" in data:
                return cls(np.asarray(data["matrix"], dtype=np.float64), **kw)
            pairs = data["points"]
            if not isinstance(pairs, list) or not all(isinstance(p, dict) for p in pairs):
                raise CalibrationError("points must be a list of {workspace: [u, v], robot: [x, y]}")
            return cls.from_points([p["workspace"] for p in pairs], [p["robot"] for p in pairs], **kw)
        except CalibrationError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"malformed calibration: {exc}") from None

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """Read a calibration from a ``.json``, ``.yaml`` or ``.yml`` file."""
        p = Path(path)
        try:
            data = load_structured(p, "calibration")
        except ValueError as exc:
            raise CalibrationError(str(exc)) from None
        try:
            return cls.from_dict(data)
        except CalibrationError as exc:
            raise CalibrationError(f"{p}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        return {"matrix": self.matrix.tolist(), "table_z": self.table_z, "bounds": list(self.bounds)}

    # -- mapping
    @staticmethod
    def _apply(m: np.ndarray, a: float, b: float) -> tuple[float, float]:
        x, y, w = m @ np.array([a, b, 1.0])
        if abs(w) < 1e-12:
            raise CalibrationError(f"point ({a}, {b}) maps to infinity")
        return float(x / w), float(y / w)

    def to_robot(self, u: float, v: float) -> tuple[float, float]:
        return self._apply(self.matrix, u, v)

    def to_workspace(self, x: float, y: float) -> tuple[float, float]:
        return self._apply(self._inverse, x, y)

    def rz_to_robot(self, u: float, v: float, theta: float) -> float:
        """Robot rz (degrees, counter-clockwise seen from above) of workspace rotation ``theta`` at ``(u, v)``."""
        t = math.radians(theta)
        x0, y0 = self.to_robot(u, v)
        x1, y1 = self.to_robot(u + math.cos(t), v - math.sin(t))
        return math.degrees(math.atan2(y1 - y0, x1 - x0))

    def rz_to_workspace(self, x: float, y: float, rz: float) -> float:
        """Inverse of :meth:`rz_to_robot`."""
        r = math.radians(rz)
        u0, v0 = self.to_workspace(x, y)
        u1, v1 = self.to_workspace(x + math.cos(r), y + math.sin(r))
        return math.degrees(math.atan2(-(v1 - v0), u1 - u0))

    def in_bounds(self, u: float, v: float) -> bool:
        u0, v0, u1, v1 = self.bounds
        return u0 <= u <= u1 and v0 <= v <= v1
