"""Camera images to object lists.

Pipeline (all OpenCV/numpy, no learned model):

0. **Working resolution** (:func:`working_factor`). An image whose pixels are much finer than
   a workspace unit (a 640 x 480 camera over the 200 x 200 workspace) is first reduced twice by
   area averaging, with the calibration rescaled to match; pixel distances below are quoted at
   full resolution and halved with it. Poses come from region moments, which keep sub-pixel
   precision, so the reduction costs little accuracy and a quarter of the pixels.
1. **Table model** (:mod:`service.perception.table`): the table's colour at every pixel, from
   a robust smooth fit to this image or from the cell's empty-table image.
2. **Pixel classes.** A pixel is *dark* (outline) when every channel is below 45 % of the
   table's there, and *coloured* when its ratio to the table has a colour of its own (a
   shadow or a grain line is only darker), it is saturated, and its hue lies within 30 degrees
   of a catalog colour; dark or coloured pixels are foreground. A table whose own colour is
   close to a catalog colour (a pink table, a green mat, brown wood) is therefore no block.
3. **Seeds.** Each catalog colour's mask is eroded by one pixel and split into connected
   components. The dark outlines that every block carries separate touching blocks, also of
   the same colour.
4. **Regions.** Every foreground pixel joins the nearest seed (Euclidean distance, at most
   :data:`SEED_REACH_PX`), which gives the outline back to its block and splits a shared
   outline between two touching blocks down the middle.
5. **Geometry**, in workspace units through the calibration: area and centroid from the
   region's pixels weighted by their workspace area; scale from area; rotation from the second
   moments (rectangle), the minimum-area rectangle (square) or the minimum enclosing triangle
   (triangle). Among the catalog types of the region's colour (all types if none matches) the
   one whose fitted footprint overlaps the region best is chosen; that overlap (IoU) is the
   confidence.

A region whose best fit overlaps poorly and whose area is close to several blocks is split
with a distance-transform watershed (for same-colour blocks whose outlines blurred away).

Speed (a 640 x 480 JPEG of 6 blocks, ``artgrid bench perception``; CPU time figures are thread
CPU time with one OpenCV thread, the previous and the current code interleaved on the bench's
10 images in one process, on this shared 2-core machine). Kept, each leaving every object and
pose bit for bit as it was (checked on the bench images and 40 harder-camera shots, with and
without an empty-table image):

- the table fit's normal equations as one product and OpenCV's Cholesky solve (numpy's solve
  spent more in checks than in the 6 x 6 work): 0.68 -> 0.57 ms per fit;
- each window's pixel tests as whole-window OpenCV passes on the ratio image (no gather of the
  candidate pixels), the table + offset interpolated from the fit's raster directly, the catalog's
  per-class figures worked out once, the colour scores vectorised;
- the footprint overlap composed in plain floats for up to 8 vertices (0.14 -> 0.09 ms per square)
  and a region's outline traced only for the square and triangle orientations (0.06 -> 0.02 ms
  per region); the default calibration and catalog, and the reduced calibration, made once.

Together 11.3 against 12.6 ms of CPU per image (0.89x; 0.85x in a quieter moment). Rejected:

- decoding a JPEG at half size in the JPEG decoder (``cv2.IMREAD_REDUCED_COLOR_2``) instead of
  decoding it whole and area-averaging: 1.1 against 2.0 ms, but the decoder's reduction keeps
  frequencies area averaging damps, so block edges move: on the 200 harder-camera shots fed as
  their JPEG bytes the median centre error rose from 0.10 to 0.12 units and the rotation error
  from 0.22 to 0.28 degrees (a 3-tap blur after it: 0.093 against 0.087 units on 36 untilted
  shots). A test holds that JPEG bytes and their decoded picture give the same objects.
- the table fit's samples averaged from the coarse pass's raster (0.13 ms): the rounding of that
  raster moves the fit, and the median rotation error went from 0.221 to 0.229 degrees;
- the dark test as a threshold on the ratio instead of on whole pixel values: four passes fewer
  per window (about 0.15 ms an image), but marker-calibrated centre errors moved (0.432 -> 0.436 units);
- one OpenCV thread instead of two: no difference in the bench (16.0 against 16.0 ms, 16.8
  against 16.9 ms in two runs), so OpenCV keeps its default.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from service.perception.calibration import Calibration
from service.perception.catalog import Catalog, ObjectType
from service.perception.imageio import DEFAULT_LIMITS, ImageLimits, load_image
from service.perception.objects import MAX_SCALE, MIN_SCALE, DetectedObject
from service.perception.raster import inset
from service.perception.table import OFFSET as _OFFSET
from service.perception.table import TableModel, check_background, tint_of

__all__ = ["SEED_REACH_PX", "WORKING_UNITS_PER_PIXEL", "detect", "working_factor"]

SEED_REACH_PX = 6.0
"""How far (full-resolution pixels) outline pixels may lie from their block's coloured interior."""

