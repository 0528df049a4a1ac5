"""Anti-aliased polygon rasterisation shared by the grid renderer and the synthetic camera.

Polygons are filled on a canvas ``factor`` times finer than the target with OpenCV's fixed-point
vertices, then averaged down (area interpolation), so each output cell holds the fraction of its
area that the union of the polygons covers, to within 1 / factor**2.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

__all__ = ["coverage", "coverage_patch", "inset"]

_SHIFT = 8  # fractional bits of the fixed-point vertex coordinates


def inset(poly: np.ndarray, d: float) -> np.ndarray:
    """Move every edge of a convex polygon inward by ``d`` (vertices re-intersected)."""
    p = np.asarray(poly, dtype=np.float64)
    n = len(p)
    if n < 3 or d == 0:
        return p
    nxt = np.concatenate([p[1:], p[:1]])  # vertex i + 1 (np.roll costs more than the rest here)
    e = nxt - p
    length = np.hypot(e[:, 0], e[:, 1])
    keep = length > 1e-12
    if not np.all(keep):
        return inset(p[keep], d)
    x, y = p[:, 0], p[:, 1]
    signed_area = 0.5 * float(np.sum(x * nxt[:, 1] - nxt[:, 0] * y))
    # Left normal of each edge points inward for counter-clockwise order in (x, y).
    sign = 1.0 if signed_area > 0 else -1.0
    normal = sign * np.stack([-e[:, 1], e[:, 0]], axis=1) / length[:, None]
    # Vertex i joins edge i-1 and edge i; its offset is along the bisector of their normals.
    n_prev = np.concatenate([normal[-1:], normal[:-1]])
    denom = 1.0 + np.sum(normal * n_prev, axis=1)
    denom = np.where(denom < 1e-6, 1e-6, denom)
    out: np.ndarray = p + d * (normal + n_prev) / denom[:, None]
    return out


def _fixed(poly: np.ndarray, factor: int, origin: tuple[int, int]) -> np.ndarray:
    # OpenCV treats integer coordinates as pixel centres; continuous coordinate c (pixel k
    # covers [k, k+1)) therefore sits at c * factor - 0.5 on the fine canvas. fillPoly fills
    # the rounded span inclusively, which adds half a fine pixel on every side; the inset
    # takes it back so that the covered area is unbiased.
    ox, oy = origin
    p = (poly - np.array([ox, oy], dtype=np.float64)) * factor - 0.5
    p = inset(p, 0.5)
    out: np.ndarray = np.round(p * (1 << _SHIFT)).astype(np.int32).reshape(-1, 1, 2)
    return out


def coverage(
    polygons: Sequence[np.ndarray],
    shape: tuple[int, int],
    factor: int = 8,
) -> np.ndarray:
    """Fraction of each cell of an ``(h, w)`` raster covered by the union of ``polygons``.

    Parameters
    ----------
    polygons : sequence of numpy.ndarray
        Convex or simple polygons, each ``(N, 2)`` in continuous raster coordinates (x, y).
    shape : tuple of int
        Output ``(h, w)``.
    factor : int
        Supersampling factor per axis.

    Returns
    -------
    numpy.ndarray
        ``float32`` array of shape ``shape`` with values in ``[0, 1]``.
    """
    h, w = shape
    out = np.zeros((h, w), dtype=np.float32)
    patch, (y0, x0) = coverage_patch(polygons, shape, factor)
    out[y0 : y0 + patch.shape[0], x0 : x0 + patch.shape[1]] = patch
    return out


def coverage_patch(
    polygons: Sequence[np.ndarray],
    shape: tuple[int, int],
    factor: int = 8,
) -> tuple[np.ndarray, tuple[int, int]]:
    """Like :func:`coverage`, restricted to the polygons' bounding box within the raster.

    Returns the ``float32`` patch and its top-left ``(row, column)``; the patch is empty when
    nothing falls inside the raster.
    """
    h, w = shape
    empty = np.zeros((0, 0), dtype=np.float32)
    if not polygons:
        return empty, (0, 0)
    # Only the bounding box of all polygons is drawn finely; the rest of the raster stays zero.
    allp = np.concatenate([np.asarray(p, dtype=np.float64) for p in polygons])
    x0 = max(int(np.floor(allp[:, 0].min())) - 1, 0)
    y0 = max(int(np.floor(allp[:, 1].min())) - 1, 0)
    x1 = min(int(np.ceil(allp[:, 0].max())) + 1, w)
    y1 = min(int(np.ceil(allp[:, 1].max())) + 1, h)
    if x1 <= x0 or y1 <= y0:
        return empty, (0, 0)
    fine = np.zeros(((y1 - y0) * factor, (x1 - x0) * factor), dtype=np.uint8)
    # One call per polygon: a single fillPoly call with several polygons fills by parity, so
    # overlaps would come out empty instead of as a union.
    for p in polygons:
        cv2.fillPoly(fine, [_fixed(np.asarray(p, dtype=np.float64), factor, (x0, y0))], 255, shift=_SHIFT)
    small = cv2.resize(fine, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    return small.astype(np.float32) * np.float32(1.0 / 255.0), (y0, x0)
