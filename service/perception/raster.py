"""Anti-aliased polygon rasterisation shared by the grid renderer and the synthetic camera.

Polygons are filled on a canvas ``factor`` times finer than the target with OpenCV's fixed-point
vertices, then averaged down (area interpolation), so each output cell holds the fraction of its
area that the union of the polygons covers, to within 1 / factor**2.

Only the blocks of the fine canvas under a polygon are averaged, and the polygons' fixed-point vertices
are computed stacked; the cells are bit for bit those of averaging the whole canvas with each polygon's
vertices computed alone (:mod:`service.bench.render_reference`), about 1.3x faster for a 200 x 200 grid
of 6 objects (2.4 against 3.1 ms median, ``artgrid bench perception``).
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


def _fixed_all(polygons: list[np.ndarray], factor: int, origin: tuple[int, int]) -> list[np.ndarray]:
    # :func:`_fixed` for many polygons at once: polygons with the same number of vertices go through the same
    # array operations stacked, element for element the operations `_fixed` applies to each one, so every vertex
    # comes out bit for bit as `_fixed` gives it. The orientation sum is taken polygon by polygon, as there, since
    # a reduction's rounding depends on its order. Polygons with a degenerate edge take `_fixed` itself.
    out: list[np.ndarray | None] = [None] * len(polygons)
    groups: dict[int, list[int]] = {}
    for i, p in enumerate(polygons):
        groups.setdefault(len(p), []).append(i)
    ox, oy = origin
    for n, members in groups.items():
        if n < 3:
            for i in members:
                out[i] = _fixed(polygons[i], factor, origin)
            continue
        p = (np.stack([polygons[i] for i in members]) - np.array([ox, oy], dtype=np.float64)) * factor - 0.5
        nxt = np.concatenate([p[:, 1:], p[:, :1]], axis=1)
        e = nxt - p
        length = np.hypot(e[:, :, 0], e[:, :, 1])
        if not np.all(length > 1e-12):
            for i in members:
                out[i] = _fixed(polygons[i], factor, origin)
            continue
        cross = p[:, :, 0] * nxt[:, :, 1] - nxt[:, :, 0] * p[:, :, 1]
        sign = np.array([1.0 if 0.5 * float(np.sum(c)) > 0 else -1.0 for c in cross])[:, None, None]
        normal = sign * np.stack([-e[:, :, 1], e[:, :, 0]], axis=2) / length[:, :, None]
        n_prev = np.concatenate([normal[:, -1:], normal[:, :-1]], axis=1)
        denom = 1.0 + np.sum(normal * n_prev, axis=2)
        denom = np.where(denom < 1e-6, 1e-6, denom)
        q = p + 0.5 * (normal + n_prev) / denom[:, :, None]
        pts = np.round(q * (1 << _SHIFT)).astype(np.int32)
        for j, i in enumerate(members):
            out[i] = pts[j].reshape(-1, 1, 2)
    return [o for o in out if o is not None]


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
    boxes: list[tuple[int, int, int, int]] = []
    for pts in _fixed_all([np.asarray(p, dtype=np.float64) for p in polygons], factor, (x0, y0)):
        cv2.fillPoly(fine, [pts], 255, shift=_SHIFT)
        boxes.append(_cell_box(pts, factor, (y1 - y0, x1 - x0)))
    # Area interpolation by an integer factor averages each cell's own factor x factor block and nothing else,
    # so averaging only the blocks under each polygon's box gives the cells the values that averaging the whole
    # canvas gives them; every other cell's block is empty and stays 0. Most of the canvas is empty in a scene.
    small = np.zeros((y1 - y0, x1 - x0), dtype=np.uint8)
    for by0, bx0, by1, bx1 in boxes:
        if by1 > by0 and bx1 > bx0:
            block = fine[by0 * factor : by1 * factor, bx0 * factor : bx1 * factor]
            small[by0:by1, bx0:bx1] = cv2.resize(block, (bx1 - bx0, by1 - by0), interpolation=cv2.INTER_AREA)
    return small.astype(np.float32) * np.float32(1.0 / 255.0), (y0, x0)


def _cell_box(pts: np.ndarray, factor: int, shape: tuple[int, int]) -> tuple[int, int, int, int]:
    # fillPoly sets no pixel outside the box of its fixed-point vertices; one cell of margin on each side
    # covers the rounding. Returns (row0, col0, row1, col1) of the cells, clipped to the canvas.
    h, w = shape
    q = pts.reshape(-1, 2)
    fx0, fy0 = (int(v) >> _SHIFT for v in q.min(axis=0))
    fx1, fy1 = (int(v) >> _SHIFT for v in q.max(axis=0))
    return (
        max(fy0 // factor - 1, 0),
        max(fx0 // factor - 1, 0),
        min(fy1 // factor + 2, h),
        min(fx1 // factor + 2, w),
    )
