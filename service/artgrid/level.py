"""One level of the network (Ga1 or Ga2): its weight matrix, per-category bookkeeping and search.

Weights are one contiguous float32 array of shape (capacity, m, n); rows ``[0, size)`` are the
categories in creation order, so a row index orders like the category id. The capacity doubles
when full, which keeps creation amortised O(1) without per-category arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .alignment import Shift, Window, best_shift
from .config import LevelConfig
from .mto import MTO, Objects, learn_mto
from .quantize import quantize
from .ras import adapted, mtoc
from .resonance import Box, intersections, kernel

__all__ = ["Level", "Scored", "Search"]

# Ranked candidates reported per level. Each reported candidate needs its exact RAS gain (an object
# assignment), so this is a cost on the hot path: at 1000 Ga2 categories, 5 instead of 3 made a recognize
# about 12 % slower (`artgrid bench core`). Three runner-ups are what an operator reads anyway.
N_REPORTED = 3
# MTO entries whose activity decays below this are dropped unless a stored sequence uses them.
PRUNE_ACTIVITY = 0.01
# Candidates per level whose best translation the alignment search looks for: the best by the cheap bound
# at the first guess. At 1000 Ga2 categories each costs ~0.2 ms per level (`artgrid bench core`); the right
# category of a perturbed input was among the top three in every run of `artgrid experiment paper`.
N_ALIGNED = 3


@dataclass(frozen=True)
class Scored:
    row: int
    resonance: float
    gain: float
    score: float
    passed: bool
    shift: Shift = (0, 0)  # the translation (relative to the searched frame) it was scored at


@dataclass(frozen=True)
class Search:
    winner: Scored | None
    ranked: tuple[Scored, ...]


class Level:
    """Storage and search of one level."""

    def __init__(self, shape: tuple[int, int], capacity: int = 8) -> None:
        self.shape = shape
        self.size = 0
        self.weights = np.zeros((capacity, *shape), np.float32)
        self.norms = np.zeros(capacity, np.float64)
        self.ids: list[int] = []
        self.counts: list[int] = []
        self.parents: list[int] = []  # row in the parent level, -1 for none
        self.children: list[list[int]] = []  # rows in the child level
        self.mtos: list[MTO] = []
        self.sequences: list[tuple[int, ...] | None] = []
        # Summed MTO activity per object type, for mtoc1 over all categories at once.
        self.type_cols: dict[int, int] = {}
        self.type_act = np.zeros((capacity, 0), np.float64)
        self.type_cnt = np.zeros((capacity, 0), np.float64)  # entries per type
        self.act_total = np.zeros(capacity, np.float64)

    # -- storage ---------------------------------------------------------------------------

    def _grow(self) -> None:
        cap = max(8, 2 * self.weights.shape[0])
        weights = np.zeros((cap, *self.shape), np.float32)
        weights[: self.size] = self.weights[: self.size]
        self.weights = weights
        for name in ("norms", "act_total"):
            old = getattr(self, name)
            new = np.zeros(cap, np.float64)
            new[: self.size] = old[: self.size]
            setattr(self, name, new)
        for name in ("type_act", "type_cnt"):
            old2 = getattr(self, name)
            new2 = np.zeros((cap, old2.shape[1]), np.float64)
            new2[: self.size] = old2[: self.size]
            setattr(self, name, new2)

    def _refresh_types(self, row: int) -> None:
        per_type = self.mtos[row].type_activity()
        new = [t for t in per_type if t not in self.type_cols]
        if new:
            for t in new:
                self.type_cols[t] = len(self.type_cols)
            for name in ("type_act", "type_cnt"):
                old = getattr(self, name)
                wider = np.zeros((old.shape[0], len(self.type_cols)), np.float64)
                wider[:, : old.shape[1]] = old
                setattr(self, name, wider)
        self.type_act[row] = 0.0
        self.type_cnt[row] = 0.0
        for t, a in per_type.items():
            self.type_act[row, self.type_cols[t]] = a
        for t in self.mtos[row].types.tolist():
            self.type_cnt[row, self.type_cols[t]] += 1.0
        self.act_total[row] = float(self.mtos[row].activity.sum())

    def add(self, cid: int, grid: npt.NDArray[np.float32], mto: MTO, parent: int,
            sequence: tuple[int, ...] | None, count: int = 1) -> int:
        """Append a category whose prototype copies ``grid`` (fast learning, eq. 3)."""
        if self.size == self.weights.shape[0]:
            self._grow()
        row = self.size
        self.weights[row] = grid
        self.norms[row] = float(self.weights[row].sum(dtype=np.float64))
        self.size += 1
        self.ids.append(cid)
        self.counts.append(count)
        self.parents.append(parent)
        self.children.append([])
        self.mtos.append(mto)
        self.sequences.append(sequence)
        self._refresh_types(row)
        return row

    def set_mto(self, row: int, mto: MTO) -> None:
        self.mtos[row] = mto
        self._refresh_types(row)

    def learn(self, row: int, grid: npt.NDArray[np.float32], objects: Objects, cfg: LevelConfig,
              offered: tuple[int, ...] | None) -> None:
        """Move category ``row`` toward the input by the level's law and the MTO rule."""
        w = self.weights[row].astype(np.float64)
        i = grid.astype(np.float64)
        if cfg.law == "proportional":
            new = cfg.beta * i + (1.0 - cfg.beta) * w  # eq. (2)
        else:
            new = cfg.beta * np.minimum(i, w) + (1.0 - cfg.beta) * w  # eq. (1)
        self.weights[row] = np.clip(quantize(new), 0.0, 1.0)
        self.norms[row] = float(self.weights[row].sum(dtype=np.float64))
        self.counts[row] += 1
        mto, where = learn_mto(self.mtos[row], objects, cfg.beta, cfg.d_max)
        sequence = self.sequences[row]
        if sequence is None and offered is not None:
            sequence = tuple(int(where[k]) for k in offered if where[k] >= 0) or None
        keep_mask = mto.activity >= PRUNE_ACTIVITY
        if sequence is not None:
            keep_mask[list(sequence)] = True
        if not keep_mask.all():
            keep = np.flatnonzero(keep_mask)
            remap = np.full(len(mto), -1, np.intp)
            remap[keep] = np.arange(keep.size)
            mto = mto.select(keep)
            if sequence is not None:
                sequence = tuple(int(remap[k]) for k in sequence)
        self.sequences[row] = sequence
        self.set_mto(row, mto)

    # -- search ----------------------------------------------------------------------------

    def search(self, rows: npt.NDArray[np.intp] | None, grid: npt.NDArray[np.float32], box: Box,
               norm: float, objects: Objects, cfg: LevelConfig, choice: str, choice_alpha: float,
               window: Window | None = None) -> Search:
        """Rank candidate ``rows`` (all categories when None) and find the resonating one.

        Resonance is computed for all candidates at once. The RAS needs an assignment per
        candidate, so it runs lazily: a bound on r from the vectorised mtoc1 (the other three
        checks taken at their best) bounds m', and candidates whose bound cannot change the
        outcome or the reported ranking are never assigned.

        With a ``window``, the :data:`N_ALIGNED` best candidates by that bound (by the choice value
        with ``choice == "fuzzy"``) are moved to the shift within it that maximises their
        resonance, and scored there (objects shifted alike); the others stay at shift (0, 0).
        """
        idx = np.arange(self.size, dtype=np.intp) if rows is None else rows
        if idx.size == 0:
            return Search(None, ())
        inter = intersections(self.weights[: self.size], rows, grid, box)
        norms = self.norms[idx]
        v = cfg.ras_weights
        limit = cfg.ras_limit
        n_obj = len(objects)
        if n_obj:
            share, upper = self._type_bounds(idx, objects)
            r_bound = v[0] * (2.0 * share - 1.0)
            for vi, ub in zip(v[1:], upper, strict=True):
                # mtoc_i lies in [0, ub]: its term is at most v_i (2 ub - 1), or |v_i| if v_i < 0.
                r_bound = r_bound + (vi * (2.0 * ub - 1.0) if vi >= 0 else abs(vi))
        else:
            share = np.zeros(idx.size)
            r_bound = np.zeros(idx.size)
        in_norm = np.full(idx.size, norm)
        shifts: dict[int, Shift] = {}
        if window is not None:
            m0 = kernel(inter, norm, norms)
            first = inter / (choice_alpha + norms) if choice == "fuzzy" else m0 + limit * r_bound * (1.0 - m0)
            for k in np.lexsort((idx, -first))[:N_ALIGNED].tolist():
                shift, inter[k], in_norm[k] = best_shift(
                    self.weights[int(idx[k])], float(norms[k]), grid, box, norm, window)
                if shift != (0, 0):
                    shifts[k] = shift
        m = kernel(inter, in_norm, norms)
        # Slack against last-bit differences between the bound's sums and the exact ones.
        bound = m + limit * r_bound * (1.0 - m) + 1e-9 if n_obj else m

        def exact(k: int) -> Scored:
            mk = float(m[k])
            shift = shifts.get(k, (0, 0))
            if n_obj:
                seen = objects.shifted(*shift) if k in shifts else objects
                checks = mtoc(seen, self.mtos[int(idx[k])], cfg.d_min, cfg.d_max, float(share[k]))
                gain, score = adapted(mk, checks, v, limit)
            else:
                gain, score = 0.0, mk
            return Scored(int(idx[k]), mk, gain, score, score >= cfg.vigilance, shift)

        if choice == "fuzzy":
            key = inter / (choice_alpha + norms)
            order = np.lexsort((idx, -key))
            ranked: list[Scored] = []
            winner: Scored | None = None
            for pos, k in enumerate(order.tolist()):
                report = pos < N_REPORTED
                hunt = winner is None and bound[k] >= cfg.vigilance
                if not (report or hunt):
                    if winner is not None:
                        break
                    continue
                s = exact(k)
                if report:
                    ranked.append(s)
                if winner is None and s.passed:
                    winner = s
            return Search(winner, tuple(ranked))

        order = np.lexsort((idx, -bound))
        best: list[Scored] = []
        for k in order.tolist():
            if len(best) == N_REPORTED and bound[k] < best[-1].score:
                break
            s = exact(k)
            best.append(s)
            best.sort(key=lambda c: (-c.score, c.row))
            del best[N_REPORTED:]
        top = best[0]
        return Search(top if top.passed else None, tuple(best))

    def _type_bounds(self, idx: npt.NDArray[np.intp], objects: Objects
                     ) -> tuple[npt.NDArray[np.float64], tuple[npt.NDArray[np.float64], ...]]:
        """mtoc1 of all candidates, and upper bounds of mtoc2..mtoc4 from the type counts alone.

        Pairs need a common type, so at most sum_t min(n_t, entries_t) input objects can match
        (mtoc3) and at most sum_t min(n_t, activity_t) stored activity (mtoc4); without any
        possible pair mtoc2 is 0.
        """
        kinds, counts = np.unique(objects.types, return_counts=True)
        inter = np.zeros(idx.size, np.float64)
        pairs = np.zeros(idx.size, np.float64)
        for t, c in zip(kinds.tolist(), counts.tolist(), strict=True):
            col = self.type_cols.get(t)
            if col is not None:
                inter += np.minimum(float(c), self.type_act[idx, col])
                pairs += np.minimum(float(c), self.type_cnt[idx, col])
        n = float(len(objects))
        total = self.act_total[idx]
        share = inter / np.maximum(n, total)
        m2 = (pairs > 0).astype(np.float64)
        m3 = pairs / n
        m4 = np.where(total > 0, inter / np.where(total > 0, total, 1.0), 0.0)
        return share, (m2, m3, np.minimum(m4, 1.0))
