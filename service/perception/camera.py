"""A synthetic camera: the same scene as :func:`render`, drawn as a colour photograph.

Used by tests, demos and benchmarks to exercise detection with known ground truth. Each block is
filled with its type colour (jittered per block) inside a dark outline that lies within the
footprint, so the outer edge of the outline is the footprint's edge and two touching blocks are
separated by two outlines. The table is a light, slightly mottled grey; an optional linear
lighting gradient, Gaussian blur, Gaussian sensor noise and JPEG compression follow, in that
order. Edges are anti-aliased (8 x 8 supersampling).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import cv2
import numpy as np

from service.perception.calibration import DEFAULT_WORKSPACE, Calibration
from service.perception.catalog import Catalog
from service.perception.errors import InvalidObjectError
from service.perception.imageio import DEFAULT_LIMITS, encode_image, load_image
from service.perception.objects import SceneObject, to_scene_objects
from service.perception.raster import coverage, coverage_patch, inset

__all__ = ["TABLE_BGR", "draw_blocks", "render_image"]

TABLE_BGR: tuple[int, int, int] = (182, 190, 194)
"""Base colour of the synthetic table top (BGR)."""


def _check_param(name: str, value: float, low: float, high: float) -> float:
    v = float(value)
    if not math.isfinite(v) or not low <= v <= high:
        raise InvalidObjectError(f"{name} must be in [{low}, {high}], got {value!r}")
    return v


def draw_blocks(
    img: np.ndarray,
    scene: list[SceneObject],
    catalog: Catalog,
    cal: Calibration,
    rng: np.random.Generator,
    line: float,
    colour_jitter: float,
) -> None:
    """Draw each block in place: its type colour (jittered per block) inside a dark outline ``line`` px wide."""
    height, width = img.shape[:2]
    for o in scene:
        t = catalog[o.type]
        poly = cal.to_image(t.footprint(o.x, o.y, o.rotation, o.scale))
        jitter = rng.normal(0.0, colour_jitter, 3)
        fill = np.clip(np.array(t.colour_bgr, dtype=np.float32) + jitter, 0, 255).astype(np.float32)
        dark = np.float32(rng.uniform(20.0, 45.0))
        outer, (y0, x0) = coverage_patch([poly], (height, width))
        if outer.size == 0:
            continue
        inner = coverage([inset(poly, line)], (height, width))[y0 : y0 + outer.shape[0], x0 : x0 + outer.shape[1]]
        view = img[y0 : y0 + outer.shape[0], x0 : x0 + outer.shape[1]]
        view += (dark - view) * outer[:, :, None]
        view += (fill - view) * inner[:, :, None]


def render_image(
    objects: Iterable[object],
    width: int = 640,
    height: int = 480,
    *,
    seed: int = 0,
    noise: float = 2.0,
    blur: float = 0.5,
    jpeg_quality: int | None = None,
    lighting: float = 0.15,
    catalog: Catalog | None = None,
    workspace: tuple[int, int] = DEFAULT_WORKSPACE,
    calibration: Calibration | None = None,
    outline: float | None = None,
    colour_jitter: float = 10.0,
) -> np.ndarray:
    """Draw a scene as an HxWx3 ``uint8`` **BGR** image.

    Parameters
    ----------
    objects : iterable
        Objects as accepted by :func:`render`.
    width, height : int
        Image size in pixels.
    seed : int
        Seeds every random choice (jitter, texture, gradient direction, noise).
    noise : float
        Standard deviation of per-pixel Gaussian sensor noise, in 0-255 grey levels.
    blur : float
        Gaussian blur sigma in pixels (0 for none).
    jpeg_quality : int, optional
        When given (1-100), the image goes through a JPEG encode/decode round trip.
    lighting : float
        Strength of a linear brightness gradient: brightness varies by ``lighting`` from one
        side of the image to the other (0 for even light).
    catalog : Catalog, optional
        Defaults to :meth:`Catalog.default`.
    workspace : tuple of int
        Workspace ``(width, height)`` in units; the default calibration maps it onto the image.
    calibration : Calibration, optional
        Image-to-workspace map to draw through; overrides ``workspace``.
    outline : float, optional
        Outline width in pixels; by default drawn from ``[1, 2]`` per image.
    colour_jitter : float
        Standard deviation of the per-block fill colour jitter, grey levels per channel.
    """
    if isinstance(width, bool) or isinstance(height, bool) or not isinstance(width, int) or not isinstance(height, int):
        raise InvalidObjectError(f"image size must be integers, got {width!r} x {height!r}")
    if not (0 < width <= DEFAULT_LIMITS.max_width and 0 < height <= DEFAULT_LIMITS.max_height):
        raise InvalidObjectError(
            f"image size must be 1..{DEFAULT_LIMITS.max_width} x 1..{DEFAULT_LIMITS.max_height}, got {width} x {height}"
        )
    noise = _check_param("noise", noise, 0.0, 100.0)
    blur = _check_param("blur", blur, 0.0, 20.0)
    lighting = _check_param("lighting", lighting, 0.0, 1.0)
    colour_jitter = _check_param("colour_jitter", colour_jitter, 0.0, 100.0)
    if jpeg_quality is not None:
        jpeg_quality = int(_check_param("jpeg_quality", jpeg_quality, 1, 100))
    cat = catalog or Catalog.default()
    cal = calibration or Calibration.identity(width, height, workspace)
    scene = to_scene_objects(objects, cat)
    rng = np.random.default_rng(seed)
    line = _check_param("outline", outline, 0.0, 20.0) if outline is not None else float(rng.uniform(1.0, 2.0))

    img = np.empty((height, width, 3), dtype=np.float32)
    img[:] = np.array(TABLE_BGR, dtype=np.float32)
    # Low-frequency mottling of the table, as on a real worktop.
    coarse = rng.normal(0.0, 4.0, size=(max(height // 40, 2), max(width // 40, 2), 1)).astype(np.float32)
    img += cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)[:, :, None]

    draw_blocks(img, scene, cat, cal, rng, line, colour_jitter)

    if lighting > 0:
        a = rng.uniform(0.0, 2.0 * math.pi)
        u = (np.arange(width, dtype=np.float32) / max(width - 1, 1)) - 0.5
        v = (np.arange(height, dtype=np.float32) / max(height - 1, 1)) - 0.5
        ramp = math.cos(a) * u[None, :] + math.sin(a) * v[:, None]
        span = float(ramp.max() - ramp.min()) or 1.0
        gain = 1.0 + lighting * ramp / span
        img *= gain[:, :, None]
    if blur > 0:
        img = np.asarray(cv2.GaussianBlur(img, (0, 0), blur), dtype=np.float32)
    if noise > 0:
        img += rng.normal(0.0, noise, img.shape).astype(np.float32)
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if jpeg_quality is not None:
        out = load_image(encode_image(out, "jpeg", jpeg_quality))
    return out
