"""Convex polygon geometry for building structures of blocks in contact.

Every catalog footprint is convex (square, rectangle, triangle, and the disc as a 96-gon), so
overlap is the area of a convex clip and contact is a small distance between two boundaries.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["area", "contact_distance", "distance", "overlap_area", "penetration"]

Polygon = npt.NDArray[np.float64]


def area(poly: Polygon) -> float:
    """Unsigned area of a simple polygon ``(N, 2)`` (shoelace formula)."""
    p = np.asarray(poly, dtype=np.float64)
    if len(p) < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))


def _ccw(poly: Polygon) -> Polygon:
    p = np.asarray(poly, dtype=np.float64)
    x, y = p[:, 0], p[:, 1]
    signed = float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    return p if signed >= 0 else p[::-1]


def overlap_area(a: Polygon, b: Polygon) -> float:
    """Area of the intersection of two convex polygons.

    Polygons whose bounding circles are apart are answered without clipping; the clip itself is
    Sutherland-Hodgman of ``a`` by ``b``, vectorised over the vertices of ``a``.
    """
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    ra = float(np.max(np.hypot(*(a - ca).T)))
    rb = float(np.max(np.hypot(*(b - cb).T)))
    if float(np.hypot(*(ca - cb))) > ra + rb or penetration(a, b) <= 0.0:
        return 0.0
    return _clip_area(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))


def _normals(p: Polygon) -> Polygon:
    e = np.roll(p, -1, axis=0) - p
    n = np.stack([-e[:, 1], e[:, 0]], axis=1)
    length = np.hypot(n[:, 0], n[:, 1])
    return n[length > 1e-12] / length[length > 1e-12, None]


def penetration(a: Polygon, b: Polygon) -> float:
    """Overlap depth of two convex polygons along their best separating axis; <= 0 when apart.

    Separating axis theorem: two convex polygons are disjoint exactly when their projections on
    some edge normal of either polygon do not overlap. The smallest projection overlap is how far
    one would have to move for them to only touch.
    """
    axes = np.concatenate([_normals(np.asarray(a, dtype=np.float64)), _normals(np.asarray(b, dtype=np.float64))])
    pa = np.asarray(a, dtype=np.float64) @ axes.T
    pb = np.asarray(b, dtype=np.float64) @ axes.T
    depth = np.minimum(pa.max(axis=0) - pb.min(axis=0), pb.max(axis=0) - pa.min(axis=0))
    return float(depth.min())


def contact_distance(moving: Polygon, fixed: Polygon, direction: tuple[float, float]) -> float:
    """How far ``moving`` must travel along the unit vector ``direction`` to just touch ``fixed``.

    Both polygons are convex and ``moving`` starts overlapping ``fixed``. Under a translation
    ``d * u`` the projection of ``moving`` on every axis shifts by ``d * (u . axis)``, so the
    distance at which each separating axis opens is a closed form; the polygons separate at the
    smallest of them (separating axis theorem). Exact, no bisection.
    """
    a = np.asarray(moving, dtype=np.float64)
    b = np.asarray(fixed, dtype=np.float64)
    axes = np.concatenate([_normals(a), _normals(b)])
    pa = a @ axes.T
    pb = b @ axes.T
    s = axes @ np.asarray(direction, dtype=np.float64)
    amin, amax, bmin, bmax = pa.min(axis=0), pa.max(axis=0), pb.min(axis=0), pb.max(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(s > 1e-12, (bmax - amin) / s, np.where(s < -1e-12, (bmin - amax) / s, np.inf))
    return float(max(0.0, d.min()))


def _clip_area(a: Polygon, b: Polygon) -> float:
    # Clip by the polygon with fewer edges: the loop runs over clip edges, the vertices are vectorised.
    if len(b) > len(a):
        a, b = b, a
    subject = _ccw(a)
    clip = _ccw(b)
    n = len(clip)
    for i in range(n):
        if len(subject) < 3:
            return 0.0
        c = clip[i]
        e = clip[(i + 1) % n] - c
        nxt = np.roll(subject, -1, axis=0)
        # Positive cross product: the vertex lies left of the clip edge, i.e. inside a CCW polygon.
        sp = e[0] * (subject[:, 1] - c[1]) - e[1] * (subject[:, 0] - c[0])
        sq = np.roll(sp, -1)
        inside = sp >= 0
        crossing = inside != (sq >= 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(crossing, sp / np.where(crossing, sp - sq, 1.0), 0.0)
        cut = subject + t[:, None] * (nxt - subject)
        # Each vertex contributes itself if inside, then the edge's crossing point if it has one.
        points = np.stack([subject, cut], axis=1).reshape(-1, 2)
        keep = np.stack([inside, crossing], axis=1).reshape(-1)
        subject = points[keep]
    if len(subject) < 3:
        return 0.0
    return area(subject)


def _point_segment_distances(points: Polygon, poly: Polygon) -> float:
    """Smallest distance from any of ``points`` to any edge of the closed polygon ``poly``."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    ab = b - a  # (E, 2)
    ap = points[:, None, :] - a[None, :, :]  # (P, E, 2)
    denom = np.maximum(np.sum(ab * ab, axis=1), 1e-18)
    t = np.clip(np.sum(ap * ab[None], axis=2) / denom[None], 0.0, 1.0)
    nearest = a[None] + t[..., None] * ab[None]
    d = np.hypot(points[:, None, 0] - nearest[..., 0], points[:, None, 1] - nearest[..., 1])
    return float(d.min())


def distance(a: Polygon, b: Polygon) -> float:
    """Distance between the boundaries of two convex polygons; 0 when they overlap.

    For disjoint convex polygons the closest pair always involves a vertex of one of them,
    so vertex-to-edge distances in both directions suffice.
    """
    pa = np.asarray(a, dtype=np.float64)
    pb = np.asarray(b, dtype=np.float64)
    if overlap_area(pa, pb) > 1e-9:
        return 0.0
    return min(_point_segment_distances(pa, pb), _point_segment_distances(pb, pa))
