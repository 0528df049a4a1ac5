"""Object matrices (MTO): the objects of an input, and the learned objects of a category.

An input's objects are ``(type, x, y, rotation)`` with activity 1. A category's MTO holds the same
columns plus an activity in [0, 1] that rises when later inputs bring a matching object and decays
when they do not (paper Table 1).

Matching (used by the RAS and by learning): objects pair up only with objects of the same type, by
an optimal assignment that minimises the summed centre distances (Hungarian method, per type).
A pair counts as *matched* when its distance is below ``d_max``, the end of the elasticity ramp.

Learning always follows eq. (2) (the paper: the MTO is "modified by the learning rule in (2)"),
whatever weight law the level uses: matched entries move activity toward 1 and pose toward the
input's (angles along the shorter arc), unmatched entries decay by ``(1 - beta)``, unmatched input
objects join with activity ``beta``. Rotations are treated as plain angles with period 360
degrees; the network does not know the objects' symmetries.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

from . import kernels

__all__ = ["MTO", "MTOEntry", "Objects", "assign", "keep_pairs", "kept_pairs", "learn_mto", "learn_mto_reference",
           "moved_by"]


@dataclass(frozen=True)
class MTOEntry:
    """One object of a category's object matrix (poses in the registered frame)."""

    type: int
    x: float
    y: float
    rotation: float
    activity: float


#: Most objects :meth:`Objects.type_counts` counts in plain Python.
_TALLY = 64


def moved_by(dx: float, dy: float) -> npt.NDArray[np.float64]:
    """The row a (N, 3) array of poses is added to, to move x by ``dx`` and y by ``dy``: ``(dx, dy, -0.0)``.

    x and y are the two column additions; a rotation plus -0.0 is the same rotation bit for bit (-0.0 is the
    identity of IEEE addition, +0.0 + -0.0 = +0.0 included), so one addition over whole rows, cheaper than two
    column additions into a copy, moves the objects without touching their rotations."""
    return np.array((dx, dy, -0.0), np.float64)


@dataclass(frozen=True)
class Objects:
    """The objects of one input: ``types`` (N,) int64 and ``poses`` (N, 3) float64 as x, y, rotation."""

    types: npt.NDArray[np.int64]
    poses: npt.NDArray[np.float64]
    # The assignments already made with this input, by the identity of the MTO (see ``assign``).
    _pairs: dict[int, tuple[Any, Pairs]] = field(default_factory=dict, init=False, repr=False, compare=False)
    # ``np.unique(types, return_counts=True)``, once (the bounds and checks of every candidate ask for it).
    _counts: list[tuple[npt.NDArray[np.int64], npt.NDArray[np.intp]]] = field(
        default_factory=list, init=False, repr=False, compare=False)
    # The inputs :meth:`shifted` made, by shift: an event scores, aligns and learns at a few shifts, several times
    # each, and one object per shift also lets :func:`assign` keep its answers across them.
    _moved: dict[tuple[float, float], Objects] = field(default_factory=dict, init=False, repr=False, compare=False)

    @classmethod
    def empty(cls) -> Objects:
        return cls(np.zeros(0, np.int64), np.zeros((0, 3), np.float64))

    def __len__(self) -> int:
        return int(self.types.shape[0])

    def type_counts(self) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.intp]]:
        """The distinct types in ascending order and how many objects have each (``np.unique``'s answer, kept;
        read-only arrays)."""
        if not self._counts:
            if len(self) <= _TALLY:
                # A handful of objects: a plain tally, sorted, is np.unique's answer without its overhead.
                tally: dict[int, int] = {}
                for t in self.types.tolist():
                    tally[t] = tally.get(t, 0) + 1
                order = sorted(tally)
                kinds = np.array(order, np.int64)
                counts = np.array([tally[t] for t in order], np.intp)
            else:
                kinds, counts = np.unique(self.types, return_counts=True)
            kinds.flags.writeable = False
            counts.flags.writeable = False
            self._counts.append((kinds, counts))
        return self._counts[0]

    def kept_shift(self, dx: float, dy: float) -> Objects | None:
        """The objects :meth:`shifted` already made for ``(dx, dy)``, None if it has not."""
        return self._moved.get((dx, dy))

    def shifted(self, dx: float, dy: float) -> Objects:
        """The objects moved by ``(dx, dy)``, kept: the same shift returns the same object (never written, like
        every ``Objects``; see :func:`assign`)."""
        key = (dx, dy)
        out = self._moved.get(key)
        if out is None:
            out = Objects(self.types, self.poses + moved_by(dx, dy))  # the same types, never written
            out._counts.extend(self._counts)  # the same types
            self._moved[key] = out
        return out


