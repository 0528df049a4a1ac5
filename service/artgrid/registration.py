"""Registration: translate an input so that its centroid sits at the grid centre.

The centroid is that of the objects' centres, or of the grid's activity (cell (i, j) centred at
x = j + 0.5, y = i + 0.5) when there are no objects. The shift is rounded to whole cells so that the
grid moves without interpolation (values stay exact) and grid and objects share one frame; the
residual misplacement is under one cell, far inside the elasticity ramp.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from .mto import Objects

__all__ = ["centroid", "centroid_reference", "centroid_shift", "register", "shift_grid"]


def _round(value: float) -> int:
    # Half away from floor, independent of Python's banker's rounding.
    return math.floor(value + 0.5)


def shift_grid(grid: npt.NDArray[np.float32], dx: int, dy: int, box: tuple[int, int, int, int] | None = None
               ) -> npt.NDArray[np.float32]:
    """Return ``grid`` moved by ``dx`` columns and ``dy`` rows; content leaving the grid is dropped.

    ``box`` = (r0, r1, c0, c1), when given, holds every nonzero cell of ``grid``: only it is copied.

    Examples
    --------
    >>> shift_grid(np.array([[1.0, 0.0, 0.0]], np.float32), 2, 0).tolist()
    [[0.0, 0.0, 1.0]]
    >>> shift_grid(np.array([[0.0, 1.0, 0.0]], np.float32), -1, 0, (0, 1, 1, 2)).tolist()
    [[1.0, 0.0, 0.0]]
    """
    rows, cols = grid.shape
    out = np.zeros(grid.shape, grid.dtype)  # (np.zeros_like took twice as long on a 200 x 200 grid)
    r0, r1, c0, c1 = (0, rows, 0, cols) if box is None else box
    # Source cells whose destination is on the grid, within the box.
    sr0, sr1 = max(r0, -dy), min(r1, rows - dy)
    sc0, sc1 = max(c0, -dx), min(c1, cols - dx)
    if sr0 < sr1 and sc0 < sc1:
        out[sr0 + dy:sr1 + dy, sc0 + dx:sc1 + dx] = grid[sr0:sr1, sc0:sc1]
    return out


def _mean(values: list[float]) -> float:
    """``float(np.mean(values))`` bit for bit for up to 128 values, in plain floats: numpy's pairwise summation
    (below 8 values one running sum; up to 128, eight running sums over the multiples of 8 added as a tree, then
    the rest one by one) and one division. A sum beyond float64 range is inf or NaN, as numpy's is."""
    n = len(values)
    if n < 8:
        total = 0.0
        for v in values:
            total += v
        return total / n
    r0, r1, r2, r3, r4, r5, r6, r7 = values[:8]
    end = n - n % 8
    for i in range(8, end, 8):
        r0 += values[i]
        r1 += values[i + 1]
        r2 += values[i + 2]
        r3 += values[i + 3]
        r4 += values[i + 4]
        r5 += values[i + 5]
        r6 += values[i + 6]
        r7 += values[i + 7]
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(end, n):
        total += values[i]
    return total / n


#: Most objects :func:`centroid` averages in plain floats (numpy's summation splits longer arrays).
_PLAIN_MEAN = 128


def centroid_reference(objects: Objects) -> tuple[float, float]:
    """The objects' centroid (x, y) as numpy's mean computes it (inf or NaN beyond float64 range)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return float(objects.poses[:, 0].mean()), float(objects.poses[:, 1].mean())


def centroid(objects: Objects) -> tuple[float, float]:
    """:func:`centroid_reference` bit for bit; in plain floats for up to 128 objects (numpy's per-call overhead is
    most of the cost there). ``objects`` must not be empty."""
    n = len(objects)
    if n > _PLAIN_MEAN:
        return centroid_reference(objects)
    flat = objects.poses.ravel().tolist()
    return _mean(flat[0::3]), _mean(flat[1::3])


def centroid_shift(objects: Objects, shape: tuple[int, int]) -> tuple[int, int]:
    """The whole-cell shift ``(dx, dy)`` that moves the (nonempty) objects' centroid to the centre of a grid of
    ``shape``; ValueError if the centroid is beyond float64 range."""
    cx, cy = centroid(objects)
    if not (math.isfinite(cx) and math.isfinite(cy)):
        raise ValueError("registration cannot centre objects whose centroid is beyond float64 range")
    rows, cols = shape
    return _round(cols / 2.0 - cx), _round(rows / 2.0 - cy)


def register(
    grid: npt.NDArray[np.float32], objects: Objects
) -> tuple[npt.NDArray[np.float32], Objects, tuple[float, float]]:
    """Centre the structure; returns the moved grid, moved objects and the offset (dx, dy)."""
    rows, cols = grid.shape
    if len(objects):
        dx, dy = centroid_shift(objects, (rows, cols))
    else:
        total = float(grid.sum(dtype=np.float64))
        cx = float(grid.sum(axis=0, dtype=np.float64) @ (np.arange(cols) + 0.5)) / total
        cy = float(grid.sum(axis=1, dtype=np.float64) @ (np.arange(rows) + 0.5)) / total
        dx = _round(cols / 2.0 - cx)
        dy = _round(rows / 2.0 - cy)
    return shift_grid(grid, dx, dy), objects.shifted(dx, dy), (float(dx), float(dy))
