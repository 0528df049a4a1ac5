"""Anti-aliased polygon rasterisation shared by the grid renderer and the synthetic camera.

Polygons are filled on a canvas ``factor`` times finer than the target with OpenCV's fixed-point
vertices, then averaged down (area interpolation), so each output cell holds the fraction of its
area that the union of the polygons covers, to within 1 / factor**2.

The fine canvas is allocated, filled and averaged only in clusters of polygons whose cell boxes overlap, the
polygons' fixed-point vertices, their cell boxes and clusters and the block means are computed by compiled loops
(at the default factor 8 a block's filled pixels are counted eight at a time in 64-bit words), and the cells are
bit for bit those of averaging one whole canvas with each polygon's vertices computed alone
(:mod:`service.bench.render_reference`; ``tests/perception/test_perception_render_exact.py``).

Measured on the service bench's scenes (3-6 blocks, one a 96-vertex disc), in turn on each scene in one process:
:func:`coverage` 128 us against 233 us with the clusters, cell boxes and vertex moves in Python and a byte-wise
block mean per polygon (of those 233 us, 37 went to fillPoly and 53 to the block means).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import cv2
import numba
import numpy as np

__all__ = ["coverage", "coverage_patch", "coverage_vertices", "inset"]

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
_fixed_k = numba.njit(
    numba.void(numba.float64[:, ::1], numba.int64[::1], numba.float64, numba.float64, numba.float64,
               numba.int32[:, ::1], numba.int64[:, ::1], numba.int64[::1]),
    nogil=True, cache=True, boundscheck=False,
)(_fixed_points)


def _fixed_all(verts: np.ndarray, starts: np.ndarray, factor: int, origin: tuple[int, int]
               ) -> tuple[np.ndarray, np.ndarray, dict[int, np.ndarray]]:
    # :func:`_fixed` of every polygon (``verts[starts[k]:starts[k + 1]]``): the fixed-point vertices (N, 2) of the
    # polygons the compiled `_fixed_points` takes (bit for bit `_fixed`), each polygon's box of its fixed-point
    # vertices (x0, y0, x1, y1), and `_fixed` itself for the polygons that kernel leaves out (by index: their
    # vertices can be fewer, `inset` drops degenerate edges).
    k_all = starts.shape[0] - 1
    out = np.empty(verts.shape, np.int32)
    boxes = np.empty((k_all, 4), np.int64)
    ok = np.empty(k_all, np.int64)
    _fixed_k(verts, starts, float(factor), float(origin[0]), float(origin[1]), out, boxes, ok)
    alone: dict[int, np.ndarray] = {}
    flags = ok.tolist()
    if 0 in flags:
        for k in [k for k, good in enumerate(flags) if not good]:
            pts = _fixed(verts[starts[k] : starts[k + 1]], factor, origin)
            q = pts.reshape(-1, 2)
            boxes[k, :2] = q.min(axis=0)
            boxes[k, 2:] = q.max(axis=0)
            alone[k] = pts
    return out, boxes, alone


def _layout(boxes: Any, factor: int, h: int, w: int, fixed: Any, starts: Any, cells: Any, order: Any, spans: Any,
            moved: Any) -> int:
    # Each polygon's cells (row0, col0, row1, col1) from the box of its fixed-point vertices (x0, y0, x1, y1):
    # fillPoly sets no pixel outside that box, and one cell of margin on each side covers the rounding; clipped to
    # the canvas (h, w). Then the polygons with a non-empty cell box grouped into chains of overlapping boxes
    # (union-find, each chain's root its first polygon): ``order`` lists the polygons cluster by cluster,
    # each cluster's in input order and the clusters by their first polygon, ``spans[g] = (first, end, row0, col0,
    # row1, col1)`` cluster g's slice of ``order`` and the box of its polygons' cells, and ``moved`` the fixed-point
    # vertices of each polygon less its cluster's corner (whole fine pixels, as fillPoly draws them on the
    # cluster's own canvas; the rows of a polygon `_fixed_points` left out are not read). Returns the clusters'
    # count.
    n = boxes.shape[0]
    root = np.empty(n, np.int64)
    for k in range(n):
        x0 = boxes[k, 0] >> _SHIFT
        y0 = boxes[k, 1] >> _SHIFT
        x1 = boxes[k, 2] >> _SHIFT
        y1 = boxes[k, 3] >> _SHIFT
        cells[k, 0] = max(y0 // factor - 1, 0)
        cells[k, 1] = max(x0 // factor - 1, 0)
        cells[k, 2] = min(y1 // factor + 2, h)
        cells[k, 3] = min(x1 // factor + 2, w)
        root[k] = k if cells[k, 2] > cells[k, 0] and cells[k, 3] > cells[k, 1] else -1
    for a in range(n):
        if root[a] < 0:
            continue
        for b in range(a + 1, n):
            if root[b] < 0:
                continue
            if cells[a, 0] < cells[b, 2] and cells[b, 0] < cells[a, 2] and cells[a, 1] < cells[b, 3] \
                    and cells[b, 1] < cells[a, 3]:
                ra = a
                while root[ra] != ra:
                    ra = root[ra]
                rb = b
                while root[rb] != rb:
                    rb = root[rb]
                if ra != rb:
                    root[max(ra, rb)] = min(ra, rb)  # the root of a chain is its first polygon
    for k in range(n):
        if root[k] >= 0:
            r = k
            while root[r] != r:
                r = root[r]
            root[k] = r
    groups = 0
    at = 0
    for k in range(n):
        if root[k] != k:
            continue
        spans[groups, 0] = at
        spans[groups, 2] = h
        spans[groups, 3] = w
        spans[groups, 4] = 0
        spans[groups, 5] = 0
        for j in range(k, n):
            if root[j] == k:
                order[at] = j
                at += 1
                spans[groups, 2] = min(spans[groups, 2], cells[j, 0])
                spans[groups, 3] = min(spans[groups, 3], cells[j, 1])
                spans[groups, 4] = max(spans[groups, 4], cells[j, 2])
                spans[groups, 5] = max(spans[groups, 5], cells[j, 3])
        spans[groups, 1] = at
        mx = (spans[groups, 3] * factor) << _SHIFT
        my = (spans[groups, 2] * factor) << _SHIFT
        for m in range(spans[groups, 0], at):
            j = order[m]
            for v in range(starts[j], starts[j + 1]):
                moved[v, 0] = fixed[v, 0] - mx
                moved[v, 1] = fixed[v, 1] - my
        groups += 1
    return groups


def _area_members(fine: Any, factor: int, bits: int, cells: Any, order: Any, first: int, end: int, by0: int, bx0: int,
                  out: Any) -> None:
    # OpenCV's area interpolation by a power-of-two ``factor`` (factor * factor = 2 ** bits) of each polygon
    # ``order[first:end]``'s cells: cell (r, c) of ``out`` the mean of its factor x factor block of ``fine`` (whose
    # corner is cell (by0, bx0)) rounded to the nearest integer, halves up. That is OpenCV's cell: the canvas holds
    # only 0 and 255 (fillPoly's colour), so a block with k filled pixels averages to 255 k / area, which lies
    # halfway between two integers only when k = area / 2 (255 is odd and area a power of two), i.e. at 127.5, which
    # every rounding to nearest (half up or half to even) takes to 128; every other mean has one nearest integer.
    # Other factors go through OpenCV itself.
    rows = np.empty(out.shape[1] * factor, np.int32)  # no polygon's cells are wider than the canvas
    for m in range(first, end):
        k = order[m]
        r0, c0, r1, c1 = cells[k, 0], cells[k, 1], cells[k, 2], cells[k, 3]
        x0 = (c0 - bx0) * factor
        width = (c1 - c0) * factor
        for r in range(r0, r1):
            for x in range(width):
                rows[x] = 0
            top = (r - by0) * factor
            for i in range(top, top + factor):
                src = fine[i, x0 : x0 + width]  # (a row slice: the loop below then vectorises)
                for x in range(width):
                    rows[x] += src[x]
            for c in range(c1 - c0):
                s = 0
                for j in range(c * factor, (c + 1) * factor):
                    s += rows[j]
                out[r, c0 + c] = (2 * s + (1 << bits)) >> (bits + 1)


def _area_words(words: Any, cells: Any, order: Any, first: int, end: int, by0: int, bx0: int, out: Any) -> None:
    # `_area_members` for factor 8, on the canvas read as 64-bit words: a cell's block is one word in each of its 8
    # rows. The canvas holds only 0 and 255 (fillPoly's colour), so bit 0 of a byte says whether the pixel is
    # filled: the block's 8 words masked to those bits and added keep one count (0..8) per byte, and one multiply
    # adds the bytes into the top one (at most 64). The block's sum is 255 times that count, rounded as there.
    low = np.uint64(0x0101010101010101)
    top = np.uint64(56)
    acc = np.empty(words.shape[1], np.uint64)
    for m in range(first, end):
        k = order[m]
        r0, c0, r1, c1 = cells[k, 0], cells[k, 1], cells[k, 2], cells[k, 3]
        n = c1 - c0
        for r in range(r0, r1):
            i = (r - by0) * 8
            row = words[i, c0 - bx0 : c1 - bx0]  # (row slices: the loops vectorise)
            for c in range(n):
                acc[c] = row[c] & low
            for q in range(1, 8):
                row = words[i + q, c0 - bx0 : c1 - bx0]
                for c in range(n):
                    acc[c] += row[c] & low
            dst = out[r, c0:c1]
            for c in range(n):
                dst[c] = (510 * np.int64((acc[c] * low) >> top) + 64) >> 7


_layout_k = numba.njit(
    numba.int64(numba.int64[:, ::1], numba.int64, numba.int64, numba.int64, numba.int32[:, ::1], numba.int64[::1],
                numba.int64[:, ::1], numba.int64[::1], numba.int64[:, ::1], numba.int32[:, ::1]),
    nogil=True, cache=True, boundscheck=False,
)(_layout)
_members_k = numba.njit(
    numba.void(numba.uint8[:, ::1], numba.int64, numba.int64, numba.int64[:, ::1], numba.int64[::1], numba.int64,
               numba.int64, numba.int64, numba.int64, numba.uint8[:, ::1]),
    nogil=True, cache=True, boundscheck=False,
)(_area_members)
_words_k = numba.njit(
    numba.void(numba.uint64[:, ::1], numba.int64[:, ::1], numba.int64[::1], numba.int64, numba.int64, numba.int64,
               numba.int64, numba.uint8[:, ::1]),
    nogil=True, cache=True, boundscheck=False,
)(_area_words)


_SCALE = np.float32(1.0 / 255.0)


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
    return coverage_vertices(*_vertices(polygons), shape, factor)


def coverage_vertices(verts: np.ndarray, starts: np.ndarray, shape: tuple[int, int], factor: int = 8) -> np.ndarray:
    """:func:`coverage` of the polygons ``verts[starts[k]:starts[k + 1]]`` (``float64`` ``(N, 2)``, ``int64``
    ``(K + 1,)``; :func:`service.perception.catalog.placed_footprints` gives them in this form)."""
    h, w = shape
    out = np.zeros((h, w), dtype=np.float32)
    small, (y0, x0) = _covered(verts, starts, shape, factor)
    if small is not None:
        # The patch's cells scaled straight into their place (the same float32 products as coverage_patch's).
        np.multiply(small, _SCALE, out=out[y0 : y0 + small.shape[0], x0 : x0 + small.shape[1]])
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
    small, origin = _covered(*_vertices(polygons), shape, factor)
    if small is None:
        return np.zeros((0, 0), dtype=np.float32), (0, 0)
    return small.astype(np.float32) * _SCALE, origin


def _vertices(polygons: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    # The polygons as one float64 array of vertices (N, 2) and each one's first row (and the end).
    if not polygons:
        return np.zeros((0, 2), np.float64), np.zeros(1, np.int64)
    polys = [np.asarray(p, dtype=np.float64) for p in polygons]
    starts = np.array([0, *itertools.accumulate(len(p) for p in polys)], np.int64)
    return np.ascontiguousarray(np.concatenate(polys).reshape(-1, 2)), starts


def _covered(verts: np.ndarray, starts: np.ndarray, shape: tuple[int, int], factor: int
             ) -> tuple[np.ndarray | None, tuple[int, int]]:
    # The patch of :func:`coverage_patch` in 255ths (uint8) and its corner; None when nothing falls inside.
    h, w = shape
    n = starts.shape[0] - 1
    if n == 0:
        return None, (0, 0)
    # Only the bounding box of all polygons is drawn finely; the rest of the raster stays zero.
    canvas = np.empty(4, np.int64)
    if not _box_k(verts, w, h, canvas):
        raise ValueError("polygon vertices must be finite")
    x0, y0, x1, y1 = canvas.tolist()
    if x1 <= x0 or y1 <= y0:
        return None, (0, 0)
    shape_cells = (y1 - y0, x1 - x0)
    fixed, boxes, alone = _fixed_all(verts, starts, factor, (x0, y0))
    cells = np.empty((n, 4), np.int64)
    order = np.empty(n, np.int64)
    spans = np.empty((n, 6), np.int64)
    moved = np.empty_like(fixed)
    groups = _layout_k(boxes, factor, shape_cells[0], shape_cells[1], fixed, starts, cells, order, spans, moved)
    # fillPoly sets no pixel outside a polygon's cell box, and area interpolation by an integer factor averages each
    # cell's own factor x factor block and nothing else. So the fine canvas is drawn only for clusters of polygons
    # whose cell boxes overlap (chains of overlaps), each on a canvas of its own bounding box (its polygons' fixed-
    # point vertices moved by whole fine pixels, which moves fillPoly's integer rasterisation by as many pixels),
    # and averaged only in its polygons' cell boxes; every other cell's block is empty and stays 0. This gives
    # every cell the value of drawing all polygons on one canvas of the whole box and averaging it
    # (:mod:`service.bench.render_reference`), while most of a scene's canvas is never allocated, filled or read.
    small = np.zeros(shape_cells, dtype=np.uint8)
    bounds = starts.tolist()
    members = order.tolist()
    for first, end, by0, bx0, by1, bx1 in spans[:groups].tolist():
        fine = np.zeros(((by1 - by0) * factor, (bx1 - bx0) * factor), dtype=np.uint8)
        # One call per polygon: a single fillPoly call with several polygons fills by parity, so overlaps would
        # come out empty instead of as a union.
        for k in members[first:end]:
            if k in alone:
                pts = alone[k] - np.array([bx0 * factor << _SHIFT, by0 * factor << _SHIFT], np.int32)
            else:
                pts = moved[bounds[k] : bounds[k + 1]]
            cv2.fillPoly(fine, [pts], 255, shift=_SHIFT)
        if factor == 8:
            _words_k(fine.view(np.uint64), cells, order, first, end, by0, bx0, small)
        elif factor & (factor - 1) == 0:
            _members_k(fine, factor, 2 * (factor.bit_length() - 1), cells, order, first, end, by0, bx0, small)
        else:
            for k in members[first:end]:
                r0, c0, r1, c1 = cells[k].tolist()
                block = fine[(r0 - by0) * factor : (r1 - by0) * factor, (c0 - bx0) * factor : (c1 - bx0) * factor]
                small[r0:r1, c0:c1] = cv2.resize(block, (c1 - c0, r1 - r0), interpolation=cv2.INTER_AREA)
    return small, (y0, x0)
