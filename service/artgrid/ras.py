"""Resonance Adaptation Subsystem (RAS): object-level evidence that raises or lowers m.

``mtoc = (mtoc1, mtoc2, mtoc3, mtoc4)``, each in [0, 1], compares an input's objects with a
category's MTO (stored objects count by their activity):

- mtoc1: share of objects of identical type, sum_t min(n_in(t), a_mto(t)) / max(N_in, A_mto);
- mtoc2: mean elasticity of the paired centres (same type, optimal assignment), weighted by the
  stored activity; elasticity 1 for d <= d_min, (d_max - d) / (d_max - d_min) between, 0 beyond
  (eq. 7 with its sign error corrected);
- mtoc3: input side, 1 - missing / total: the share of input objects with a matched entry
  (same type, distance below d_max);
- mtoc4: stored side, the share of stored activity on entries matched by an input object.

The gain is r = sum_i v_i (2 mtoc_i - 1) in [-1, 1] and m' = m + limit * r * (1 - m), so the RAS
moves m by at most ``limit`` of the remaining gap. m' is not clipped: it lies in [-limit, 1].

An input without objects gives the RAS nothing to judge: r = 0 and m' = m.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from . import kernels
from . import mto as _mto
from .mto import MTO, Objects, assign

__all__ = ["adapted", "elasticity", "mtoc", "mtoc_compiled", "type_share"]


def elasticity(distance: npt.ArrayLike, d_min: float, d_max: float) -> npt.NDArray[np.float64]:
    """Elasticity of object centres at ``distance`` (corrected eq. 7).

    Examples
    --------
    >>> elasticity([0.0, 8.0, 11.5, 15.0, 20.0], 8.0, 15.0).tolist()
    [1.0, 1.0, 0.5, 0.0, 0.0]
    """
    d = np.asarray(distance, dtype=np.float64)
    return np.clip((d_max - d) / (d_max - d_min), 0.0, 1.0)


def type_share(objects: Objects, mto: MTO) -> float:
    """mtoc1: multiset intersection of types over the larger (activity-weighted) count."""
    stored = mto.type_activity()
    total = float(mto.activity.sum())
    n = len(objects)
    if n == 0 and total == 0.0:
        return 1.0
    kinds, counts = objects.type_counts()
    inter = sum(min(float(c), stored.get(int(t), 0.0)) for t, c in zip(kinds, counts, strict=True))
    return inter / max(float(n), total)


def mtoc(
    objects: Objects, mto: MTO, d_min: float, d_max: float, share: float | None = None
) -> tuple[float, float, float, float]:
    """The four object-matrix checks of ``objects`` against ``mto``.

    ``share`` supplies a precomputed mtoc1 (the network computes it for all categories at once).

    Examples
    --------
    >>> mto = MTO(np.array([1, 2]), np.array([[0.0, 0, 0], [50, 0, 0]]), np.array([1.0, 1.0]))
    >>> obj = Objects(np.array([1, 3]), np.array([[11.5, 0, 0], [50, 0, 0]]))
    >>> mtoc(obj, mto, 8.0, 15.0)
    (0.5, 0.5, 0.5, 0.5)
    """
    m1 = type_share(objects, mto) if share is None else share
    _, e_idx, dist = assign(objects, mto)
    # A handful of pairs: plain floats beat numpy's per-call overhead here.
    span = d_max - d_min
    weight = elastic = matched_act = 0.0
    matched = 0
    for a, d in zip(mto.activity[e_idx].tolist(), dist.tolist(), strict=True):
        weight += a
        elastic += a * min(1.0, max(0.0, (d_max - d) / span))
        if d < d_max:
            matched += 1
            matched_act += a
    m2 = elastic / weight if weight > 0 else 0.0
    n = len(objects)
    m3 = matched / n if n else 0.0
    total = float(mto.activity.sum())
    m4 = matched_act / total if total > 0 else 0.0
    return m1, m2, m3, m4


def mtoc_compiled(objects: Objects, mto: MTO, d_min: float, d_max: float, share: float | None = None,
                  total: float | None = None) -> tuple[float, float, float, float]:
    """:func:`mtoc`, bit for bit, with the pairing and the checks in one compiled call when the per-type
    pairing is unambiguous (see ``kernels.typed_pairs``); the pairs are kept on ``objects`` as :func:`assign`
    keeps them. ``total`` supplies ``float(mto.activity.sum())`` (a level keeps it per category).
    :func:`mtoc` stays the reference.

    Examples
    --------
    >>> mto = MTO(np.array([1, 2]), np.array([[0.0, 0, 0], [50, 0, 0]]), np.array([1.0, 1.0]))
    >>> obj = Objects(np.array([1, 3]), np.array([[11.5, 0, 0], [50, 0, 0]]))
    >>> mtoc_compiled(obj, mto, 8.0, 15.0)
    (0.5, 0.5, 0.5, 0.5)
    """
    m1 = type_share(objects, mto) if share is None else share
    tot = float(mto.activity.sum()) if total is None else total
    pairs = _mto.kept_pairs(objects, mto) if _mto.CACHE_PAIRS else None
    if pairs is None and _mto.PAIR_BY_TYPE and len(objects) and len(mto):
        got = kernels.typed_checks(objects.types, objects.poses, mto.types, mto.poses, mto.activity, d_min, d_max,
                                   tot)
        if got is not None:
            if _mto.CACHE_PAIRS:
                _mto.keep_pairs(objects, mto, got[0])
            return (m1, *got[1])
    if pairs is None:
        pairs = assign(objects, mto)
    return (m1, *kernels.pair_checks(mto.activity, pairs[1], pairs[2], len(objects), d_min, d_max, tot))


def adapted(m: float, checks: tuple[float, float, float, float], v: tuple[float, ...], limit: float
            ) -> tuple[float, float]:
    """Return ``(gain, m')`` for resonance ``m`` and object checks ``checks``.

    Examples
    --------
    >>> adapted(0.5, (1.0, 1.0, 1.0, 1.0), (0.4, 0.2, 0.2, 0.2), 0.3)
    (0.15, 0.65)
    """
    r = 0.0
    for vi, ci in zip(v, checks, strict=True):
        r += vi * (2.0 * ci - 1.0)
    gain = limit * r * (1.0 - m)
    return gain, m + gain