_DARK_RATIO = 0.45
_MIN_TINT = 0.2  # deviation of the pixel/table ratio from grey that marks a block, not the table
_HUE_TOLERANCE = 15  # OpenCV hue units (0-180), i.e. 30 degrees
_MIN_SATURATION = 70
_MIN_AREA_FRACTION = 0.3  # of the smallest candidate type's area at scale 1
_SPLIT_IOU = 0.8
_SIZE_OK = (0.8, 1.25)  # scales that are fully plausible; confidence falls to 0 at 0.5 and 1.8
_HUE_EXACT = 3  # hue units (0-180) of drift (jitter, a colour cast) that cost no confidence
_RIDGE_RATIO = 0.12  # depth of a line dip, relative to the brightness around it, that marks an outline
_RIDGE = {  # outline filter per working factor: about 7 full-resolution pixels across
    1: cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7)),
    2: cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)),
}
WORKING_UNITS_PER_PIXEL = 1.0
"""Coarsest pixel (workspace units) that :func:`detect` reduces an image to; see :func:`working_factor`."""
_MIN_WORKING_SIDE = 160  # pixels: a reduced image keeps at least this many along each side
_ERODE_KERNEL = np.ones((3, 3), np.uint8)
_COARSE = 4  # reduction of the coarse pass that finds the windows worth a full-resolution look
_COARSE_SATURATION = 50  # looser than _MIN_SATURATION: edge pixels mix with the table
_COARSE_HUE_SLACK = 4  # hue units (0-180) added to _HUE_TOLERANCE in the coarse pass
_COARSE_TINT = 0.12
_HUE_COS = np.cos(np.arange(256) * (math.pi / 90.0))
_HUE_SIN = np.sin(np.arange(256) * (math.pi / 90.0))
_WINDOW_CONTEXT = 4  # pixels of context a window keeps beyond the reach: erosion, the 7 x 7 outline filter


@dataclass(frozen=True)
class _Fit:
    type: ObjectType
    x: float
    y: float
    rotation: float
    scale: float
    iou: float
    colour: float = 1.0

    @property
    def confidence(self) -> float:
        """Shape fit x colour match x plausibility of the size."""
        s = self.scale
        size = 1.0 if _SIZE_OK[0] <= s <= _SIZE_OK[1] else max(
            0.0, 1.0 - (_SIZE_OK[0] - s) / 0.3 if s < _SIZE_OK[0] else 1.0 - (s - _SIZE_OK[1]) / 0.55
        )
        return min(max(self.iou, 0.0), 1.0) * self.colour * size


@dataclass(frozen=True)
class _Colours:
    """What the pixel passes need to know of a catalog, worked out once per catalog."""

    classes: list[tuple[int, list[ObjectType]]]  # (hue 0-180, types sharing that colour)
    nearest: np.ndarray  # LUT over hue: index of the nearest class
    close: np.ndarray  # LUT over hue: 255 within tolerance of a class, else 0
    hue: np.ndarray  # per class: its hue
    half: np.ndarray  # per class: half the hue distance to the nearest other class (45 when alone)
    min_area: np.ndarray  # per class: the smallest member's area at scale 1
    types: tuple[ObjectType, ...]  # the whole catalog
    smallest: float  # the smallest type's area at scale 1


@functools.lru_cache(maxsize=16)
def _colour_model(types: tuple[ObjectType, ...]) -> _Colours:
    """:func:`_colour_classes`, their :func:`_hue_tables` and per-class figures, kept per catalog."""
    classes = _colour_classes(types)
    nearest, close = _hue_tables(classes)
    hues = [h for h, _ in classes]
    half = [
        (min((min(abs(o - h), 180 - abs(o - h)) for j, o in enumerate(hues) if j != k), default=90) / 2.0)
        for k, h in enumerate(hues)
    ]
    out = _Colours(
        classes,
        nearest,
        close,
        np.array(hues, dtype=np.float64),
        np.array(half, dtype=np.float64),
        np.array([min(t.area for t in m) for _, m in classes], dtype=np.float64),
        types,
        min(t.area for t in types),
    )
    for a in (out.nearest, out.close, out.hue, out.half, out.min_area):
        a.setflags(write=False)
    return out


def _colour_classes(catalog: Iterable[ObjectType]) -> list[tuple[int, list[ObjectType]]]:
    """Group types by hue: (hue 0-180, types sharing that colour)."""
    classes: list[tuple[int, list[ObjectType]]] = []
    for t in catalog:
        px = np.array([[t.colour_bgr]], dtype=np.uint8)
        hue = int(cv2.cvtColor(px, cv2.COLOR_BGR2HSV)[0, 0, 0])
        for h, members in classes:
            if min(abs(h - hue), 180 - abs(h - hue)) <= 3:
                members.append(t)
                break
        else:
            classes.append((hue, [t]))
    return classes


