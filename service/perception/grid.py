"""Rendering object lists to the ARTgrid input grid.

Grid cell (row i, column j) covers workspace ``x in [j, j+1)``, ``y in [i, i+1)``; one cell is
one workspace unit. Each object's footprint is filled with activity 1 and edge cells hold the
covered fraction of their area (anti-aliasing by 8 x 8 supersampling). Overlapping footprints
do not add up: a cell's activity is the covered fraction of the union, so the grid stays in
``[0, 1]``. Parts of footprints outside the grid are clipped.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from service.perception.catalog import Catalog, placed_footprints
from service.perception.errors import InvalidObjectError
from service.perception.objects import SceneObject, to_scene_objects
from service.perception.raster import coverage_vertices

__all__ = ["GRID_SIZE", "render"]

GRID_SIZE = 200
_MAX_GRID = 4096


def _grid_shape(size: int | tuple[int, int]) -> tuple[int, int]:
    if isinstance(size, tuple):
        if len(size) != 2:
            raise InvalidObjectError(f"grid size must be an int or (h, w), got {size!r}")
        h, w = size
    else:
        h = w = size
    if isinstance(h, bool) or isinstance(w, bool) or not isinstance(h, int) or not isinstance(w, int):
        raise InvalidObjectError(f"grid size must be integers, got {size!r}")
    if not (0 < h <= _MAX_GRID and 0 < w <= _MAX_GRID):
        raise InvalidObjectError(f"grid size must be 1..{_MAX_GRID} per side, got {size!r}")
    return h, w


def render(
    objects: Iterable[object],
    size: int | tuple[int, int] = GRID_SIZE,
    catalog: Catalog | None = None,
) -> np.ndarray:
    """Render objects to an activity grid.

    Parameters
    ----------
    objects : iterable
        :class:`SceneObject`, :class:`DetectedObject`, anything with ``type``/``x``/``y``/
        ``rotation`` (and optional ``scale``) attributes, or ``(type, x, y, rotation[, scale])``
        tuples; types are ids or names.
    size : int or tuple of int
        Grid side, or ``(h, w)``. One cell is one workspace unit whatever the size.
    catalog : Catalog, optional
        Defaults to :meth:`Catalog.default`.

    Returns
    -------
    numpy.ndarray
        ``float32`` array ``(h, w)`` in ``[0, 1]``.

    Examples
    --------
    >>> g = render([("cube", 100.0, 100.0, 0.0)])
    >>> float(g.sum()), float(g[100, 100]), float(g[89, 100])
    (400.0, 1.0, 0.0)
    """
    shape = _grid_shape(size)
    cat = catalog or Catalog.default()
    scene: list[SceneObject] = to_scene_objects(objects, cat)
    verts, starts = placed_footprints([(cat[o.type], o.x, o.y, o.rotation, o.scale) for o in scene])
    return coverage_vertices(verts, starts, shape)
