"""Rebuilding a memory from the observation log: a fresh (or checkpointed) network plus the log in order.

Used when a cell is loaded at start (checkpoint + the rows after it, each row checked first: ``hub.load_cell``) and
by ``artgrid replay`` (a fresh network, possibly with other parameters, + the whole log); the live path learns
each event with the same helpers (:func:`grid_for`, :func:`net_objects`).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from service.artgrid import ARTgrid, ARTgridResult
from service.artgrid.inputs import ObjectTuple
from service.perception.catalog import Catalog
from service.perception.grid import render
from service.perception.objects import Scene, SceneObject
from service.store import LogRow

__all__ = ["apply_row", "grid_for", "replay"]


def grid_for(objects: Scene, shape: tuple[int, int], catalog: Catalog) -> np.ndarray:
    """The input grid of a scene: the objects rendered on the network's grid."""
    return render(objects, size=shape, catalog=catalog)


def net_objects(objects: Scene) -> tuple[ObjectTuple, ...]:
    """Objects in the form the network takes: (type id, x, y, rotation)."""
    return tuple((int(o.type), float(o.x), float(o.y), float(o.rotation)) for o in objects)


def scene(row: LogRow) -> list[SceneObject]:
    """The scene objects of a log row."""
    return [SceneObject(t, x, y, r, s) for (t, x, y, r, s) in row.objects]


def apply_row(net: ARTgrid, row: LogRow, catalog: Catalog) -> ARTgridResult:
    """Apply one logged learning event to ``net``, exactly as the live service applied it."""
    objs = scene(row)
    grid = grid_for(objs, net.config.shape, catalog)
    return net.learn(grid, net_objects(objs), row.sequence)


def replay(net: ARTgrid, rows: Iterable[LogRow], catalog: Catalog) -> tuple[int, int]:
    """Apply ``rows`` in order; returns (events applied, id of the last row, 0 if none)."""
    n = 0
    last = 0
    for row in rows:
        apply_row(net, row, catalog)
        n += 1
        last = row.id
    return n, last
