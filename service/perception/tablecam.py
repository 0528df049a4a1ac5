"""A harder synthetic camera: blocks on ordinary tables, seen through a real-looking camera.

:func:`table_shot` draws a seeded random scene and keeps its ground truth (:class:`Shot`). Each
shot picks, from its seed:

- a **table**: beige, pink, grey, a green cutting mat (with its grid and speckle) or dark wood
  (with grain), with a slightly jittered colour;
- a **soft drop shadow** under every block, offset in one light direction and blurred;
- a **lighting gradient** (up to +-20 % across the image) and a **colour cast** (up to 6 % per channel);
- optionally a **tilted view** (a pinhole camera tilted up to 20 degrees, the workspace filling
  only part of the image), four **ArUco markers** (4x4 dictionary, ids 0-3) just outside the
  workspace corners, and mild **barrel distortion**;
- blur, Gaussian **sensor noise** and a **JPEG** round trip at quality 60-95.

Blocks follow :func:`random_scene` (touching pairs, all rotations, scale +-15 %) and are drawn
as by :func:`render_image`: fill colour jittered per block inside a dark outline.

Shots without a tilted view use :meth:`Calibration.identity` (the whole image is the workspace).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from service.perception.calibration import DEFAULT_WORKSPACE, Calibration
from service.perception.camera import draw_blocks
from service.perception.catalog import Catalog
from service.perception.errors import InvalidObjectError
from service.perception.imageio import encode_image, load_image
from service.perception.markers import DEFAULT_MARKERS, MARKER_DICTIONARY, MARKER_SIZE
from service.perception.objects import SceneObject
from service.perception.raster import coverage
from service.perception.scenes import random_scene

__all__ = [
    "TABLES",
    "Shot",
    "draw_markers",
    "table_shot",
    "tilted_view",
]

TABLES: tuple[str, ...] = ("beige", "pink", "grey", "mat", "wood")
"""Table kinds of the harder camera."""

_TABLE_BGR: dict[str, tuple[float, float, float]] = {
    "beige": (170.0, 204.0, 224.0),
    "pink": (196.0, 190.0, 232.0),
    "grey": (150.0, 152.0, 155.0),
    "mat": (72.0, 112.0, 52.0),
    "wood": (48.0, 78.0, 118.0),
}

@dataclass(frozen=True)
class Shot:
    """One image of the harder camera and its ground truth.

    Attributes
    ----------
    image : numpy.ndarray
        HxWx3 BGR ``uint8`` (after the JPEG round trip).
    objects : list of SceneObject
        The blocks, in workspace units.
    calibration : Calibration
        The true image -> workspace map (without the lens distortion).
    table : str
        One of :data:`TABLES`.
    markers : dict
        Marker id -> workspace centre, empty when the shot has no markers.
    params : dict
        The drawn camera parameters (tilt, distortion, JPEG quality, ...), for reports.
    jpeg : bytes
        The JPEG file ``image`` was decoded from, as the camera would send it.
    """

    image: np.ndarray
    objects: list[SceneObject]
    calibration: Calibration
    table: str
    markers: dict[int, tuple[float, float]] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    jpeg: bytes = b""

    def to_image(self, pts: np.ndarray | list[list[float]]) -> np.ndarray:
        """Where workspace points ``(N, 2)`` appear in the image, lens distortion included."""
        p = self.calibration.to_image(pts)
        k1 = float(self.params.get("distortion", 0.0))
        if not k1:
            return p
        h, w = self.image.shape[:2]
        c = np.array([w / 2.0, h / 2.0])
        r0 = float(np.hypot(*c))
        d = (p - c) / r0
        out: np.ndarray = c + d * (1.0 + k1 * np.sum(d * d, axis=1, keepdims=True)) * r0
        return out


def tilted_view(
    width: int,
    height: int,
    tilt_deg: float,
    azimuth_deg: float = 0.0,
    *,
    spin_deg: float = 0.0,
    fill: float = 0.8,
    distance: float = 400.0,
    workspace: tuple[int, int] = DEFAULT_WORKSPACE,
    span: float | None = None,
) -> Calibration:
    """The image -> workspace map of a pinhole camera looking at the workspace centre.

    The camera sits ``distance`` units from the centre, its optical axis tilted ``tilt_deg``
    from the table's normal toward ``azimuth_deg``, turned ``spin_deg`` about that axis; its
    focal length makes ``span`` units (default: the workspace's larger side) cover ``fill`` of
    the image's smaller side.
    """
    w_ws, h_ws = workspace
    span = float(span if span is not None else max(w_ws, h_ws))
    t, a, s = (math.radians(v) for v in (tilt_deg, azimuth_deg, spin_deg))

    def rz(q: float) -> np.ndarray:
        return np.array([[math.cos(q), -math.sin(q), 0.0], [math.sin(q), math.cos(q), 0.0], [0.0, 0.0, 1.0]])

    rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(t), -math.sin(t)], [0.0, math.sin(t), math.cos(t)]])
    r = rz(s) @ rz(a) @ rx @ rz(-a)
    f = fill * min(width, height) * distance / span
    k = np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])
    # Workspace (x, y) -> plane point (x - cx, y - cy, 0); camera coordinates R X + D e_z.
    to_plane = np.array([[1.0, 0.0, -w_ws / 2.0], [0.0, 1.0, -h_ws / 2.0], [0.0, 0.0, 1.0]])
    ext = np.stack([r[:, 0], r[:, 1], np.array([0.0, 0.0, distance])], axis=1)
    h = k @ ext @ to_plane  # workspace -> image
    return Calibration(np.linalg.inv(h), workspace)


def _marker_image(dictionary: str, marker_id: int, cells: int) -> np.ndarray:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    return np.asarray(cv2.aruco.generateImageMarker(d, marker_id, cells), dtype=np.uint8)


def draw_markers(
    img: np.ndarray,
    cal: Calibration,
    markers: dict[int, tuple[float, float]],
    size: float = MARKER_SIZE,
    dictionary: str = MARKER_DICTIONARY,
) -> None:
    """Draw ArUco markers (black square of side ``size`` units on a white quiet zone) in place."""
    h, w = img.shape[:2]
    px = 120  # marker raster: 6 cells (4 data + border) of 20 px each
    for mid, (mx, my) in markers.items():
        marker = _marker_image(dictionary, mid, px).astype(np.float32)
        quiet = size / 6.0 * 1.5
        half = size / 2.0 + quiet
        # Paper: white square with the marker in its middle.
        paper = np.full((px + 2 * int(px * quiet / size), px + 2 * int(px * quiet / size)), 250.0, np.float32)
        o = (paper.shape[0] - px) // 2
        paper[o : o + px, o : o + px] = np.where(marker > 127, 250.0, 25.0)
        n = paper.shape[0]
        src = np.array([[0, 0], [n, 0], [n, n], [0, n]], dtype=np.float64)
        ws = np.array([[mx - half, my - half], [mx + half, my - half], [mx + half, my + half], [mx - half, my + half]])
        dst = cal.to_image(ws)
        m = cv2.getPerspectiveTransform(src.astype(np.float32), dst.astype(np.float32))
        # Zero outside the paper, so the warped paper is already weighted by its coverage at the edge.
        warped = cv2.warpPerspective(paper, m, (w, h), flags=cv2.INTER_LINEAR, borderValue=0.0)
        cover = cv2.warpPerspective(np.ones_like(paper), m, (w, h), flags=cv2.INTER_LINEAR, borderValue=0.0)
        img *= 1.0 - cover[:, :, None]
        img += warped[:, :, None]


def _table(rng: np.random.Generator, kind: str, h: int, w: int) -> np.ndarray:
    base = np.array(_TABLE_BGR[kind], dtype=np.float32) + rng.normal(0.0, 6.0, 3).astype(np.float32)
    img = np.empty((h, w, 3), dtype=np.float32)
    img[:] = base
    coarse = rng.normal(0.0, 1.0, size=(max(h // 40, 2), max(w // 40, 2))).astype(np.float32)
    mottle = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    if kind == "wood":
        a = rng.uniform(0.0, math.pi)
        along = xx * math.cos(a) + yy * math.sin(a)
        across = -xx * math.sin(a) + yy * math.cos(a)
        warp = cv2.resize(
            rng.normal(0.0, 1.0, size=(max(h // 60, 2), max(w // 60, 2))).astype(np.float32),
            (w, h),
            interpolation=cv2.INTER_CUBIC,
        )
        period = rng.uniform(7.0, 16.0)
        grain = np.sin(2.0 * math.pi * across / period + 2.5 * warp + 0.004 * along)
        fine = cv2.GaussianBlur(rng.standard_normal((h, w), dtype=np.float32), (0, 0), 1.2)
        gain = 1.0 + 0.12 * grain + 0.05 * mottle + 0.08 * fine
        # Grain darkens toward a warmer, more saturated brown.
        img *= gain[:, :, None]
        img[:, :, 0] *= 1.0 - 0.06 * np.clip(grain, 0, 1)
    elif kind == "mat":
        pitch = rng.uniform(18.0, 30.0)
        ox, oy = rng.uniform(0.0, pitch, 2)
        line = (np.abs(((xx + ox) % pitch) - pitch / 2) > pitch / 2 - 0.8) | (
            np.abs(((yy + oy) % pitch) - pitch / 2) > pitch / 2 - 0.8
        )
        img += line[:, :, None].astype(np.float32) * np.array([18.0, 26.0, 16.0], np.float32)
        speckle = 5.0 * rng.standard_normal((h, w), dtype=np.float32)
        img += (speckle + 3.0 * mottle)[:, :, None]
    else:
        img += (4.0 * mottle)[:, :, None]
        img += 1.5 * rng.standard_normal((h, w, 1), dtype=np.float32)
    return img


def _distort(img: np.ndarray, k1: float) -> np.ndarray:
    """Radial (barrel for ``k1 < 0``) distortion about the image centre, radius 1 at a corner."""
    h, w = img.shape[:2]
    cx, cy = w / 2.0, h / 2.0
    r0 = math.hypot(cx, cy)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    dx, dy = (xx + 0.5 - cx) / r0, (yy + 0.5 - cy) / r0
    # An image point at undistorted radius r appears at r (1 + k1 r^2); invert to first order.
    f = 1.0 / (1.0 + k1 * (dx * dx + dy * dy))
    mx = (cx + dx * f * r0 - 0.5).astype(np.float32)
    my = (cy + dy * f * r0 - 0.5).astype(np.float32)
    return np.asarray(cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), dtype=np.float32)


def table_shot(
    seed: int,
    *,
    count: int | None = None,
    width: int = 640,
    height: int = 480,
    table: str | None = None,
    tilted: bool | None = None,
    markers: bool | None = None,
    distortion: float | None = None,
    objects: list[SceneObject] | None = None,
    catalog: Catalog | None = None,
    empty: bool = False,
) -> Shot:
    """Draw one seeded shot of the harder camera (see the module docstring).

    Parameters
    ----------
    seed : int
        Same seed, same shot (scene, table, light, camera, noise).
    count : int, optional
        Number of blocks; 1-7 by default.
    width, height : int
        Image size.
    table : str, optional
        One of :data:`TABLES`; drawn from the seed by default.
    tilted : bool, optional
        Tilted camera (workspace filling part of the image); drawn (40 %) by default.
    markers : bool, optional
        Draw the four calibration markers; by default when the view is tilted.
    distortion : float, optional
        Radial coefficient ``k1`` (negative is barrel); by default up to -0.01 on tilted views.
    objects : list of SceneObject, optional
        A given scene instead of a random one.
    empty : bool
        Draw the table without its blocks (the same light and camera): the cell's empty-table image.
    """
    if table is not None and table not in TABLES:
        raise InvalidObjectError(f"table must be one of {', '.join(TABLES)}, got {table!r}")
    cat = catalog or Catalog.default()
    # Separate streams, so the empty table of a seed has the same table, light and camera as its scene.
    streams = np.random.SeedSequence([seed, 14]).spawn(4)
    rng, r_blocks, r_light, r_noise = (np.random.default_rng(s) for s in streams)
    if empty:
        r_noise = np.random.default_rng([seed, 14, 1])
    kind = table or TABLES[int(rng.integers(len(TABLES)))]
    n = int(rng.integers(1, 8)) if count is None else int(count)
    scene = list(objects) if objects is not None else random_scene(rng, n, catalog=cat, touching=0.35)
    tilt = bool(rng.random() < 0.4) if tilted is None else bool(tilted)
    if tilt:
        angles = (float(rng.uniform(5.0, 20.0)), float(rng.uniform(0.0, 360.0)))
        spin, share = float(rng.uniform(-15.0, 15.0)), float(rng.uniform(0.85, 0.95))
        distance = float(rng.uniform(350.0, 600.0))
        # The markers' papers (and so the workspace) must lie inside the image: step back until they do.
        reach = max(abs(v) for xy in DEFAULT_MARKERS.values() for v in (xy[0] - 100.0, xy[1] - 100.0)) + MARKER_SIZE
        ring = np.array([[100.0 + reach * sx, 100.0 + reach * sy] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        while True:
            cal = tilted_view(width, height, *angles, spin_deg=spin, fill=share, distance=distance, span=280.0)
            p = cal.to_image(ring)
            if share < 0.3 or (p.min() >= 4 and p[:, 0].max() <= width - 4 and p[:, 1].max() <= height - 4):
                break
            share *= 0.95
    else:
        cal = Calibration.identity(width, height)
    with_markers = tilt if markers is None else bool(markers)
    k1 = (float(rng.uniform(-0.01, 0.0)) if tilt else 0.0) if distortion is None else float(distortion)

    img = _table(r_light, kind, height, width)
    if with_markers:
        draw_markers(img, cal, DEFAULT_MARKERS)
    # Soft drop shadows, one light direction for the whole scene.
    light = r_blocks.uniform(0.0, 2.0 * math.pi)
    reach = float(r_blocks.uniform(1.5, 4.0))  # workspace units
    sdx, sdy = reach * math.cos(light), reach * math.sin(light)
    strength = float(r_blocks.uniform(0.2, 0.45))
    softness = float(r_blocks.uniform(2.0, 5.0))
    if scene and not empty:
        polys = [cal.to_image(cat[o.type].footprint(o.x + sdx, o.y + sdy, o.rotation, o.scale * 1.04)) for o in scene]
        shade = cv2.GaussianBlur(coverage(polys, (height, width), factor=2), (0, 0), softness)
        img *= (1.0 - strength * shade)[:, :, None]
        line = float(r_blocks.uniform(1.0, 2.0))
        draw_blocks(img, scene, cat, cal, r_blocks, line, 8.0)
    # Lighting gradient and colour cast.
    a = r_light.uniform(0.0, 2.0 * math.pi)
    u = (np.arange(width, dtype=np.float32) / max(width - 1, 1)) - 0.5
    v = (np.arange(height, dtype=np.float32) / max(height - 1, 1)) - 0.5
    ramp = math.cos(a) * u[None, :] + math.sin(a) * v[:, None]
    lighting = float(r_light.uniform(0.0, 0.4))
    img *= (1.0 + lighting * ramp / (float(ramp.max() - ramp.min()) or 1.0))[:, :, None]
    cast = (1.0 + r_light.uniform(-0.06, 0.06, 3)).astype(np.float32)
    img *= cast
    if k1:
        img = _distort(img, k1)
    blur = float(r_light.uniform(0.4, 0.9))
    img = np.asarray(cv2.GaussianBlur(img, (0, 0), blur), dtype=np.float32)
    noise = float(r_light.uniform(1.0, 4.0))
    img += np.float32(noise) * r_noise.standard_normal(img.shape, dtype=np.float32)
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    quality = int(r_light.integers(60, 96))
    jpeg = encode_image(out, "jpeg", quality)
    out = load_image(jpeg)
    params = {
        "tilted": tilt,
        "distortion": k1,
        "lighting": lighting,
        "cast": [float(c) for c in cast],
        "shadow": strength,
        "blur": blur,
        "noise": noise,
        "jpeg_quality": quality,
    }
    return Shot(
        out,
        [] if empty else scene,
        cal,
        kind,
        dict(DEFAULT_MARKERS) if with_markers else {},
        params,
        jpeg,
    )
