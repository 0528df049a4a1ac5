"""The earlier grid renderer, kept as the reference the current one is timed and checked against.

It fills every footprint, built vertex array by vertex array with each polygon's fixed-point vertices
computed on its own, on one canvas ``factor`` times finer than the grid and averages the whole canvas
down by area. :func:`service.perception.render` gives every cell bit for bit the same value
(``tests/perception/test_perception_render_exact.py``); ``artgrid bench perception`` times both.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import cv2
import numpy as np

from service.perception.catalog import Catalog, ObjectType
from service.perception.objects import to_scene_objects

__all__ = ["reference_patch", "render_reference"]

_SHIFT = 8


def _reference_inset(poly: np.ndarray, d: float) -> np.ndarray:
    p = np.asarray(poly, dtype=np.float64)
    n = len(p)
    if n < 3 or d == 0:
        return p
    nxt = np.concatenate([p[1:], p[:1]])
    e = nxt - p
    length = np.hypot(e[:, 0], e[:, 1])
    keep = length > 1e-12
    if not np.all(keep):
        return _reference_inset(p[keep], d)
    x, y = p[:, 0], p[:, 1]
    signed_area = 0.5 * float(np.sum(x * nxt[:, 1] - nxt[:, 0] * y))
    sign = 1.0 if signed_area > 0 else -1.0
    normal = sign * np.stack([-e[:, 1], e[:, 0]], axis=1) / length[:, None]
    n_prev = np.concatenate([normal[-1:], normal[:-1]])
    denom = 1.0 + np.sum(normal * n_prev, axis=1)
    denom = np.where(denom < 1e-6, 1e-6, denom)
    out: np.ndarray = p + d * (normal + n_prev) / denom[:, None]
    return out


def _reference_footprint(t: ObjectType, x: float, y: float, rotation: float, scale: float) -> np.ndarray:
    w, h = t.size
    if t.shape in ("square", "rectangle"):
        local = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]], dtype=np.float64)
    elif t.shape == "disc":
        a = np.linspace(0.0, 2.0 * math.pi, 96, endpoint=False)
        r = (w / 2.0) * math.sqrt((2.0 * math.pi / 96) / math.sin(2.0 * math.pi / 96))
        local = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    else:
        local = np.array([[0.0, -2.0 * h / 3.0], [w / 2.0, h / 3.0], [-w / 2.0, h / 3.0]], dtype=np.float64)
    p = local * scale
    rad = math.radians(rotation)
    c, s = math.cos(rad), math.sin(rad)
    rx = p[:, 0] * c + p[:, 1] * s
    ry = -p[:, 0] * s + p[:, 1] * c
    return np.stack([rx + x, ry + y], axis=1)


def reference_patch(
    polygons: list[np.ndarray], shape: tuple[int, int], factor: int = 8
) -> tuple[np.ndarray, tuple[int, int]]:
    h, w = shape
    empty = np.zeros((0, 0), dtype=np.float32)
    if not polygons:
        return empty, (0, 0)
    allp = np.concatenate([np.asarray(p, dtype=np.float64) for p in polygons])
    x0 = max(int(np.floor(allp[:, 0].min())) - 1, 0)
    y0 = max(int(np.floor(allp[:, 1].min())) - 1, 0)
    x1 = min(int(np.ceil(allp[:, 0].max())) + 1, w)
    y1 = min(int(np.ceil(allp[:, 1].max())) + 1, h)
    if x1 <= x0 or y1 <= y0:
        return empty, (0, 0)
    fine = np.zeros(((y1 - y0) * factor, (x1 - x0) * factor), dtype=np.uint8)
    for poly in polygons:
        p = (np.asarray(poly, dtype=np.float64) - np.array([x0, y0], dtype=np.float64)) * factor - 0.5
        p = _reference_inset(p, 0.5)
        pts = np.round(p * (1 << _SHIFT)).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillPoly(fine, [pts], 255, shift=_SHIFT)
    small = cv2.resize(fine, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    return small.astype(np.float32) * np.float32(1.0 / 255.0), (y0, x0)


def render_reference(objects: Iterable[object], shape: tuple[int, int] = (200, 200)) -> np.ndarray:
    """The grid of ``objects`` as the earlier renderer drew it (the default catalog)."""
    cat = Catalog.default()
    polys = [_reference_footprint(cat[o.type], o.x, o.y, o.rotation, o.scale) for o in to_scene_objects(objects, cat)]
    out = np.zeros(shape, dtype=np.float32)
    patch, (y0, x0) = reference_patch(polys, shape)
    out[y0 : y0 + patch.shape[0], x0 : x0 + patch.shape[1]] = patch
    return out
