"""The detector as it stood before the reduced-resolution pipeline, kept for the perception bench.

``artgrid bench perception`` times it beside :func:`service.perception.detect` on the same
images in the same run, so the speed-up is a ratio measured side by side rather than a figure
remembered from another day. It is the same algorithm (per-image table model, pixel classes at
full resolution, seeds, nearest-seed regions, per-region fits) without the empty-table image;
nothing but the bench calls it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy import ndimage

from service.perception.calibration import Calibration
from service.perception.catalog import Catalog, ObjectType
from service.perception.imageio import DEFAULT_LIMITS, ImageLimits, load_image
from service.perception.objects import MAX_SCALE, MIN_SCALE, DetectedObject
from service.perception.raster import coverage_patch

__all__ = ["detect_reference"]

SEED_REACH_PX = 6.0
_STEP = 8
_OFFSET = 8.0
OFFSET = _OFFSET

_DARK_RATIO = 0.45
_MIN_TINT = 0.2  # deviation of the pixel/table ratio from grey that marks a block, not the table
_HUE_TOLERANCE = 15  # OpenCV hue units (0-180), i.e. 30 degrees
_MIN_SATURATION = 70
_MIN_AREA_FRACTION = 0.3  # of the smallest candidate type's area at scale 1
_SPLIT_IOU = 0.8
_SIZE_OK = (0.8, 1.25)  # scales that are fully plausible; confidence falls to 0 at 0.5 and 1.8
_HUE_EXACT = 3  # hue units (0-180) of drift (jitter, a colour cast) that cost no confidence
_RIDGE_RATIO = 0.12  # depth of a line dip, relative to the brightness around it, that marks an outline


def _design(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1)


def _grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates (-0.5..0.5) of the cell centres of an h x w raster."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    return (u + 0.5) / w - 0.5, (v + 0.5) / h - 0.5


def _robust_fit(samples: np.ndarray) -> np.ndarray:
    """Coefficients (6 x 3) of a quadratic surface per channel fitted robustly to ``samples`` (h x w x 3)."""
    h, w = samples.shape[:2]
    a = _design(*_grid(h, w)).reshape(-1, 6)
    y = samples.reshape(-1, 3).astype(np.float64)
    keep = np.ones(len(y), dtype=bool)
    coef = np.zeros((6, 3))
    for _ in range(4):
        ak = a[keep]
        # Normal equations: a 6 x 6 solve (far cheaper than a general least-squares call here).
        coef = np.linalg.solve(ak.T @ ak + 1e-9 * np.eye(6), ak.T @ y[keep])
        fit = a @ coef
        # Residual relative to the fitted colour, worst channel.
        rel = np.abs(y - fit) / (np.abs(fit) + OFFSET)
        r = np.maximum(np.maximum(rel[:, 0], rel[:, 1]), rel[:, 2])  # column-wise: far faster than axis=1
        med = float(np.median(r[keep]))
        new = r <= max(3.0 * 1.4826 * med, 0.04)
        if new.sum() < 12 or np.array_equal(new, keep):
            break
        keep = new
    return coef


def tint_of(pixels: np.ndarray, table: np.ndarray) -> np.ndarray:
    """:attr:`TableView.tint` for ``(N, 3)`` pixels and their ``(N, 3)`` table colours."""
    ratio = (pixels.astype(np.float32) + OFFSET) / (np.maximum(table, 0.0) + OFFSET)
    b, g, r = ratio[:, 0], ratio[:, 1], ratio[:, 2]
    hi = np.maximum(np.maximum(b, g), r)
    out: np.ndarray = (hi - np.minimum(np.minimum(b, g), r)) / np.maximum(hi, 1e-3)
    return out


def _table_image(img: np.ndarray) -> np.ndarray:
    """The per-image table model (no empty-table image): a robust quadratic per channel."""
    h, w = img.shape[:2]
    sh, sw = max(h // _STEP, 2), max(w // _STEP, 2)
    small = cv2.resize(img, (sw, sh), interpolation=cv2.INTER_AREA).astype(np.float32)
    coef = _robust_fit(small)
    low = (_design(*_grid(sh, sw)) @ coef).astype(np.float32)
    return np.asarray(cv2.resize(low, (w, h), interpolation=cv2.INTER_LINEAR), dtype=np.float32)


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


def _colour_classes(catalog: Catalog) -> list[tuple[int, list[ObjectType]]]:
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
    """Look-up tables over OpenCV hue (0-179, padded to 256): nearest colour class, and whether within tolerance."""
    hues = np.arange(256, dtype=np.int16)
    dist = np.stack([np.minimum(np.abs(hues - hc), 180 - np.abs(hues - hc)) for hc, _ in classes], axis=0)
    nearest = np.argmin(dist, axis=0).astype(np.uint8)
    close = (np.min(dist, axis=0) <= _HUE_TOLERANCE).astype(np.uint8)
    close[180:] = 0
    return nearest, close


def _colour_scores(
    hue: np.ndarray,
    seeds: np.ndarray,
    n: int,
    seed_class: dict[int, int],
    classes: list[tuple[int, list[ObjectType]]],
) -> dict[int, float]:
    """How well each seed's mean hue matches its colour class: 1 on it, 0 halfway to the next class."""
    # Only the seed pixels: a circular mean of their hue per seed.
    at = np.flatnonzero(seeds)
    labels = seeds.ravel()[at]
    angle = hue.ravel()[at].astype(np.float64) * (math.pi / 90.0)
    c = np.bincount(labels, weights=np.cos(angle), minlength=n + 1)[1:]
    s = np.bincount(labels, weights=np.sin(angle), minlength=n + 1)[1:]
    index = np.arange(1, n + 1)
    out: dict[int, float] = {}
    for lab, ci, si in zip(index, c, s, strict=True):
        k = seed_class[int(lab)]
        mean = (math.degrees(math.atan2(float(si), float(ci))) / 2.0) % 180.0
        hk = classes[k][0]
        d = abs(mean - hk)
        d = min(d, 180.0 - d)
        others = [min(abs(h - hk), 180 - abs(h - hk)) for j, (h, _) in enumerate(classes) if j != k]
        half = (min(others) if others else 90.0) / 2.0
        out[int(lab)] = float(min(max(1.0 - max(d - _HUE_EXACT, 0.0) / max(half - _HUE_EXACT, 1.0), 0.0), 1.0))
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
        vv, uu = np.nonzero(mask)
        img_pts = np.stack([uu + x0 + 0.5, vv + y0 + 0.5], axis=1).astype(np.float64)
        ws = cal.to_workspace(img_pts)
        wgt = cal.pixel_area(img_pts)
        self.area = float(wgt.sum())
        self.cx = float((ws[:, 0] * wgt).sum() / self.area)
        self.cy = float((ws[:, 1] * wgt).sum() / self.area)
        dx, dy = ws[:, 0] - self.cx, ws[:, 1] - self.cy
        self.moments = (
            float((dx * dx * wgt).sum() / self.area),
            float((dy * dy * wgt).sum() / self.area),
            float((dx * dy * wgt).sum() / self.area),
        )
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        c = max(contours, key=len).reshape(-1, 2).astype(np.float64)
        self.boundary = cal.to_workspace(c + np.array([x0 + 0.5, y0 + 0.5]))

    def iou(self, t: ObjectType, x: float, y: float, rot: float, scale: float, cal: Calibration) -> float:
        """Soft overlap of a fitted footprint with the region, computed in the region's box."""
        h, w = self.mask.shape
        poly = cal.to_image(t.footprint(x, y, rot, scale)) - np.array([self.x0, self.y0])
        patch, (py, px) = coverage_patch([poly], (h, w), factor=4)
        cov = np.zeros((h, w), dtype=np.float32)
        if patch.size:
            cov[py : py + patch.shape[0], px : px + patch.shape[1]] = patch
        m = self.mask.astype(np.float32)
        inter = float(np.minimum(cov, m).sum())
        # Footprint area that falls outside the box counts against the fit.
        outside = max(t.area * scale * scale / max(self.area / max(m.sum(), 1.0), 1e-12) - float(cov.sum()), 0.0)
        union = float(np.maximum(cov, m).sum()) + outside
        return inter / union if union > 0 else 0.0