@dataclass(frozen=True)
class MTO:
    """A category's object matrix: ``types`` (E,), ``poses`` (E, 3) and ``activity`` (E,)."""

    types: npt.NDArray[np.int64]
    poses: npt.NDArray[np.float64]
    activity: npt.NDArray[np.float64]
    @classmethod
    def from_objects(cls, objects: Objects) -> MTO:
        """Fast learning: a new category copies the input's objects with activity 1."""
        return cls(objects.types.copy(), objects.poses.copy(), np.ones(len(objects), np.float64))

    def __len__(self) -> int:
        return int(self.types.shape[0])

    def entries(self) -> tuple[MTOEntry, ...]:
        # From lists: the same ints and floats as indexing the arrays element by element, in a sixth of the time.
        return tuple(
            MTOEntry(t, x, y, r, a)
            for t, (x, y, r), a in zip(self.types.tolist(), self.poses.tolist(), self.activity.tolist(), strict=True)
        )

    def type_activity(self) -> dict[int, float]:
        """Summed activity per type, accumulated in entry order."""
        out: dict[int, float] = {}
        for t, a in zip(self.types.tolist(), self.activity.tolist(), strict=True):
            out[t] = out.get(t, 0.0) + a
        return out

    def select(self, keep: npt.NDArray[np.intp]) -> MTO:
        return MTO(self.types[keep], self.poses[keep], self.activity[keep])


#: The indices of paired input objects and entries and their distances.
Pairs = tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.float64]]
#: Whether :func:`assign` keeps its answers (off only to check that keeping them changes nothing).
CACHE_PAIRS = True
#: Whether :func:`pairing` tries the per-type enumeration first (off only to check it against the general solver).
PAIR_BY_TYPE = True



def assign(objects: Objects, mto: MTO) -> Pairs:
    """Pair input objects with stored entries of the same type, minimising summed distance.

    Returns ``(input_index, entry_index, distance)``, ordered by input index; distances are
    capped at 1e150. The arrays are read-only.

    One event pairs the same input with the same MTO several times (the search's RAS, the partial
    match, learning); the first answer is kept on ``objects``, keyed by the MTO object itself. Both
    are frozen and their arrays are never written after construction, so a kept answer is the one
    :func:`pairing` would compute again, array for array.

    Examples
    --------
    >>> obj = Objects(np.array([1, 1]), np.array([[0.0, 0, 0], [10, 0, 0]]))
    >>> mto = MTO(np.array([1]), np.array([[9.0, 0, 0]]), np.ones(1))
    >>> [a.tolist() for a in assign(obj, mto)]
    [[1], [0], [1.0]]
    """
    if not CACHE_PAIRS:
        return pairing(objects, mto)
    got = kept_pairs(objects, mto)
    return keep_pairs(objects, mto, pairing(objects, mto)) if got is None else got


def kept_pairs(objects: Objects, mto: MTO) -> Pairs | None:
    """The assignment of ``objects`` with ``mto`` that :func:`assign` kept, None if there is none yet."""
    kept = objects._pairs.get(id(mto))
    return kept[1] if kept is not None and kept[0] is mto else None


def keep_pairs(objects: Objects, mto: MTO, got: Pairs) -> Pairs:
    """Keep ``got``, which must be :func:`pairing`'s answer for ``objects`` and ``mto``, for :func:`assign` (its
    arrays made read-only); returns it."""
    for a in got:
        a.flags.writeable = False
    objects._pairs[id(mto)] = (mto, got)
    return got


def pairing(objects: Objects, mto: MTO) -> Pairs:
    """The assignment :func:`assign` returns, always computed afresh."""
    n, e = len(objects), len(mto)
    if n == 0 or e == 0:
        empty = np.zeros(0, np.intp)
        return empty, empty.copy(), np.zeros(0, np.float64)
    # Poses are finite but may be huge; a distance beyond float64 would make the cost matrix
    # infinite and the assignment infeasible. Capped, such a pair still counts as far apart.
    # One assignment over all objects, cross-type pairs priced above any same-type total: the
    # optimum then pairs as many same-type objects as possible and, among those pairings, the
    # per-type optima; the cross-type pairs it is forced into are dropped afterwards.
    if PAIR_BY_TYPE:
        # The same pairs when they are unambiguous per type (see ``kernels.typed_pairs``), without the solver.
        got = kernels.typed_pairs(objects.types, objects.poses, mto.types, mto.poses)
        if got is not None:
            return got
    dist, cost = kernels.pair_costs(objects.types, objects.poses, mto.types, mto.poses)
    r_idx, c_idx = linear_sum_assignment(cost)
    keep = objects.types[r_idx] == mto.types[c_idx]
    r_idx, c_idx = r_idx[keep], c_idx[keep]
    return r_idx.astype(np.intp), c_idx.astype(np.intp), dist[r_idx, c_idx]


