"""Build orders planned by the service, and what the bridge reports about them.

:func:`plan_order` is the pure part: from a category's stored assembly sequence, the loose parts and an origin
pose it decides which part goes to which step and where (workspace units), or refuses with a code naming the
problem. :class:`BuildBook` remembers the orders this instance planned and follows them through the bridge's
events (``artgrid/<cell>/arm/events``).

Decisions:

- The structure's reference point is the centroid of its steps' poses (with registration on, the grid centre).
  ``origin`` puts that point at (x, y) and turns the structure about it by ``rotation`` degrees,
  counter-clockwise as seen in the image (y down: +90 turns the x axis to point up); each part turns with it.
- Parts are matched to steps per type by an optimal assignment (:func:`scipy.optimize.linear_sum_assignment`)
  on the distance from part to target, so the total travel with a part in the gripper is smallest. Only the
  parts used go into the order, in step order; extra parts stay where they lie.
- Every placed part's footprint (the catalog outline at its target pose) must lie on the cell's grid (the
  workspace, 0..width x 0..height); the loose parts may lie anywhere the bridge's calibration reaches (it checks
  them against the arm before moving).
- The book keeps at most :data:`MAX_BUILDS_PER_CELL` orders per cell (the oldest are forgotten) and the last
  :data:`MAX_EVENTS` events of each, in memory: a restarted service forgets them, the bridge's log keeps them.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

import schemas
from service.core.errors import BuildNotFound, NoSequence, OutOfWorkspace, PartsMissing

__all__ = [
    "MAX_BUILDS_PER_CELL",
    "MAX_EVENTS",
    "BuildBook",
    "Part",
    "plan_order",
    "where_it_stands",
]

MAX_BUILDS_PER_CELL = 200
MAX_EVENTS = 100


@dataclass(frozen=True)
class Part:
    """A loose part with its type resolved to a catalog id, as given (``pose`` goes into the order)."""

    type: int
    name: str
    pose: schemas.ObjectPose


def _centre(steps: Sequence[schemas.AssemblyStep]) -> tuple[float, float]:
    return (sum(s.x for s in steps) / len(steps), sum(s.y for s in steps) / len(steps))


def _targets(steps: Sequence[schemas.AssemblyStep], origin: schemas.Origin) -> list[tuple[float, float, float]]:
    cx, cy = _centre(steps)
    th = math.radians(origin.rotation)
    c, s = math.cos(th), math.sin(th)
    out = []
    for st in steps:
        dx, dy = st.x - cx, st.y - cy
        out.append((origin.x + dx * c + dy * s, origin.y - dx * s + dy * c, st.rotation + origin.rotation))
    return out


def _footprint(outline: np.ndarray | None, u: float, v: float, rotation: float) -> np.ndarray:
    if outline is None:
        return np.array([[u, v]])
    th = math.radians(rotation)
    c, s = math.cos(th), math.sin(th)
    x, y = outline[:, 0], outline[:, 1]
    return np.stack([u + x * c + y * s, v - x * s + y * c], axis=1)


def _inside(points: np.ndarray, width: int, height: int, tol: float = 1e-6) -> bool:
    return bool(
        (points[:, 0] >= -tol).all() and (points[:, 0] <= width + tol).all()
        and (points[:, 1] >= -tol).all() and (points[:, 1] <= height + tol).all()
    )  # fmt: skip


def where_it_stands(steps: Sequence[schemas.AssemblyStep]) -> schemas.Origin:
    """The origin that rebuilds a recognized structure where it was seen (its steps' observation poses)."""
    n = len(steps)
    return schemas.Origin(x=sum(s.x_obs for s in steps) / n, y=sum(s.y_obs for s in steps) / n, rotation=0.0)


def plan_order(
    *,
    cell: str,
    order_id: str,
    category: int,
    steps: Sequence[schemas.AssemblyStep],
    parts: Sequence[Part],
    origin: schemas.Origin,
    workspace: tuple[int, int],
    names: dict[int, str],
    outlines: dict[int, np.ndarray] | None = None,
    dry_run: bool = False,
) -> schemas.BuildOrder:
    """The order that builds ``steps`` from ``parts`` at ``origin``; refuses what cannot be built.

    Raises
    ------
    NoSequence
        ``steps`` is empty.
    PartsMissing
        Some type has fewer loose parts than steps; the message lists every short type.
    OutOfWorkspace
        A placed part's footprint (``outlines``: type -> vertices at rotation 0 around the centroid; a point when
        the type has none) leaves ``workspace`` (width, height); the message names the steps.
    """
    if not steps:
        raise NoSequence(f"Ga2 category {category} of cell {cell!r} has no stored assembly sequence")
    needed: dict[int, int] = {}
    for st in steps:
        needed[st.type] = needed.get(st.type, 0) + 1
    short = []
    for t, n in sorted(needed.items()):
        have = sum(1 for p in parts if p.type == t)
        if have < n:
            short.append(f"{names.get(t, f'type {t}')} ({t}): {n} needed, {have} given")
    if short:
        raise PartsMissing("not enough loose parts: " + "; ".join(short))
    targets = _targets(steps, origin)
    width, height = workspace
    outside = [
        f"step {st.step} ({names.get(st.type, st.type)}) at ({u:.1f}, {v:.1f})"
        for st, (u, v, rot) in zip(steps, targets, strict=True)
        if not _inside(_footprint((outlines or {}).get(st.type), u, v, rot), width, height)
    ]
    if outside:
        raise OutOfWorkspace(
            f"built at ({origin.x:g}, {origin.y:g}) turned {origin.rotation:g} deg, "
            f"part of the structure leaves the workspace 0..{width} x 0..{height}: " + ", ".join(outside)
        )
    chosen = [-1] * len(steps)
    for t in needed:
        rows = [i for i, st in enumerate(steps) if st.type == t]
        cols = [j for j, p in enumerate(parts) if p.type == t]
        cost = np.array(
            [[math.hypot(parts[j].pose.x - targets[i][0], parts[j].pose.y - targets[i][1]) for j in cols] for i in rows]
        )
        for r, c in zip(*linear_sum_assignment(cost), strict=True):
            chosen[rows[int(r)]] = cols[int(c)]
    used = [parts[j].pose for j in chosen]
    placed = [st.model_copy(update={"x_obs": u, "y_obs": v}) for st, (u, v, _) in zip(steps, targets, strict=True)]
    plan = [
        schemas.PlannedStep(step=st.step, part=i, x=u, y=v, rotation=rot)
        for i, (st, (u, v, rot)) in enumerate(zip(steps, targets, strict=True))
    ]
    return schemas.BuildOrder(
        cell=cell, order_id=order_id, category=category, assembly_sequence=placed, parts=used,
        origin=(origin.x, origin.y), dry_run=dry_run, plan=plan,
    )  # fmt: skip


_FINAL: dict[str, schemas.BuildState] = {"done": "done", "failed": "failed", "aborted": "aborted"}


class BuildBook:
    """The orders this instance planned, per cell, and their progress from the bridge's events."""

    def __init__(self) -> None:
        self._cells: dict[str, OrderedDict[str, schemas.BuildStatus]] = {}

    def add(self, order: schemas.BuildOrder, state: schemas.BuildState) -> schemas.BuildStatus:
        book = self._cells.setdefault(order.cell, OrderedDict())
        status = schemas.BuildStatus(
            order_id=order.order_id, cell=order.cell, category=order.category, state=state,
            of=len(order.assembly_sequence),
        )  # fmt: skip
        book.pop(order.order_id, None)
        book[order.order_id] = status
        while len(book) > MAX_BUILDS_PER_CELL:
            book.popitem(last=False)
        return status

    def get(self, cell: str, order_id: str) -> schemas.BuildStatus:
        book = self._cells.get(cell)
        status = None if book is None else book.get(order_id)
        if status is None:
            raise BuildNotFound(f"no build order {order_id!r} was planned for cell {cell!r} on this instance")
        return status

    def __contains__(self, key: tuple[str, str]) -> bool:
        return key[1] in self._cells.get(key[0], {})

    def event(self, ev: schemas.BuildEvent) -> schemas.BuildStatus | None:
        """Apply one bridge event; None when it is about an order this instance did not plan."""
        book = self._cells.get(ev.cell)
        old = None if book is None else book.get(ev.order_id)
        if old is None or book is None:
            return None
        update: dict[str, object] = {"events": [*old.events, ev][-MAX_EVENTS:]}
        if ev.kind in _FINAL:
            update["state"] = _FINAL[ev.kind]
            if ev.kind != "done":
                update["error"] = ev.message or ev.kind
        elif old.state not in _FINAL.values():
            update["state"] = "accepted" if ev.kind in ("accepted", "planned") else "running"
        if ev.kind == "step_done" and ev.step is not None:
            update["steps_done"] = max(old.steps_done, ev.step)
        if ev.kind == "done":
            update["steps_done"] = old.of
        new = old.model_copy(update=update)
        book[ev.order_id] = new
        return new