def _fit(region: _Region, types: list[ObjectType], cal: Calibration) -> _Fit | None:
    best: _Fit | None = None
    for t in types:
        scale = math.sqrt(region.area / t.area)
        if not MIN_SCALE <= scale <= MAX_SCALE:
            continue
        rot = _orientation(t, region.boundary, region.cx, region.cy, region.moments)
        iou = region.iou(t, region.cx, region.cy, rot, scale, cal)
        if best is None or iou > best.iou:
            best = _Fit(t, region.cx, region.cy, rot, scale, iou)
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


def detect_reference(
    image: bytes | bytearray | memoryview | np.ndarray,
    calibration: Calibration | None = None,
    catalog: Catalog | None = None,
    *,
    limits: ImageLimits = DEFAULT_LIMITS,
    min_confidence: float = 0.5,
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
    h, w = img.shape[:2]
    cal = calibration or Calibration.identity(w, h)
    cat = catalog or Catalog.default()

    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    hue, sat, val = cv2.split(hsv)
    classes = _colour_classes(cat)
    nearest_lut, close_lut = _hue_tables(classes)
    nearest = cv2.LUT(hue, nearest_lut)
    table = _table_image(img)
    # Dark: every channel below _DARK_RATIO of the table's (on the ratio's offset scale).
    thr = cv2.convertScaleAbs(table, alpha=_DARK_RATIO, beta=-_OFFSET * (1.0 - _DARK_RATIO))
    d_b, d_g, d_r = cv2.split(cv2.compare(img, thr, cv2.CMP_LT))
    dark = cv2.bitwise_and(cv2.bitwise_and(d_b, d_g), d_r)  # 0 / 255
    # Coloured: saturated, of a catalog hue, not dark, and tinted against the table (computed
    # only where the cheaper tests pass). Masks are 0 / 255 bytes, combined by OpenCV.
    _, cand = cv2.threshold(sat, _MIN_SATURATION - 1, 255, cv2.THRESH_BINARY)
    cand = cv2.bitwise_and(cv2.bitwise_and(cand, cv2.LUT(hue, close_lut)), cv2.bitwise_not(dark))
    idx = np.flatnonzero(cand)
    tinted = tint_of(img.reshape(-1, 3)[idx], table.reshape(-1, 3)[idx]) > _MIN_TINT
    saturated = np.zeros(h * w, dtype=np.uint8)
    saturated[idx[tinted]] = 255
    saturated = saturated.reshape(h, w)
    foreground = cv2.bitwise_or(dark, saturated)
    # Thin dark lines (the outlines) dip below their surroundings even where blur has lifted
    # them above the dark threshold; keeping them out of the seeds keeps touching blocks apart.
    ridge = cv2.morphologyEx(val, cv2.MORPH_BLACKHAT, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7)))
    # The dip is measured against the closed brightness (pixel + dip), i.e. the block's own, so a
    # dark table does not make every small dip on a bright block look like an outline.
    shallow = cv2.compare(ridge, cv2.convertScaleAbs(val, alpha=_RIDGE_RATIO / (1.0 - _RIDGE_RATIO)), cv2.CMP_LT)
    seedable = cv2.bitwise_and(saturated, shallow)
    # One byte per pixel: 1 + the colour class of a seedable pixel, 0 elsewhere.
    classed = cv2.bitwise_and(cv2.add(nearest, 1), seedable)

    px_area = float(cal.pixel_area(np.array([[w / 2.0, h / 2.0]]))[0])
    seeds = np.zeros((h, w), dtype=np.int32)
    seed_types: dict[int, list[ObjectType]] = {}
    seed_class: dict[int, int] = {}
    kernel = np.ones((3, 3), np.uint8)
    next_label = 1
    for k, (_, members) in enumerate(classes):
        mask = (classed == k + 1).view(np.uint8)
        bx, by, bw, bh = cv2.boundingRect(mask)
        if bw < 3 or bh < 3:
            continue
        # Only the box of this colour's pixels is labelled (one pixel of margin for the erosion).
        y0, y1, x0, x1 = max(by - 1, 0), min(by + bh + 1, h), max(bx - 1, 0), min(bx + bw + 1, w)
        box = cv2.erode(mask[y0:y1, x0:x1], kernel)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(box, connectivity=4)
        min_px = _MIN_AREA_FRACTION * min(t.area for t in members) * MIN_SCALE / px_area
        relabel = np.zeros(count, dtype=np.int32)
        for lab in range(1, count):
            if stats[lab, cv2.CC_STAT_AREA] < min_px:
                continue
            relabel[lab] = next_label
            seed_types[next_label] = members
            seed_class[next_label] = k
            next_label += 1
        if relabel.any():
            mapped = relabel[np.asarray(labels, dtype=np.int32)]
            np.copyto(seeds[y0:y1, x0:x1], mapped, where=mapped > 0)
    if next_label == 1:
        return []

    colour = _colour_scores(hue, seeds, next_label - 1, seed_class, classes)

    # Nearest seed for every pixel near one, inside the box of all seeds grown by the reach;
    # DIST_LABEL_PIXEL numbers the zero (seed) pixels in scan order.
    reach = math.ceil(SEED_REACH_PX) + 1
    sx, sy, sw, sh = cv2.boundingRect((seeds > 0).astype(np.uint8))
    ry0, ry1, rx0, rx1 = max(sy - reach, 0), min(sy + sh + reach, h), max(sx - reach, 0), min(sx + sw + reach, w)
    crop = seeds[ry0:ry1, rx0:rx1]
    src = (crop == 0).astype(np.uint8)
    dist, pix_label = cv2.distanceTransformWithLabels(src, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    lookup = np.concatenate([[0], crop[crop > 0]]).astype(np.int32)
    near = lookup[pix_label]
    near[(foreground[ry0:ry1, rx0:rx1] == 0) | (dist > SEED_REACH_PX)] = 0
    np.copyto(near, crop, where=crop > 0)
    region_labels = np.zeros((h, w), dtype=np.int32)
    region_labels[ry0:ry1, rx0:rx1] = near

    all_types = list(cat)
    smallest = min(t.area for t in all_types)
    found: list[_Fit] = []
    for lab, sl in enumerate(ndimage.find_objects(region_labels), start=1):
        if sl is None:
            continue
        mask = region_labels[sl] == lab
        y0, x0 = sl[0].start, sl[1].start
        members = seed_types[lab]
        parts = [mask]
        region = _Region(mask, y0, x0, cal)
        if region.area < _MIN_AREA_FRACTION * smallest:
            continue
        best = _fit(region, members, cal)
        if best is not None and best.iou < _SPLIT_IOU and region.area > 1.6 * min(t.area for t in members) * 0.85**2:
            parts = _split(mask)
        fits: list[_Fit] = []
        if best is not None:
            best = replace(best, colour=colour[lab])
        for part in parts if len(parts) > 1 else []:
            sub = _Region(part, y0, x0, cal)
            if sub.area < _MIN_AREA_FRACTION * smallest:
                continue
            f = _fit(sub, members, cal)
            if f is not None:
                fits.append(replace(f, colour=colour[lab]))
        # A split stands only if its parts fit clearly better than the whole did.
        if fits and (best is None or min(f.iou for f in fits) > best.iou + 0.05):
            found.extend(fits)
        elif best is not None:
            if best.iou < min_confidence:
                alt = _fit(region, all_types, cal)
                if alt is not None and alt.iou > best.iou:
                    best = replace(alt, colour=colour[lab])
            found.append(best)
    out = [
        DetectedObject(f.type.id, f.x, f.y, f.rotation, f.scale, round(float(f.confidence), 4))
        for f in found
        if f.iou >= min_confidence
    ]
    out.sort(key=lambda o: (round(o.y, 6), round(o.x, 6), o.type))
    return out
