"""Rebuilding a memory from the observation log: a fresh (or checkpointed) network plus the log in order.

Used when a cell is loaded at start (checkpoint + the rows after it, each row checked first: ``hub.load_cell``) and
by ``artgrid replay`` (a fresh network, possibly with other parameters, + the whole log); the live path learns
each event with the same helpers (:func:`grid_for`, :func:`net_objects`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from service.artgrid import ARTgrid, ARTgridConfig, ARTgridResult
from service.artgrid.inputs import ObjectTuple
from service.perception.catalog import Catalog
from service.perception.grid import render
from service.perception.objects import Scene, SceneObject
from service.store import LogRow, Store, decode

__all__ = ["Loaded", "apply_row", "follow", "grid_for", "load", "replay", "same_state"]

log = logging.getLogger(__name__)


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


def load(store: Store, name: str, config: dict[str, Any], catalog: Catalog) -> tuple[ARTgrid, int, int]:
    """A cell's memory as stored: its latest checkpoint plus the log rows after it.

    Returns (network, events, id of the last row included). An unusable checkpoint is logged and the whole log
    replayed instead.
    """
    cp = store.checkpoint(name)
    net: ARTgrid | None = None
    after, events = 0, 0
    if cp is not None:
        try:
            net = ARTgrid.from_state(decode(cp.state).state)
            after, events = cp.event_id, cp.events
        except ValueError as exc:
            log.warning("cell %s: checkpoint unusable (%s); rebuilding from the whole log", name, exc)
    if net is None:
        net = ARTgrid(ARTgridConfig.from_dict(config))
    n, last = replay(net, store.log(name, after=after), catalog)
    return net, events + n, last or after


def same_state(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Whether two ``ARTgrid.state_dict()`` are identical (arrays bit for bit, with their dtypes)."""
    if a.keys() != b.keys():
        return False
    for key, value in a.items():
        other = b[key]
        if isinstance(value, np.ndarray) or isinstance(other, np.ndarray):
            if not (
                isinstance(value, np.ndarray) and isinstance(other, np.ndarray) and value.dtype == other.dtype
                and np.array_equal(value, other)
            ):
                return False
        elif value != other:
            return False
    return True


@dataclass
class Loaded:
    """A memory read from a store: its configuration, network, number of events and last log id included."""

    config: dict[str, Any]
    net: ARTgrid
    events: int
    last: int


def _has_row(store: Store, name: str, row_id: int) -> bool:
    first = next(store.log(name, after=row_id - 1), None)
    return first is not None and first.id == row_id


def follow(
    store: Store,
    name: str,
    config: dict[str, Any],
    catalog: Catalog,
    known: Loaded | None,
    fresh: Callable[[], tuple[ARTgrid, int, int]] | None = None,
) -> Loaded:
    """The memory of ``name`` now: ``known`` brought up to date with the log rows after it, else loaded afresh
    (with ``fresh()``, by default :func:`load`).

    A standby calls this while it waits for a lease, so that taking a cell over costs only the newest rows. The
    log only grows, except that reset, delete and import remove *all* of a cell's rows, and ids are never reused:
    ``known`` is therefore still a prefix of the log when the configuration is unchanged and its last row (or, for
    an empty ``known``, the first new row) exists both before and after the new rows are read. Anything else
    loads the cell afresh.
    """
    if known is not None and known.config == config:
        anchor = known.last
        if not anchor or _has_row(store, name, anchor):
            tail = list(store.log(name, after=anchor))
            if tail and not anchor:
                anchor = tail[0].id
            if not anchor or _has_row(store, name, anchor):
                n, last = replay(known.net, tail, catalog)
                return Loaded(config, known.net, known.events + n, last or known.last)
    net, events, last = fresh() if fresh is not None else load(store, name, config, catalog)
    return Loaded(config, net, events, last)
