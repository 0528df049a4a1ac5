"""Rebuilding a memory from the observation log: a fresh (or checkpointed) network plus the log in order.

The one code path that turns stored rows into a memory: the hub loads each cell with :func:`load` (checkpoint +
the rows after it) and a standby follows the log with :func:`follow`; ``artgrid replay``, ``artgrid store check``
and ``artgrid store copy`` use the same functions; the live path learns each event with the same helpers
(:func:`grid_for`, :func:`net_objects`). Every row is checked before it is learned (:func:`check_row`, the bounds
of an observation, as an import checks them): a row that cannot be read, is out of bounds or cannot be learned
raises :class:`Unloadable` naming its id, so the hub quarantines that cell alone.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from schemas import MAX_OBJECTS
from service.artgrid import ARTgrid, ARTgridConfig, ARTgridResult, ObjectTuple
from service.perception.catalog import Catalog
from service.perception.grid import render
from service.perception.objects import Scene, SceneObject
from service.store import LogRow, Store, decode
from service.store.snapshot import ImportRefused, log_row

__all__ = [
    "Loaded", "Unloadable", "apply_row", "check_row", "follow", "grid_for", "load", "net_objects", "replay",
    "same_state",
]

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


class Unloadable(ValueError):
    """A cell's stored memory cannot be loaded; the message names the row or the setting."""


def check_row(row: LogRow, catalog: Catalog) -> None:
    """A stored log row within the bounds of an observation (:func:`service.store.snapshot.log_row`, what an
    import checks); :class:`Unloadable` naming the row if not."""
    if not row.objects or len(row.objects) > MAX_OBJECTS:
        raise Unloadable(f"log row {row.id} has {len(row.objects)} objects (1..{MAX_OBJECTS} allowed)")
    raw = {"objects": [list(o) for o in row.objects], "sequence": None if row.sequence is None else list(row.sequence)}
    try:
        log_row(0, raw, catalog.ids, where="")
    except ImportRefused as exc:
        raise Unloadable(f"log row {row.id}: {str(exc).lstrip('.: ')}") from None


def replay(net: ARTgrid, rows: Iterable[LogRow], catalog: Catalog) -> tuple[int, int]:
    """Apply ``rows`` in order, each checked first; returns (events applied, id of the last row, 0 if none).

    Raises
    ------
    Unloadable
        A row the store cannot read, out of the bounds of an observation (:func:`check_row`) or that the network
        refuses; the message names the row. The rows before it have been applied to ``net``.
    """
    n = 0
    last = 0
    it = iter(rows)
    while True:
        try:
            row = next(it)
        except StopIteration:
            break
        except ValueError as exc:  # a row the store cannot even read: the message names its id
            raise Unloadable(str(exc)) from None
        check_row(row, catalog)
        try:
            apply_row(net, row, catalog)
        except (ValueError, KeyError) as exc:
            raise Unloadable(f"log row {row.id} cannot be learned ({exc})") from None
        n += 1
        last = row.id
    return n, last


def load(
    store: Store, name: str, config: Mapping[str, Any], catalog: Catalog, *, max_grid_side: int | None = None
) -> tuple[ARTgrid, int, int]:
    """A cell's memory as stored: its latest checkpoint plus the log rows after it (:func:`replay`).

    Returns (network, events, id of the last row included). An unusable checkpoint is logged and the whole log
    replayed instead.

    Raises
    ------
    Unloadable
        The configuration is refused or has a side over ``max_grid_side``, the checkpoint includes rows the log
        does not have, or a row cannot be read, is out of bounds or cannot be learned; the message names it.
    """
    try:
        cfg = ARTgridConfig.from_dict(dict(config))
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise Unloadable(f"its stored configuration is refused ({exc})") from None
    if max_grid_side is not None and max(cfg.shape) > max_grid_side:
        raise Unloadable(f"its grid {cfg.shape[0]} x {cfg.shape[1]} exceeds --max-grid-side {max_grid_side}")
    cp = store.checkpoint(name)
    net: ARTgrid | None = None
    after, events = 0, 0
    if cp is not None:
        last_logged = store.last_id(name)
        if cp.event_id > last_logged:
            raise Unloadable(
                f"its checkpoint includes log row {cp.event_id} but the log ends at row {last_logged}: "
                "events would be skipped"
            )
        try:
            net = ARTgrid.from_state(decode(cp.state).state)
            after, events = cp.event_id, cp.events
        except (ValueError, TypeError) as exc:
            log.warning("cell %s: checkpoint unusable (%s); rebuilding from the whole log", name, exc)
    if net is None:
        net = ARTgrid(cfg)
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
    *,
    max_grid_side: int | None = None,
) -> Loaded:
    """The memory of ``name`` now: ``known`` brought up to date with the log rows after it (:func:`replay`), else
    loaded afresh (:func:`load`); :class:`Unloadable` as they raise it.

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
    net, events, last = load(store, name, config, catalog, max_grid_side=max_grid_side)
    return Loaded(config, net, events, last)