def _hue_tables(classes: list[tuple[int, list[ObjectType]]]) -> tuple[np.ndarray, np.ndarray]:
    """Look-up tables over OpenCV hue (0-179, padded to 256): the nearest colour class, and 255 within
    tolerance of one (0 elsewhere)."""
    hues = np.arange(256, dtype=np.int16)
    dist = np.stack([np.minimum(np.abs(hues - hc), 180 - np.abs(hues - hc)) for hc, _ in classes], axis=0)
    nearest = np.argmin(dist, axis=0).astype(np.uint8)
    close = np.where(np.min(dist, axis=0) <= _HUE_TOLERANCE, 255, 0).astype(np.uint8)
    close[180:] = 0
    return nearest, close


def _colour_scores(hue: np.ndarray, labels: np.ndarray, klass: np.ndarray, colours: _Colours) -> np.ndarray:
    """How well each seed's mean hue matches its colour class: 1 on it, 0 halfway to the next class.

    ``hue`` and ``labels`` are the seed pixels' hues and seed labels (0 for a dropped part),
    ``klass`` the colour class of seeds 1..n; the result is indexed by seed label (entry 0 unused).
    """
    n = len(klass)
    # A circular mean of the hue per seed, from look-up tables of the hue's cosine and sine.
    c = np.bincount(labels, weights=_HUE_COS[hue], minlength=n + 1)[1:]
    s = np.bincount(labels, weights=_HUE_SIN[hue], minlength=n + 1)[1:]
    mean = (np.degrees(np.arctan2(s, c)) / 2.0) % 180.0
    d = np.abs(mean - colours.hue[klass])
    d = np.minimum(d, 180.0 - d)
    score = 1.0 - np.maximum(d - _HUE_EXACT, 0.0) / np.maximum(colours.half[klass] - _HUE_EXACT, 1.0)
    out: np.ndarray = np.concatenate([[0.0], np.clip(score, 0.0, 1.0)])
    return out


def _orientation(t: ObjectType, pts: np.ndarray, cx: float, cy: float, moments: tuple[float, float, float]) -> float:
    """Rotation estimate (degrees CCW) for type ``t`` from boundary points ``pts`` (workspace)."""
    if t.shape == "disc" or t.symmetry_deg <= 0:
        return 0.0
    if t.shape == "rectangle":
        mu20, mu02, mu11 = moments
        phi = 0.5 * math.atan2(2.0 * mu11, mu20 - mu02)  # major axis, y-down frame
        return t.normalise_rotation(-math.degrees(phi))
    if t.shape == "square":
        box = cv2.boxPoints(cv2.minAreaRect(pts.astype(np.float32)))
        # Average the four edge directions on the 4-fold circle to damp staircase noise.
        acc = 0j
        for k in range(4):
            d = box[(k + 1) % 4] - box[k]
            ang = math.atan2(-float(d[1]), float(d[0]))
            acc += math.hypot(float(d[0]), float(d[1])) * complex(math.cos(4 * ang), math.sin(4 * ang))
        return t.normalise_rotation(math.degrees(math.atan2(acc.imag, acc.real)) / 4.0)
    hull = cv2.convexHull(pts.astype(np.float32))
    _, tri = cv2.minEnclosingTriangle(hull)
    acc = 0j
    for vx, vy in tri.reshape(-1, 2):
        phi = math.atan2(-(float(vy) - cy), float(vx) - cx) - math.pi / 2.0
        acc += complex(math.cos(3 * phi), math.sin(3 * phi))
    return t.normalise_rotation(math.degrees(math.atan2(acc.imag, acc.real)) / 3.0)