def _wrap(angle: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Angle difference folded into [-180, 180)."""
    return np.mod(angle + 180.0, 360.0) - 180.0


def learn_mto(
    mto: MTO, objects: Objects, beta: float, d_max: float
) -> tuple[MTO, npt.NDArray[np.intp]]:
    """Move ``mto`` toward the input's ``objects`` with rate ``beta`` (eq. 2 per entry).

    Returns the new MTO and, for each input object, the index of the entry that now stands for it
    (its matched entry, or the entry appended for it; -1 when ``beta == 0`` left it out).

    The update runs on Python floats, entry by entry: the same IEEE double operations, one rounding each, as
    :func:`learn_mto_reference` (numpy, kept to test this against), whose dozen array operations on a handful of
    entries took four times as long (134 against 34 us for five entries and five objects). ``x % 360.0`` is
    ``np.mod``'s remainder: both take ``fmod`` and add the divisor to a remainder of the other sign.

    Examples
    --------
    >>> mto = MTO(np.array([100]), np.array([[10.0, 10.0, 350.0]]), np.ones(1))
    >>> obj = Objects(np.array([100]), np.array([[12.0, 10.0, 10.0]]))
    >>> new, where = learn_mto(mto, obj, beta=0.5, d_max=15.0)
    >>> new.poses.tolist(), where.tolist()
    ([[11.0, 10.0, 360.0]], [0])
    """
    i_idx, e_idx, dist = assign(objects, mto)
    stay = 1.0 - beta
    activity = [a * stay for a in mto.activity.tolist()]
    old_activity = mto.activity.tolist()
    poses = mto.poses.tolist()
    inputs = objects.poses.tolist()
    where = [-1] * len(objects)
    for i, e, d in zip(i_idx.tolist(), e_idx.tolist(), dist.tolist(), strict=True):
        if not d < d_max:
            continue
        a = old_activity[e]
        activity[e] = a + beta * (1.0 - a)
        tx, ty, tr = inputs[i]
        px, py, pr = poses[e]
        poses[e] = [px + beta * (tx - px), py + beta * (ty - py), pr + beta * (((tr - pr) + 180.0) % 360.0 - 180.0)]
        where[i] = e
    types = mto.types.tolist()
    if beta > 0.0:
        for i, w in enumerate(where):
            if w < 0:
                where[i] = len(types)
                types.append(int(objects.types[i]))
                poses.append(list(inputs[i]))
                activity.append(beta)
    return MTO(np.array(types, np.int64), np.array(poses, np.float64).reshape(-1, 3),
               np.array(activity, np.float64)), np.array(where, np.intp)


def learn_mto_reference(
    mto: MTO, objects: Objects, beta: float, d_max: float
) -> tuple[MTO, npt.NDArray[np.intp]]:
    """:func:`learn_mto` in numpy, array by array (the reference it is tested against)."""
    i_idx, e_idx, dist = assign(objects, mto)
    ok = dist < d_max
    i_idx, e_idx = i_idx[ok], e_idx[ok]
    poses = mto.poses.copy()
    activity = mto.activity * (1.0 - beta)
    activity[e_idx] = mto.activity[e_idx] + beta * (1.0 - mto.activity[e_idx])
    target = objects.poses[i_idx]
    poses[e_idx, :2] += beta * (target[:, :2] - poses[e_idx, :2])
    poses[e_idx, 2] += beta * _wrap(target[:, 2] - poses[e_idx, 2])
    where = np.full(len(objects), -1, np.intp)
    where[i_idx] = e_idx
    types = mto.types
    if beta > 0.0:
        fresh = np.flatnonzero(where < 0)
        where[fresh] = len(mto) + np.arange(fresh.size)
        types = np.concatenate([types, objects.types[fresh]])
        poses = np.concatenate([poses, objects.poses[fresh]])
        activity = np.concatenate([activity, np.full(fresh.size, beta)])
    return MTO(types.astype(np.int64), poses, activity), where
