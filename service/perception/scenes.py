"""Seeded random layouts of non-overlapping blocks, some placed touching, for tests and demos.

Overlap is decided exactly for the convex footprints by the separating axis test; a touching
pair is made by sliding a new block toward an existing one along a random direction until the
two are within :data:`TOUCH_GAP` units.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from service.perception.calibration import DEFAULT_WORKSPACE
from service.perception.catalog import Catalog, ObjectType
from service.perception.errors import InvalidObjectError
from service.perception.objects import SceneObject

__all__ = ["TOUCH_GAP", "overlaps", "random_scene"]

TOUCH_GAP = 0.05
"""Largest gap (workspace units) between the blocks of a touching pair."""


def overlaps(p: np.ndarray, q: np.ndarray, clearance: float = 0.0) -> bool:
    """True when convex polygons ``p`` and ``q`` (``(N, 2)``) come closer than ``clearance``.

    With ``clearance`` 0 this is an interior overlap test (shared edges do not overlap).
    """
    for poly in (p, q):
        e = np.roll(poly, -1, axis=0) - poly
        n = np.stack([-e[:, 1], e[:, 0]], axis=1)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        pp = p @ n.T
        qq = q @ n.T
        sep = np.maximum(qq.min(axis=0) - pp.max(axis=0), pp.min(axis=0) - qq.max(axis=0))
        if np.any(sep >= clearance - 1e-9):
            return False
    return True


def _inside(poly: np.ndarray, workspace: tuple[int, int], margin: float) -> bool:
    return bool(
        poly[:, 0].min() >= margin
        and poly[:, 1].min() >= margin
        and poly[:, 0].max() <= workspace[0] - margin
        and poly[:, 1].max() <= workspace[1] - margin
    )


def _radius(t: ObjectType, scale: float) -> float:
    return float(np.linalg.norm(t.local_polygon(), axis=1).max()) * scale


def random_scene(
    seed: int | np.random.Generator,
    count: int,
    *,
    catalog: Catalog | None = None,
    types: Sequence[int | str] | None = None,
    workspace: tuple[int, int] = DEFAULT_WORKSPACE,
    margin: float = 8.0,
    scale_range: tuple[float, float] = (0.85, 1.15),
    touching: float = 0.35,
    clearance: float = 3.0,
    max_tries: int = 2000,
) -> list[SceneObject]:
    """A random non-overlapping layout of ``count`` blocks.

    Parameters
    ----------
    seed : int or numpy.random.Generator
        Same seed, same layout.
    count : int
        Number of blocks.
    catalog : Catalog, optional
        Defaults to :meth:`Catalog.default`.
    types : sequence, optional
        Types to draw from (ids or names); all catalog types by default.
    workspace : tuple of int
        ``(width, height)`` in units.
    margin : float
        Minimum distance of every footprint from the workspace border.
    scale_range : tuple of float
        Uniform range of per-block scale.
    touching : float
        Probability that a block (after the first) is placed touching an earlier one.
    clearance : float
        Minimum gap between blocks that are not placed touching.
    max_tries : int
        Attempts per block before giving up with :class:`InvalidObjectError`.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    cat = catalog or Catalog.default()
    pool = [cat[t] for t in types] if types is not None else list(cat)
    if count < 0:
        raise InvalidObjectError(f"count must be >= 0, got {count}")
    placed: list[SceneObject] = []
    polys: list[np.ndarray] = []
    for _ in range(count):
        for _attempt in range(max_tries):
            t = pool[int(rng.integers(len(pool)))]
            scale = float(rng.uniform(*scale_range))
            rot = float(rng.uniform(0.0, 360.0))
            if placed and rng.random() < touching:
                k = int(rng.integers(len(placed)))
                a = placed[k]
                phi = rng.uniform(0.0, 2.0 * math.pi)
                d = np.array([math.cos(phi), math.sin(phi)])
                lo, hi = 0.0, _radius(cat[a.type], a.scale) + _radius(t, scale) + 1.0
                while hi - lo > TOUCH_GAP / 2:
                    mid = 0.5 * (lo + hi)
                    cand = t.footprint(a.x + mid * d[0], a.y + mid * d[1], rot, scale)
                    if overlaps(cand, polys[k]):
                        lo = mid
                    else:
                        hi = mid
                x, y = a.x + hi * d[0], a.y + hi * d[1]
                poly = t.footprint(x, y, rot, scale)
                others = [p for i, p in enumerate(polys) if i != k]
                if not _inside(poly, workspace, margin) or any(overlaps(poly, p, clearance) for p in others):
                    continue
            else:
                r = _radius(t, scale)
                x = float(rng.uniform(margin + r * 0.5, workspace[0] - margin - r * 0.5))
                y = float(rng.uniform(margin + r * 0.5, workspace[1] - margin - r * 0.5))
                poly = t.footprint(x, y, rot, scale)
                if not _inside(poly, workspace, margin) or any(overlaps(poly, p, clearance) for p in polys):
                    continue
            placed.append(SceneObject(t.id, float(x), float(y), rot, scale))
            polys.append(poly)
            break
        else:
            raise InvalidObjectError(f"could not place block {len(placed) + 1} of {count} without overlap")
    return placed