class _Region:
    """One segmented region: its pixel mask in a bounding box and workspace statistics."""

    def __init__(self, mask: np.ndarray, y0: int, x0: int, cal: Calibration) -> None:
        self.mask = mask
        self.y0, self.x0 = y0, x0
        m8 = mask.view(np.uint8) if mask.dtype == np.bool_ else mask.astype(np.uint8)
        self.mask8 = m8
        if cal.is_affine:
            # Affine map: every pixel covers the same workspace area and moments map linearly,
            # so the image moments (OpenCV, in C) give the workspace ones exactly.
            # Plain floats: for 2 x 2 maps numpy's per-call overhead is most of the cost.
            mo = cv2.moments(m8, binaryImage=True)
            n = float(mo["m00"])
            hm = cal.homography
            k = float(hm[2, 2])
            a, b, tx = float(hm[0, 0]) / k, float(hm[0, 1]) / k, float(hm[0, 2]) / k
            c, d, ty = float(hm[1, 0]) / k, float(hm[1, 1]) / k, float(hm[1, 2]) / k
            self.pixels = n
            self.area = n * abs(a * d - b * c)
            self.cx = self.cy = 0.0
            self.moments = (0.0, 0.0, 0.0)
            if n > 0:
                u, v = mo["m10"] / n + x0 + 0.5, mo["m01"] / n + y0 + 0.5
                self.cx, self.cy = a * u + b * v + tx, c * u + d * v + ty
                s20, s11, s02 = mo["mu20"] / n, mo["mu11"] / n, mo["mu02"] / n
                # (A S A^T) for A = [[a, b], [c, d]] and S = [[s20, s11], [s11, s02]].
                self.moments = (
                    a * a * s20 + 2.0 * a * b * s11 + b * b * s02,
                    c * c * s20 + 2.0 * c * d * s11 + d * d * s02,
                    a * c * s20 + (a * d + b * c) * s11 + b * d * s02,
                )
            self._cal = cal
            return
        vv, uu = np.nonzero(mask)
        img_pts = np.stack([uu + (x0 + 0.5), vv + (y0 + 0.5)], axis=1)
        ws = cal.to_workspace(img_pts)
        wgt = cal.pixel_area(img_pts)
        self.pixels = float(len(uu))
        self.area = float(wgt.sum())
        self.cx = float((ws[:, 0] * wgt).sum() / self.area)
        self.cy = float((ws[:, 1] * wgt).sum() / self.area)
        dx, dy = ws[:, 0] - self.cx, ws[:, 1] - self.cy
        self.moments = (
            float((dx * dx * wgt).sum() / self.area),
            float((dy * dy * wgt).sum() / self.area),
            float((dx * dy * wgt).sum() / self.area),
        )
        self._cal = cal

    @functools.cached_property
    def boundary(self) -> np.ndarray:
        """The outer outline's pixel centres in workspace units, ``(N, 2)`` (found when first asked for:
        only the square and triangle orientations use it)."""
        contours, _ = cv2.findContours(self.mask8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        outline = max(contours, key=len).reshape(-1, 2).astype(np.float64)
        outline += np.array([self.x0 + 0.5, self.y0 + 0.5])
        cal = self._cal
        if cal.is_affine:
            hm = cal.homography / cal.homography[2, 2]
            out: np.ndarray = outline @ hm[:2, :2].T + hm[:2, 2]
            return out
        return cal.to_workspace(outline)

    def iou(self, t: ObjectType, x: float, y: float, rot: float, scale: float, cal: Calibration) -> float:
        """Soft overlap of a fitted footprint with the region, computed in the region's box.

        The footprint is rasterised as :func:`service.perception.raster.coverage_patch` does (4 x
        supersampled, edges moved in by half a fine pixel), with the pose, the calibration and the
        box origin composed into one 3 x 3 map so that a fit costs a handful of array operations.
        """
        h, w = self.mask.shape
        r = math.radians(rot)
        c, s = scale * math.cos(r), scale * math.sin(r)
        # Local footprint -> workspace (rotation, scale, centroid) -> image -> this box, composed in
        # plain floats (numpy's per-call overhead is most of the cost for 3 x 3 maps and a few vertices):
        # rows of inverse @ [[c, s, x], [-s, c, y], [0, 0, 1]], then the box origin subtracted.
        (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = cal.inverse.tolist()
        m20, m21, m22 = i20 * c - i21 * s, i20 * s + i21 * c, i20 * x + i21 * y + i22
        x0, y0 = self.x0, self.y0
        m00, m01, m02 = i00 * c - i01 * s - x0 * m20, i00 * s + i01 * c - x0 * m21, i00 * x + i01 * y + i02 - x0 * m22
        m10, m11, m12 = i10 * c - i11 * s - y0 * m20, i10 * s + i11 * c - y0 * m21, i10 * x + i11 * y + i12 - y0 * m22
        local = _local_vertices(t)
        if len(local) <= 8:
            poly = []
            for lx, ly in local:
                z = m20 * lx + m21 * ly + m22
                if abs(z) < 1e-12:
                    cal.to_image(t.footprint(x, y, rot, scale))  # raises the calibration's error
                poly.append(((m00 * lx + m01 * ly + m02) / z, (m10 * lx + m11 * ly + m12) / z))
            us, vs = [p[0] for p in poly], [p[1] for p in poly]
            lo_u, lo_v, hi_u, hi_v = min(us), min(vs), max(us), max(vs)
        else:
            hom = _local_polygon(t) @ np.array([[m00, m10, m20], [m01, m11, m21], [m02, m12, m22]])
            zs = hom[:, 2:3]
            if float(np.abs(zs).min()) < 1e-12:
                cal.to_image(t.footprint(x, y, rot, scale))  # raises the calibration's error
            arr = hom[:, :2] / zs
            lo, hi = arr.min(axis=0), arr.max(axis=0)
            lo_u, lo_v, hi_u, hi_v = float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])
        px, py = max(math.floor(lo_u) - 1, 0), max(math.floor(lo_v) - 1, 0)
        px1, py1 = min(math.ceil(hi_u) + 1, w), min(math.ceil(hi_v) + 1, h)
        covered = inter = 0.0
        if px1 > px and py1 > py:
            f = _IOU_FACTOR
            fine = np.zeros(((py1 - py) * f, (px1 - px) * f), dtype=np.uint8)
            if len(local) <= 8:
                pts = _inset_fine([((u - px) * f - 0.5, (v - py) * f - 0.5) for u, v in poly])
                fixed = np.array([(round(u * (1 << _SHIFT)), round(v * (1 << _SHIFT))) for u, v in pts], np.int32)
            else:
                fixed = np.round(inset((arr - np.array([px, py])) * f - 0.5, 0.5) * (1 << _SHIFT)).astype(np.int32)
            cv2.fillPoly(fine, [fixed.reshape(-1, 1, 2)], 255, shift=_SHIFT)
            small = cv2.resize(fine, (px1 - px, py1 - py), interpolation=cv2.INTER_AREA)
            covered = float(cv2.sumElems(small)[0]) / 255.0
            inside = self.mask8[py:py1, px:px1]
            inter = float(cv2.sumElems(cv2.bitwise_and(small, small, mask=inside))[0]) / 255.0
        # Footprint area that falls outside the box counts against the fit.
        outside = max(t.area * scale * scale / max(self.area / max(self.pixels, 1.0), 1e-12) - covered, 0.0)
        union = self.pixels + covered - inter + outside
        return inter / union if union > 0 else 0.0


