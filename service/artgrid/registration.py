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

__all__ = ["register", "shift_grid"]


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
    out = np.zeros_like(grid)
    r0, r1, c0, c1 = (0, rows, 0, cols) if box is None else box
    # Source cells whose destination is on the grid, within the box.
    sr0, sr1 = max(r0, -dy), min(r1, rows - dy)
    sc0, sc1 = max(c0, -dx), min(c1, cols - dx)
    if sr0 < sr1 and sc0 < sc1:
        out[sr0 + dy:sr1 + dy, sc0 + dx:sc1 + dx] = grid[sr0:sr1, sc0:sc1]
    return out


def register(
    grid: npt.NDArray[np.float32], objects: Objects
) -> tuple[npt.NDArray[np.float32], Objects, tuple[float, float]]:
    """Centre the structure; returns the moved grid, moved objects and the offset (dx, dy)."""
    rows, cols = grid.shape
    if len(objects):
        with np.errstate(over="ignore", invalid="ignore"):
            cx = float(objects.poses[:, 0].mean())
            cy = float(objects.poses[:, 1].mean())
        if not (math.isfinite(cx) and math.isfinite(cy)):
            raise ValueError("registration cannot centre objects whose centroid is beyond float64 range")
    else:
        total = float(grid.sum(dtype=np.float64))
        cx = float(grid.sum(axis=0, dtype=np.float64) @ (np.arange(cols) + 0.5)) / total
        cy = float(grid.sum(axis=1, dtype=np.float64) @ (np.arange(rows) + 0.5)) / total
    dx = _round(cols / 2.0 - cx)
    dy = _round(rows / 2.0 - cy)
    return shift_grid(grid, dx, dy), objects.shifted(dx, dy), (float(dx), float(dy))
