"""Camera calibration from four ArUco markers at known workspace positions.

The markers (OpenCV's ``cv2.aruco``, dictionary :data:`MARKER_DICTIONARY`, ids 0-3 by default)
lie flat on the table, upright: the marker's top edge faces the workspace's ``-y`` side. Each
found marker gives its four corners; the 16 corner pairs (image -> workspace) determine the
homography by least squares, so a tilted camera and a workspace that fills only part of the
image are calibrated alike, and mild lens distortion is averaged over the four markers.

The default layout, :data:`DEFAULT_MARKERS`, puts 24-unit markers just outside the four corners
of the 200 x 200 workspace: ``0`` top-left at ``(-18, -18)``, ``1`` top-right at ``(218, -18)``,
``2`` bottom-right at ``(218, 218)``, ``3`` bottom-left at ``(-18, 218)`` (marker centres).
A layout is written ``ID:X,Y`` per marker, separated by spaces or semicolons
(``"0:-18,-18 1:218,-18 2:218,218 3:-18,218"``).
"""

from __future__ import annotations

import re

import cv2
import numpy as np

from service.perception.calibration import DEFAULT_WORKSPACE, Calibration
from service.perception.errors import CalibrationError
from service.perception.imageio import DEFAULT_LIMITS, ImageLimits, load_image

__all__ = [
    "DEFAULT_MARKERS",
    "MARKER_DICTIONARY",
    "MARKER_SIZE",
    "MarkerFit",
    "calibrate_from_markers",
    "format_layout",
    "parse_layout",
]

MARKER_DICTIONARY = "DICT_4X4_50"
"""OpenCV ArUco dictionary of the calibration markers."""

MARKER_SIZE = 24.0
"""Side of a marker's black square, in workspace units."""

DEFAULT_MARKERS: dict[int, tuple[float, float]] = {
    0: (-18.0, -18.0),
    1: (218.0, -18.0),
    2: (218.0, 218.0),
    3: (-18.0, 218.0),
}
"""Marker id -> workspace position of its centre: just outside the four workspace corners."""

_ENTRY = re.compile(r"^\s*(\d{1,4})\s*:\s*([-+0-9.eE]+)\s*,\s*([-+0-9.eE]+)\s*$")
_MAX_MARKERS = 64


def parse_layout(text: str) -> dict[int, tuple[float, float]]:
    """Read a marker layout ``"ID:X,Y ID:X,Y ..."`` (spaces or semicolons between markers)."""
    parts = [p for p in re.split(r"[;\s]+(?=\d+\s*:)", text.strip()) if p.strip()]
    if not 4 <= len(parts) <= _MAX_MARKERS:
        raise CalibrationError(f"a marker layout needs 4 to {_MAX_MARKERS} markers 'ID:X,Y', got {len(parts)}")
    out: dict[int, tuple[float, float]] = {}
    for p in parts:
        m = _ENTRY.match(p)
        if m is None:
            raise CalibrationError(f"marker {p.strip()!r} is not 'ID:X,Y' (e.g. '0:-18,-18')")
        mid = int(m.group(1))
        try:
            x, y = float(m.group(2)), float(m.group(3))
        except ValueError:
            raise CalibrationError(f"marker {p.strip()!r}: X and Y must be numbers") from None
        if not (np.isfinite(x) and np.isfinite(y)) or max(abs(x), abs(y)) > 1e5:
            raise CalibrationError(f"marker {p.strip()!r}: X and Y must be finite workspace units")
        if mid in out:
            raise CalibrationError(f"marker id {mid} is given twice")
        out[mid] = (x, y)
    return out


def format_layout(layout: dict[int, tuple[float, float]]) -> str:
    """The text form read by :func:`parse_layout`."""
    return " ".join(f"{k}:{x:g},{y:g}" for k, (x, y) in sorted(layout.items()))


class MarkerFit:
    """A calibration found from markers, with what it was fitted to.

    Attributes
    ----------
    calibration : Calibration
        Image -> workspace.
    found : dict
        Marker id -> its four image corners ``(4, 2)`` (top-left, top-right, bottom-right, bottom-left).
    residual : float
        Root-mean-square distance, in workspace units, between the marker corners' known positions
        and where the calibration maps their image corners.
    """

    def __init__(self, calibration: Calibration, found: dict[int, np.ndarray], residual: float) -> None:
        self.calibration = calibration
        self.found = found
        self.residual = residual


def _detector(dictionary: str) -> cv2.aruco.ArucoDetector:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(d, params)


def calibrate_from_markers(
    image: bytes | bytearray | memoryview | np.ndarray,
    layout: dict[int, tuple[float, float]] | None = None,
    *,
    size: float = MARKER_SIZE,
    workspace: tuple[int, int] = DEFAULT_WORKSPACE,
    limits: ImageLimits = DEFAULT_LIMITS,
) -> MarkerFit:
    """Find the layout's markers in ``image`` and fit the image -> workspace homography.

    Raises
    ------
    CalibrationError
        Fewer than four of the layout's markers are found (the message names the missing ids), or
        the corners they give are degenerate.
    """
    markers = dict(DEFAULT_MARKERS if layout is None else layout)
    if len(markers) < 4:
        raise CalibrationError(f"a calibration needs at least 4 markers, the layout has {len(markers)}")
    if not (np.isfinite(size) and 0 < size < 1e4):
        raise CalibrationError(f"marker size must be a positive number of units, got {size!r}")
    img = load_image(image, limits)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    detector = _detector(MARKER_DICTIONARY)
    found: dict[int, np.ndarray] = {}
    # Small markers (a few pixels per cell, blurred by JPEG) are often found only in an enlarged copy.
    for scale in (1, 2):
        view = grey if scale == 1 else cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
        corners, ids, _ = detector.detectMarkers(view)
        for c, i in zip(corners, [] if ids is None else ids.ravel(), strict=False):
            mid = int(i)
            if mid in markers and mid not in found:
                # Corner positions are pixel-centre based: map them back through the scale accordingly.
                pts = (np.asarray(c, dtype=np.float64).reshape(4, 2) + 0.5) / scale - 0.5
                found[mid] = pts
        if len(found) == len(markers):
            break
    missing = sorted(set(markers) - set(found))
    if len(found) < 4:
        raise CalibrationError(
            f"found {len(found)} of the {len(markers)} calibration markers ({MARKER_DICTIONARY}); "
            f"missing ids: {', '.join(str(m) for m in missing)}"
        )
    half = size / 2.0
    src: list[np.ndarray] = []
    dst: list[np.ndarray] = []
    for mid, img_pts in sorted(found.items()):
        mx, my = markers[mid]
        src.append(img_pts + 0.5)  # OpenCV corners are pixel-centre based; ours put pixel centres at +0.5
        corners_ws = [[mx - half, my - half], [mx + half, my - half], [mx + half, my + half], [mx - half, my + half]]
        dst.append(np.array(corners_ws))
    s, d = np.concatenate(src), np.concatenate(dst)
    h, _ = cv2.findHomography(s, d, 0)
    if h is None:
        raise CalibrationError("the marker corners do not determine a homography (are the markers collinear?)")
    cal = Calibration(np.asarray(h, dtype=np.float64), workspace)
    residual = float(np.sqrt(np.mean(np.sum((cal.to_workspace(s) - d) ** 2, axis=1))))
    return MarkerFit(cal, found, residual)