_IOU_FACTOR = 4  # supersampling of the footprint in the overlap score
_SHIFT = 8  # fractional bits of the fixed-point vertices handed to fillPoly


@functools.lru_cache(maxsize=64)
def _local_vertices(t: ObjectType) -> tuple[tuple[float, float], ...]:
    """The footprint vertices of ``t`` at scale 1 and rotation 0 as plain floats, kept per type."""
    return tuple((float(u), float(v)) for u, v in t.local_polygon())


@functools.lru_cache(maxsize=64)
def _local_polygon(t: ObjectType) -> np.ndarray:
    """Homogeneous ``(N, 3)`` footprint vertices of ``t`` at scale 1 and rotation 0, kept per type."""
    p = t.local_polygon()
    out = np.concatenate([p, np.ones((len(p), 1))], axis=1)
    out.setflags(write=False)
    return out


def _inset_fine(p: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """:func:`service.perception.raster.inset` by half a fine pixel; plain floats for a few vertices."""
    n = len(p)
    edges = []
    area2 = 0.0
    for i in range(n):
        (ax, ay), (bx, by) = p[i], p[(i + 1) % n]
        ex, ey = bx - ax, by - ay
        length = math.hypot(ex, ey)
        if length <= 1e-12:
            return [(float(u), float(v)) for u, v in inset(np.array(p), 0.5)]
        edges.append((ex / length, ey / length))
        area2 += ax * by - bx * ay
    sign = 1.0 if area2 > 0 else -1.0
    normals = [(-sign * ey, sign * ex) for ex, ey in edges]
    out = []
    for i in range(n):
        (nx, ny), (qx, qy) = normals[i], normals[i - 1]
        denom = max(1.0 + nx * qx + ny * qy, 1e-6)
        out.append((p[i][0] + 0.5 * (nx + qx) / denom, p[i][1] + 0.5 * (ny + qy) / denom))
    return out


def _fit(region: _Region, types: list[ObjectType], cal: Calibration, colour: float = 1.0) -> _Fit | None:
    """The type among ``types`` whose fitted footprint overlaps ``region`` best (``colour``: the region's hue score)."""
    best: _Fit | None = None
    for t in types:
        scale = math.sqrt(region.area / t.area)
        if not MIN_SCALE <= scale <= MAX_SCALE:
            continue
        rot = _orientation(t, region.boundary, region.cx, region.cy, region.moments)
        iou = region.iou(t, region.cx, region.cy, rot, scale, cal)
        if best is None or iou > best.iou:
            best = _Fit(t, region.cx, region.cy, rot, scale, iou, colour)
    return best


def _split(mask: np.ndarray) -> list[np.ndarray]:
    """Watershed on the distance transform: one part per well-separated interior peak."""
    m = mask.astype(np.uint8)
    dist = cv2.distanceTransform(m, cv2.DIST_L2, 5)
    if dist.max() <= 0:
        return [mask]
    peaks = (dist >= 0.6 * dist.max()).astype(np.uint8)
    count, markers = cv2.connectedComponents(peaks)
    if count <= 2:
        return [mask]
    markers = markers.astype(np.int32) + 1
    markers[(m > 0) & (peaks == 0)] = 0
    shaded = cv2.cvtColor(cv2.normalize(-dist, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    cv2.watershed(shaded, markers)
    return [(markers == k) & mask for k in range(2, count + 1) if np.any((markers == k) & mask)]


def detect(
    image: bytes | bytearray | memoryview | np.ndarray,
    calibration: Calibration | None = None,
    catalog: Catalog | None = None,
    *,
    limits: ImageLimits = DEFAULT_LIMITS,
    min_confidence: float = 0.5,
    background: bytes | bytearray | memoryview | np.ndarray | None = None,
) -> list[DetectedObject]:
    """Find catalog objects in a colour image.

    Parameters
    ----------
    image : bytes or numpy.ndarray
        PNG or JPEG bytes, or an HxWx3 ``uint8`` array in **BGR** order (OpenCV's); grey
        images are rejected with :class:`ImageDecodeError`.
    calibration : Calibration, optional
        Image-to-workspace map; by default the whole image spans the 200 x 200 workspace.
    catalog : Catalog, optional
        Types to look for; defaults to :meth:`Catalog.default`.
    limits : ImageLimits
        Size limits checked before decoding.
    min_confidence : float
        Regions whose best fit overlaps less than this are dropped as clutter.
    background : bytes or numpy.ndarray, optional
        The cell's empty table seen by the same camera (same size); when given it is the table
        model, so texture and fixed shadows of the table are recognised as table.

    Returns
    -------
    list of DetectedObject
        In workspace units, ordered by y then x. Rotations are normalised modulo the type's
        symmetry (0 for a disc).
    """
    img = load_image(image, limits)
    ref = None if background is None else load_image(background, limits)
    if ref is not None:
        check_background(img, ref)
    h, w = img.shape[:2]
    cal = calibration or _identity(w, h)
    cat = catalog or _default_catalog()
    factor = working_factor(w, h, cal)
    if factor > 1:
        img, cal = _reduce(img, cal, factor)
        if ref is not None:
            ref = cv2.resize(ref, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_AREA)
        h, w = img.shape[:2]
    reach = SEED_REACH_PX / factor
    colours = _colour_model(tuple(cat))
    coarse = cv2.resize(img, (max(w // _COARSE, 1), max(h // _COARSE, 1)), interpolation=cv2.INTER_AREA)
    table = TableModel(img, ref)
    px_area = float(cal.pixel_area(np.array([[w / 2.0, h / 2.0]]))[0])
    found: list[_Fit] = []
    for box in _candidate_boxes(img, coarse, table, colours, px_area, reach):
        found.extend(
            _detect_window(img, table, box, colours, cal, px_area, min_confidence, reach, _RIDGE[factor])
        )
    out = [
        DetectedObject(f.type.id, f.x, f.y, f.rotation, f.scale, round(float(f.confidence), 4))
        for f in found
        if f.iou >= min_confidence
    ]
    out.sort(key=lambda o: (round(o.y, 6), round(o.x, 6), o.type))
    return out


def working_factor(width: int, height: int, calibration: Calibration) -> int:
    """By how much :func:`detect` reduces an image before looking at its pixels (1 or 2).

    An image is worked on at half resolution when a pixel there still covers at most
    :data:`WORKING_UNITS_PER_PIXEL` workspace units, i.e. when a block is still tens of pixels across
    and its outline still dips below its colour. A 640 x 480 camera over the 200 x 200 workspace
    (0.31 x 0.42 units per pixel) qualifies, also tilted so that the workspace fills part of the
    image; smaller or coarser images are worked on as they are.
    """
    if min(width, height) < 2 * _MIN_WORKING_SIDE:
        return 1
    return 2 if 2.0 * calibration.units_per_pixel(width, height) <= WORKING_UNITS_PER_PIXEL else 1


@functools.lru_cache(maxsize=8)
def _identity(width: int, height: int) -> Calibration:
    """:meth:`Calibration.identity`, kept per image size (a calibration is immutable)."""
    return Calibration.identity(width, height)


@functools.cache
def _default_catalog() -> Catalog:
    """:meth:`Catalog.default`, made once (a catalog is immutable)."""
    return Catalog.default()


def _reduce(img: np.ndarray, cal: Calibration, factor: int) -> tuple[np.ndarray, Calibration]:
    """The image reduced ``factor`` times by area averaging, and the calibration of the reduced image."""
    h, w = img.shape[:2]
    rw, rh = w // factor, h // factor
    small = np.asarray(cv2.resize(img, (rw, rh), interpolation=cv2.INTER_AREA), dtype=np.uint8)
    # Reduced pixel coordinate u' covers full-resolution u = u' * w / rw (continuous coordinates).
    return small, _scaled(cal.homography.tobytes(), cal.workspace, w / rw, h / rh)


@functools.lru_cache(maxsize=32)
def _scaled(homography: bytes, workspace: tuple[int, int], sx: float, sy: float) -> Calibration:
    """The calibration ``homography`` (3 x 3 float64 bytes) after reduced pixel (u', v') became (sx u', sy v').

    Kept per calibration and reduction: every image of a cell shares them, and a calibration costs an
    inverse and checks to make.
    """
    h = np.frombuffer(homography, dtype=np.float64).reshape(3, 3)
    return Calibration(h @ np.diag([sx, sy, 1.0]), workspace)


def _candidate_boxes(
    img: np.ndarray,
    small: np.ndarray,
    table: TableModel,
    colours: _Colours,
    px_area: float,
    reach: float,
) -> list[tuple[int, int, int, int]]:
    """Windows ``(y0, y1, x0, x1)`` of the image that may hold a block, from a coarse pass.

    ``small`` is the image reduced :data:`_COARSE` times by area averaging (a block's interior keeps its
    colour; its edges mix with the table); the pixel tests of the full pass are applied with
    looser thresholds. Each group of candidate pixels gives a window grown by everything the
    full pass looks at around a seed (outline reach, erosion, the outline filter); windows that
    overlap are merged, so a pixel that could join two seeds lies in one window with both.
    """
    h, w = img.shape[:2]
    f = _COARSE
    hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
    hue, sat, _ = cv2.split(hsv)
    loose = cv2.dilate(colours.close, np.ones((1, 2 * _COARSE_HUE_SLACK + 1), np.uint8))  # hue tolerance widened
    loose[180:] = 0
    _, cand = cv2.threshold(sat, _COARSE_SATURATION - 1, 255, cv2.THRESH_BINARY)
    cand = cv2.bitwise_and(cand, cv2.LUT(hue, loose))
    idx = np.flatnonzero(cand)
    if len(idx) == 0:
        return []
    tab = table.reduced(f)
    tinted = tint_of(small.reshape(-1, 3)[idx], tab.reshape(-1, 3)[idx]) > _COARSE_TINT
    mask = np.zeros(cand.size, dtype=np.uint8)
    mask[idx[tinted]] = 255
    count, _, stats, _ = cv2.connectedComponentsWithStats(mask.reshape(cand.shape), connectivity=8)
    # A seed holds at least this many full-resolution pixels; a group of coarse pixels that
    # cannot hold a quarter of that, edges lost to mixing included, is noise.
    smallest_seed = _MIN_AREA_FRACTION * colours.smallest * MIN_SCALE / px_area
    min_coarse = max(1.0, 0.25 * smallest_seed / (f * f))
    margin = f + math.ceil(reach) + 1 + _WINDOW_CONTEXT
    boxes: list[list[int]] = []
    for lab in range(1, count):
        bx, by, bw, bh, area = (int(v) for v in stats[lab])
        if area < min_coarse:
            continue
        y0, y1 = max(by * f - margin, 0), min((by + bh) * f + margin, h)
        boxes.append([y0, y1, max(bx * f - margin, 0), min((bx + bw) * f + margin, w)])
    merged = True
    while merged and len(boxes) > 1:
        merged = False
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                if a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]:
                    boxes[i] = [min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3])]
                    del boxes[j]
                    merged = True
                    break
            if merged:
                break
    return [(b[0], b[1], b[2], b[3]) for b in sorted(boxes)]


def _detect_window(
    full: np.ndarray,
    model: TableModel,
    box: tuple[int, int, int, int],
    colours: _Colours,
    cal: Calibration,
    px_area: float,
    min_confidence: float,
    reach: float,
    ridge_kernel: np.ndarray,
) -> list[_Fit]:
    """The full-resolution pass (pixel classes, seeds, regions, fits) inside one window of the image."""
    wy0, wy1, wx0, wx1 = box
    img = full[wy0:wy1, wx0:wx1]
    h, w = img.shape[:2]
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    hue, sat, val = cv2.split(hsv)
    nearest = cv2.LUT(hue, colours.nearest)
    # Each pixel against its table colour: the per-channel ratio (pixel + offset) / (table + offset),
    # over the whole window in a few OpenCV passes (cheaper than gathering the candidate pixels).
    t8 = model.window(wy0, wy1, wx0, wx1, offset=True)
    r_b, r_g, r_r = cv2.split(cv2.divide(cv2.addWeighted(img, 1.0, img, 0.0, _OFFSET, dtype=cv2.CV_32F), t8))
    hi = cv2.max(cv2.max(r_b, r_g), r_r)
    # Dark: every channel below _DARK_RATIO of the table's (on the ratio's offset scale), i.e. below
    # _DARK_RATIO * t8 - OFFSET, rounded to whole pixel values.
    thr = cv2.convertScaleAbs(t8, alpha=_DARK_RATIO, beta=-_OFFSET)
    d_b, d_g, d_r = cv2.split(cv2.compare(img, thr, cv2.CMP_LT))
    dark = cv2.bitwise_and(cv2.bitwise_and(d_b, d_g), d_r)  # 0 / 255
    # Coloured: saturated, of a catalog hue, not dark, and tinted against the table: the smallest
    # channel ratio below (1 - _MIN_TINT) of the largest. Masks are 0 / 255 bytes, combined by OpenCV.
    tinted = cv2.compare(cv2.min(cv2.min(r_b, r_g), r_r), cv2.multiply(hi, 1.0 - _MIN_TINT), cv2.CMP_LT)
    _, cand = cv2.threshold(sat, _MIN_SATURATION - 1, 255, cv2.THRESH_BINARY)
    cand = cv2.bitwise_and(cand, cv2.LUT(hue, colours.close))
    saturated = cv2.bitwise_and(cand, cv2.bitwise_and(tinted, cv2.bitwise_not(dark)))
    foreground = cv2.bitwise_or(dark, saturated)
    # Thin dark lines (the outlines) dip below their surroundings even where blur has lifted
    # them above the dark threshold; keeping them out of the seeds keeps touching blocks apart.
    ridge = cv2.morphologyEx(val, cv2.MORPH_BLACKHAT, ridge_kernel)
    # The dip is measured against the closed brightness (pixel + dip), i.e. the block's own, so a
    # dark table does not make every small dip on a bright block look like an outline.
    shallow = cv2.compare(ridge, cv2.convertScaleAbs(val, alpha=_RIDGE_RATIO / (1.0 - _RIDGE_RATIO)), cv2.CMP_LT)
    seedable = cv2.bitwise_and(saturated, shallow)
    # One byte per pixel: 1 + the colour class of a seedable pixel, 0 elsewhere.
    classed = cv2.bitwise_and(cv2.add(nearest, 1), seedable)

    # Seeds: each colour's pixels eroded by one pixel, split into connected parts. A pixel
    # survives the erosion of its colour's mask when its whole 3 x 3 neighbourhood has its
    # colour, i.e. when the neighbourhood's minimum and maximum class are its own, so one pair
    # of filters serves every colour and neighbouring survivors always share a colour.
    low = cv2.erode(classed, _ERODE_KERNEL)
    uniform = cv2.compare(low, cv2.dilate(classed, _ERODE_KERNEL), cv2.CMP_EQ)
    survive = cv2.min(uniform, low)  # 1 + the colour class where a pixel survives, else 0
    count, labels = cv2.connectedComponents(survive, connectivity=4, ltype=cv2.CV_32S)
    if count <= 1:
        return []
    at = np.flatnonzero(survive)
    labels = np.asarray(labels, dtype=np.int32)
    lab_at = labels.ravel()[at]
    area = np.bincount(lab_at, minlength=count)
    klass = np.zeros(count, dtype=np.int64)
    klass[lab_at] = np.asarray(survive).ravel()[at].astype(np.int64) - 1
    keep = area >= colours.min_area[klass] * (_MIN_AREA_FRACTION * MIN_SCALE / px_area)
    keep[0] = False
    if not keep.any():
        return []
    relabel = np.zeros(count, dtype=np.int32)
    relabel[keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
    seeds = relabel[labels]
    seed_klass = klass[keep]  # colour class of seeds 1..n
    colour = _colour_scores(np.asarray(hue).ravel()[at], relabel[lab_at], seed_klass, colours).tolist()

    # Nearest seed for every pixel near one, inside the box of all seeds grown by the reach;
    # DIST_LABEL_PIXEL numbers the zero (seed) pixels in scan order.
    grow = math.ceil(reach) + 1
    sx, sy, sw, sh = cv2.boundingRect((seeds > 0).astype(np.uint8))
    ry0, ry1, rx0, rx1 = max(sy - grow, 0), min(sy + sh + grow, h), max(sx - grow, 0), min(sx + sw + grow, w)
    crop = seeds[ry0:ry1, rx0:rx1]
    src = (crop == 0).astype(np.uint8)
    dist, pix_label = cv2.distanceTransformWithLabels(src, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    lookup = np.concatenate([[0], crop[crop > 0]]).astype(np.int32)
    near = lookup[pix_label]
    near[(foreground[ry0:ry1, rx0:rx1] == 0) | (dist > reach)] = 0
    np.copyto(near, crop, where=crop > 0)

    all_types = list(colours.types)
    smallest = colours.smallest
    found: list[_Fit] = []
    for lab, sl in enumerate(ndimage.find_objects(near), start=1):
        if sl is None:
            continue
        mask = near[sl] == lab
        y0, x0 = sl[0].start + ry0 + wy0, sl[1].start + rx0 + wx0
        k = int(seed_klass[lab - 1])
        members = colours.classes[k][1]
        score = colour[lab]
        parts = [mask]
        region = _Region(mask, y0, x0, cal)
        if region.area < _MIN_AREA_FRACTION * smallest:
            continue
        best = _fit(region, members, cal, score)
        if best is not None and best.iou < _SPLIT_IOU and region.area > 1.6 * float(colours.min_area[k]) * 0.85**2:
            parts = _split(mask)
        fits: list[_Fit] = []
        for part in parts if len(parts) > 1 else []:
            sub = _Region(part, y0, x0, cal)
            if sub.area < _MIN_AREA_FRACTION * smallest:
                continue
            f = _fit(sub, members, cal, score)
            if f is not None:
                fits.append(f)
        # A split stands only if its parts fit clearly better than the whole did.
        if fits and (best is None or min(f.iou for f in fits) > best.iou + 0.05):
            found.extend(fits)
        elif best is not None:
            if best.iou < min_confidence:
                alt = _fit(region, all_types, cal, score)
                if alt is not None and alt.iou > best.iou:
                    best = alt
            found.append(best)
    return found
