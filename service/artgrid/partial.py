"""Partial match: the resonance of an input with a Ga2 prototype over the part of the grid both have.

A block hidden by the gripper, an extra part left on the table or two blocks detected as one make a
structure differ from its stored variant by one block. Aligned (see ``alignment``), such an input still
resonates with its family's Ga2 prototypes only at about 0.6-0.75: the missing block's cells count in
|W| and an extra block's in |I|, so the union grows by a whole block while the intersection loses one.
Ga2 (eq. 6 with rho2 = 0.81) then founds a category of its own for nearly every such member, and Ga2 ends
up with twice the categories of the clean set.

The paper's Ga2 holds the specific variants of a Ga1 shape. We read a variant as the arrangement of the
blocks that are there, not as the presence of every block: the MTO already says, block by block, which
objects of the input and of the category correspond (same type, optimal assignment, closer than d_max),
so the blocks without a partner are known. Every candidate Ga2 reports gets a second score beside its
full one: if at most one input object and at most one stored object (activity >= ``SOLID``) lack a
partner, and at least ``MIN_PAIRED`` pairs remain, the resonance is recomputed with the cells *owned* by
the unpaired blocks left out of I and W alike. A cell is owned by the nearest object
centre (input and stored centres together, within ``2 * d_max``); it is left out when that centre is an
unpaired one. The RAS checks stay those of the whole input (a missing block still lowers mtoc1 and
mtoc4); the candidate keeps the better of the two m', and passes if that reaches rho2. Scoring only the
candidates that fail in full (the first attempt) made the choice depend on the order of learning: a member
that had joined its category partially chose a sibling learned later that passed in full (at 45 inputs,
3 runs, both-level score 97.0 % against 99.3 % with both scores). A partial winner learns only what
was seen of it: eq. (2) outside the left-out cells (inside them the prototype stays as it is), the MTO rule
without the unpaired input object, and the unpaired stored entry keeps its activity. So a hidden block is
not forgotten and an extra one is not learned.

All sums are of multiples of 2**-24 (see ``quantize``) in float64, so the outcome is exact and the same on
every machine; the distances to the centres are compared with a strict ``<`` (a cell at equal distance
stays in). Only ``registration="align"`` uses it, so memories learned with centroid registration are
judged as before.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from . import kernels
from .mto import MTO, Objects, assign
from .resonance import Box

__all__ = ["MIN_PAIRED", "SOLID", "Partial", "cut_reference", "partial_match"]

#: Stored entries below this activity are not counted as blocks that could be missing (a block another
#: input brought once starts at beta and fades).
SOLID = 0.5
#: Pairs of corresponding blocks a partial match needs besides the unpaired ones.
MIN_PAIRED = 2


@dataclass(frozen=True)
class Partial:
    """A partial match: its resonance, the cells left out and the unpaired blocks.

    ``mask`` covers ``region`` = (r0, r1, c0, c1) of the grid; ``lone_input`` are indices of input objects,
    ``lone_stored`` of MTO entries.
    """

    resonance: float
    region: Box
    mask: npt.NDArray[np.bool_] = field(repr=False, compare=False)
    lone_input: tuple[int, ...] = ()
    lone_stored: tuple[int, ...] = ()


def partial_match(
    weight: npt.NDArray[np.float32], weight_norm: float, grid: npt.NDArray[np.float32], box: Box, norm: float,
    objects: Objects, mto: MTO, d_max: float,
) -> Partial | None:
    """The resonance over the cells not owned by an unpaired block, or None when the match is not partial.

    ``grid`` (support ``box``, |I| = ``norm``) and ``objects`` are in the frame the candidate was scored in.

    Examples
    --------
    >>> w = np.zeros((40, 60), np.float32); w[10:20, 5:15] = w[10:20, 25:35] = w[10:20, 45:55] = 1.0
    >>> g = w.copy(); g[10:20, 45:55] = 0.0                     # the third block is hidden
    >>> mto = MTO(np.array([1, 1, 1]), np.array([[10.0, 15, 0], [30, 15, 0], [50, 15, 0]]), np.ones(3))
    >>> seen = Objects(np.array([1, 1]), np.array([[10.0, 15, 0], [30, 15, 0]]))
    >>> got = partial_match(w, float(w.sum()), g, (10, 20, 5, 35), float(g.sum()), seen, mto, 15.0)
    >>> got.resonance, got.lone_input, got.lone_stored
    (1.0, (), (2,))
    >>> partial_match(w, float(w.sum()), w, (10, 20, 5, 55), float(w.sum()), Objects(mto.types, mto.poses),
    ...                   mto, 15.0) is None                     # nothing unpaired: not a partial match
    True
    """
    i_idx, e_idx, dist = assign(objects, mto)
    # A handful of objects: plain lists and sets beat numpy's per-call overhead here.
    pairs = [(i, e) for i, e, d in zip(i_idx.tolist(), e_idx.tolist(), dist.tolist(), strict=True) if d < d_max]
    if len(pairs) < MIN_PAIRED:
        return None
    taken_in, taken_st = {i for i, _ in pairs}, {e for _, e in pairs}
    lone_in = [k for k in range(len(objects)) if k not in taken_in]
    if len(lone_in) > 1:
        return None
    lone_st = [k for k, a in enumerate(mto.activity.tolist()) if a >= SOLID and k not in taken_st]
    if not (lone_in or lone_st) or len(lone_st) > 1:
        return None
    paired_in = np.array([i for i, _ in pairs], np.intp)
    paired_st = np.array([e for _, e in pairs], np.intp)
    kept = np.concatenate([objects.poses[paired_in, :2], mto.poses[paired_st, :2]])
    lone = np.concatenate([objects.poses[np.array(lone_in, np.intp), :2], mto.poses[np.array(lone_st, np.intp), :2]])
    rows, cols = grid.shape
    reach = 2.0 * d_max
    # The cells any unpaired block can own: within ``reach`` of its centre.
    r0 = max(0, int(np.floor(lone[:, 1].min() - reach)))
    r1 = min(rows, int(np.ceil(lone[:, 1].max() + reach)) + 1)
    c0 = max(0, int(np.floor(lone[:, 0].min() - reach)))
    c1 = min(cols, int(np.ceil(lone[:, 0].max() + reach)) + 1)
    if r0 >= r1 or c0 >= c1:
        return None
    mask, cells, inter, cut_inter, cut_i, cut_w = kernels.partial_cut(weight, grid, box, (r0, r1, c0, c1), lone,
                                                                      kept, reach)
    if cells == 0:
        return None
    inter -= cut_inter
    i_norm = norm - cut_i
    w_norm = weight_norm - cut_w
    union = i_norm + w_norm - inter
    if union <= 0:
        return None
    return Partial(inter / union, (r0, r1, c0, c1), mask, tuple(lone_in), tuple(lone_st))


def cut_reference(
    weight: npt.NDArray[np.float32], grid: npt.NDArray[np.float32], box: Box, region: Box,
    lone: npt.NDArray[np.float64], kept: npt.NDArray[np.float64], reach: float,
) -> tuple[npt.NDArray[np.bool_], int, float, float, float, float]:
    """:func:`~service.artgrid.kernels.partial_cut` in numpy: the form the compiled pass is tested against."""
    r0, r1, c0, c1 = region
    ys = np.arange(r0, r1, dtype=np.float64)[:, None] + 0.5
    xs = np.arange(c0, c1, dtype=np.float64)[None, :] + 0.5

    def nearest(centres: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        out = np.full((r1 - r0, c1 - c0), np.inf)
        for x, y in centres.tolist():
            np.minimum(out, (xs - x) ** 2 + (ys - y) ** 2, out=out)
        return out

    to_lone = nearest(lone)
    mask = (to_lone < reach * reach) & (to_lone < nearest(kept))
    b0, b1, b2, b3 = box
    inter = float(np.minimum(weight[b0:b1, b2:b3], grid[b0:b1, b2:b3]).sum(dtype=np.float64))
    w_cut = weight[r0:r1, c0:c1][mask]
    i_cut = grid[r0:r1, c0:c1][mask]
    return (mask, int(mask.sum()), inter, float(np.minimum(w_cut, i_cut).sum(dtype=np.float64)),
            float(i_cut.sum(dtype=np.float64)), float(w_cut.sum(dtype=np.float64)))
