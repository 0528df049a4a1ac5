"""Anti-aliased polygon rasterisation shared by the grid renderer and the synthetic camera.

Polygons are filled on a canvas ``factor`` times finer than the target with OpenCV's fixed-point
vertices, then averaged down (area interpolation), so each output cell holds the fraction of its
area that the union of the polygons covers, to within 1 / factor**2.

The fine canvas is allocated, filled and averaged only in clusters of polygons whose cell boxes overlap, the
polygons' fixed-point vertices and the block means are computed by compiled loops, and the cells are bit for bit
those of averaging one whole canvas with each polygon's vertices computed alone
(:mod:`service.bench.render_reference`; ``tests/perception/test_perception_render_exact.py``).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import cv2
import numba
import numpy as np

__all__ = ["coverage", "coverage_patch", "inset"]

_SHIFT = 8  # fractional bits of the fixed-point vertex coordinates
_FAR = 1 << 62  # beyond any fixed-point vertex (int32)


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


def _canvas_box(verts: Any, w: int, h: int, out: Any) -> bool:
    # The cells (x0, y0, x1, y1) of the canvas under all vertices with a cell of margin, clipped to the raster
    # (x1 <= x0 or y1 <= y0: nothing falls inside); False if a coordinate is not finite.
    lo_x = lo_y = np.inf
    hi_x = hi_y = -np.inf
    for i in range(verts.shape[0]):
        x, y = verts[i, 0], verts[i, 1]
        if not (np.isfinite(x) and np.isfinite(y)):
            return False
        lo_x, hi_x = min(lo_x, x), max(hi_x, x)
        lo_y, hi_y = min(lo_y, y), max(hi_y, y)
    out[0] = max(np.int64(np.floor(lo_x)) - 1, 0)
    out[1] = max(np.int64(np.floor(lo_y)) - 1, 0)
    out[2] = min(np.int64(np.ceil(hi_x)) + 1, w)
    out[3] = min(np.int64(np.ceil(hi_y)) + 1, h)
    return True


def _area_down(fine: Any, factor: int, bits: int, out: Any) -> None:
    # Each cell of ``out`` the mean of its factor x factor block of ``fine`` (factor * factor = 2 ** bits), rounded
    # to the nearest integer, halves up (see `_averaged` for why this is exactly OpenCV's area interpolation here).
    width = fine.shape[1]
    rows = np.zeros(width, np.int32)
    for r in range(out.shape[0]):
        rows[:] = 0
        for i in range(r * factor, (r + 1) * factor):
            for x in range(width):
                rows[x] += fine[i, x]
        for c in range(out.shape[1]):
            s = 0
            for j in range(c * factor, (c + 1) * factor):
                s += rows[j]
            out[r, c] = (2 * s + (1 << bits)) >> (bits + 1)


def _fixed_points(verts: Any, starts: Any, factor: float, ox: float, oy: float, out: Any, boxes: Any, ok: Any
                  ) -> None:
    # :func:`_fixed` for every polygon ``verts[starts[k]:starts[k + 1]]``, compiled: element for element the
    # operations `_fixed` applies (each product, sum, quotient and the hypotenuse rounded once, no fused multiply-
    # adds, rounding half to even), so every vertex comes out bit for bit as `_fixed` gives it. Also each polygon's
    # box of fixed-point vertices (x0, y0, x1, y1). The orientation is the sign of a sum whose rounding depends on
    # the order of addition; it is taken here only where the sum is far from 0 against its terms (every order then
    # gives the same sign), and ``ok[k] = 0`` leaves the polygon to `_fixed` otherwise, as for a degenerate edge
    # or fewer than 3 vertices.
    for k in range(starts.shape[0] - 1):
        a, b = starts[k], starts[k + 1]
        n = b - a
        ok[k] = 0
        if n < 3:
            continue
        area = 0.0
        mass = 0.0
        degenerate = False
        for i in range(a, b):
            j = i + 1 if i + 1 < b else a
            px = (verts[i, 0] - ox) * factor - 0.5
            py = (verts[i, 1] - oy) * factor - 0.5
            qx = (verts[j, 0] - ox) * factor - 0.5
            qy = (verts[j, 1] - oy) * factor - 0.5
            if not np.hypot(qx - px, qy - py) > 1e-12:
                degenerate = True
            c = px * qy - qx * py
            area += c
            mass += abs(c)
        if degenerate or not abs(area) > 1e-9 * mass:
            continue
        sign = 1.0 if 0.5 * area > 0 else -1.0
        # The last edge's normal, the first vertex's "previous" one.
        lx = (verts[b - 1, 0] - ox) * factor - 0.5
        ly = (verts[b - 1, 1] - oy) * factor - 0.5
        fx = (verts[a, 0] - ox) * factor - 0.5
        fy = (verts[a, 1] - oy) * factor - 0.5
        ex, ey = fx - lx, fy - ly
        length = np.hypot(ex, ey)
        prev_x, prev_y = (sign * -ey) / length, (sign * ex) / length
        x_lo: Any = _FAR
        y_lo: Any = _FAR
        x_hi: Any = -_FAR
        y_hi: Any = -_FAR
        for i in range(a, b):
            j = i + 1 if i + 1 < b else a
            px = (verts[i, 0] - ox) * factor - 0.5
            py = (verts[i, 1] - oy) * factor - 0.5
            ex = ((verts[j, 0] - ox) * factor - 0.5) - px
            ey = ((verts[j, 1] - oy) * factor - 0.5) - py
            length = np.hypot(ex, ey)
            nx, ny = (sign * -ey) / length, (sign * ex) / length
            denom = 1.0 + (nx * prev_x + ny * prev_y)
            if denom < 1e-6:
                denom = 1e-6
            vx = np.int32(np.rint((px + 0.5 * (nx + prev_x) / denom) * 256.0))
            vy = np.int32(np.rint((py + 0.5 * (ny + prev_y) / denom) * 256.0))
            out[i, 0] = vx
            out[i, 1] = vy
            x_lo, x_hi = min(x_lo, vx), max(x_hi, vx)
            y_lo, y_hi = min(y_lo, vy), max(y_hi, vy)
            prev_x, prev_y = nx, ny
        boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3] = x_lo, y_lo, x_hi, y_hi
        ok[k] = 1


_box_k = numba.njit(numba.boolean(numba.float64[:, ::1], numba.int64, numba.int64, numba.int64[::1]),
                    nogil=True, cache=True, boundscheck=False)(_canvas_box)
_area_k = numba.njit(numba.void(numba.uint8[:, :], numba.int64, numba.int64, numba.uint8[:, :]),
                     nogil=True, cache=True, boundscheck=False)(_area_down)
_fixed_k = numba.njit(
    numba.void(numba.float64[:, ::1], numba.int64[::1], numba.float64, numba.float64, numba.float64,
               numba.int32[:, ::1], numba.int64[:, ::1], numba.int64[::1]),
    nogil=True, cache=True, boundscheck=False,
)(_fixed_points)


def _fixed_all(polygons: list[np.ndarray], verts: np.ndarray, starts: np.ndarray, factor: int,
               origin: tuple[int, int]) -> list[tuple[np.ndarray, tuple[int, int, int, int]]]:
    # :func:`_fixed` of every polygon (``verts[starts[k]:starts[k + 1]]``) with the box of its fixed-point
    # vertices (x0, y0, x1, y1), through the compiled `_fixed_points` (bit for bit `_fixed`), `_fixed` itself for
    # the polygons that kernel leaves out.
    k_all = len(polygons)
    out = np.empty(verts.shape, np.int32)
    boxes = np.empty((k_all, 4), np.int64)
    ok = np.empty(k_all, np.int64)
    _fixed_k(verts, starts, float(factor), float(origin[0]), float(origin[1]), out, boxes, ok)
    got: list[tuple[np.ndarray, tuple[int, int, int, int]]] = []
    bounds = starts.tolist()
    for k, (good, box) in enumerate(zip(ok.tolist(), boxes.tolist(), strict=True)):
        if good:
            got.append((out[bounds[k] : bounds[k + 1]].reshape(-1, 1, 2), (box[0], box[1], box[2], box[3])))
        else:
            pts = _fixed(polygons[k], factor, origin)
            q = pts.reshape(-1, 2)
            lo, hi = q.min(axis=0).tolist(), q.max(axis=0).tolist()
            got.append((pts, (lo[0], lo[1], hi[0], hi[1])))
    return got


def _averaged(fine: np.ndarray, factor: int, out: np.ndarray) -> None:
    # ``out`` = ``fine`` averaged down by ``factor`` with OpenCV's area interpolation. For a power-of-two factor
    # a compiled block mean gives the same cells: the canvas holds only 0 and 255 (fillPoly's colour), so a block
    # with k filled pixels averages to 255 k / area, which lies halfway between two integers only when k = area / 2
    # (255 is odd and area a power of two), i.e. at 127.5, which every rounding to nearest (half up or half to
    # even) takes to 128; every other mean has one nearest integer. Other factors go through OpenCV itself.
    if factor & (factor - 1) == 0:
        _area_k(fine, factor, 2 * (factor.bit_length() - 1), out)
    else:
        out[...] = cv2.resize(fine, (out.shape[1], out.shape[0]), interpolation=cv2.INTER_AREA)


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
    polys = [np.asarray(p, dtype=np.float64) for p in polygons]
    starts = np.array([0, *itertools.accumulate(len(p) for p in polys)], np.int64)
    verts = np.ascontiguousarray(np.concatenate(polys).reshape(-1, 2))
    # Only the bounding box of all polygons is drawn finely; the rest of the raster stays zero.
    canvas = np.empty(4, np.int64)
    if not _box_k(verts, w, h, canvas):
        raise ValueError("polygon vertices must be finite")
    x0, y0, x1, y1 = canvas.tolist()
    if x1 <= x0 or y1 <= y0:
        return empty, (0, 0)
    shape_cells = (y1 - y0, x1 - x0)
    fixed = _fixed_all(polys, verts, starts, factor, (x0, y0))
    drawn = [(pts, _cell_box(box, factor, shape_cells)) for pts, box in fixed]
    # fillPoly sets no pixel outside a polygon's cell box, and area interpolation by an integer factor averages each
    # cell's own factor x factor block and nothing else. So the fine canvas is drawn only for clusters of polygons
    # whose cell boxes overlap (chains of overlaps), each on a canvas of its own bounding box (its polygons' fixed-
    # point vertices moved by whole fine pixels, which moves fillPoly's integer rasterisation by as many pixels),
    # and averaged only in its polygons' cell boxes; every other cell's block is empty and stays 0. This gives
    # every cell the value of drawing all polygons on one canvas of the whole box and averaging it
    # (:mod:`service.bench.render_reference`), while most of a scene's canvas is never allocated, filled or read.
    small = np.zeros(shape_cells, dtype=np.uint8)
    for members in _clusters([box for _, box in drawn]):
        by0 = min(drawn[k][1][0] for k in members)
        bx0 = min(drawn[k][1][1] for k in members)
        by1 = max(drawn[k][1][2] for k in members)
        bx1 = max(drawn[k][1][3] for k in members)
        fine = np.zeros(((by1 - by0) * factor, (bx1 - bx0) * factor), dtype=np.uint8)
        move = np.array([bx0 * factor << _SHIFT, by0 * factor << _SHIFT], np.int32)
        # One call per polygon: a single fillPoly call with several polygons fills by parity, so overlaps would
        # come out empty instead of as a union.
        for k in members:
            cv2.fillPoly(fine, [drawn[k][0] - move], 255, shift=_SHIFT)
        for k in members:
            r0, c0, r1, c1 = drawn[k][1]
            block = fine[(r0 - by0) * factor : (r1 - by0) * factor, (c0 - bx0) * factor : (c1 - bx0) * factor]
            _averaged(block, factor, small[r0:r1, c0:c1])
    return small.astype(np.float32) * np.float32(1.0 / 255.0), (y0, x0)


def _clusters(boxes: list[tuple[int, int, int, int]]) -> list[list[int]]:
    # The indices of the non-empty boxes (row0, col0, row1, col1) grouped into chains of overlapping boxes, each in
    # input order: boxes of two different groups never overlap.
    keep = [k for k, b in enumerate(boxes) if b[2] > b[0] and b[3] > b[1]]
    root = {k: k for k in keep}

    def find(k: int) -> int:
        while root[k] != k:
            root[k] = root[root[k]]
            k = root[k]
        return k

    for i, a in enumerate(keep):
        g = boxes[a]
        for b in keep[i + 1 :]:
            h = boxes[b]
            if g[0] < h[2] and h[0] < g[2] and g[1] < h[3] and h[1] < g[3]:
                root[find(b)] = find(a)
    groups: dict[int, list[int]] = {}
    for k in keep:
        groups.setdefault(find(k), []).append(k)
    return list(groups.values())


def _cell_box(box: tuple[int, int, int, int], factor: int, shape: tuple[int, int]) -> tuple[int, int, int, int]:
    # fillPoly sets no pixel outside the box (x0, y0, x1, y1) of its fixed-point vertices; one cell of margin on
    # each side covers the rounding. Returns (row0, col0, row1, col1) of the cells, clipped to the canvas.
    h, w = shape
    fx0, fy0, fx1, fy1 = (v >> _SHIFT for v in box)
    return (
        max(fy0 // factor - 1, 0),
        max(fx0 // factor - 1, 0),
        min(fy1 // factor + 2, h),
        min(fx1 // factor + 2, w),
    )
