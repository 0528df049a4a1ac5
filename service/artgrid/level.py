"""One level of the network (Ga1 or Ga2): its weight matrix, per-category bookkeeping and search.

Weights are one contiguous float32 array of shape (capacity, m, n); rows ``[0, size)`` are the
categories in creation order, so a row index orders like the category id. The capacity doubles
when full, which keeps creation amortised O(1) without per-category arrays. Rows from ``size`` on are
zero in every per-category array: a level only appends rows (:meth:`Level.add`, which a loaded state goes
through too), and a grown or widened array starts as zeros.

The weights live in a private anonymous mapping of their own (:func:`_mapped_zeros`), so that doubling the
capacity moves the mapping's pages (``mremap``) instead of copying every filled row into fresh memory, which the
2-core benchmark machine writes at about 0.7 GB/s (first-touch page faults): the learn that doubles a 200 x 200 Ga2
level from 1024 to 2048 rows took 330-358 ms copying its 160 MB; it takes 11-19 ms. Where some other holder keeps a
view of the weights (the mapping cannot move then), the level copies them as before. Huge pages are advised for
the mapping as numpy advises them for its own large arrays (the search reads the weights; see the README on
transparent huge pages).

Beside the weights a level keeps what its search bounds need, updated with every change of a
category: per-block sums of each prototype (``kernels.BLOCK`` cells square) and the MTOs padded
into (capacity, entries) arrays. The search (:meth:`Level.search`) reads a prototype's cells and
assigns its objects only for candidates whose bounds say they can still matter; it returns
exactly what the exhaustive search (:meth:`Level.search_exhaustive`, kept as the reference)
returns.
"""

from __future__ import annotations

import contextlib
import copy as _copy
import functools
import heapq
import math
import mmap
import sys
from collections.abc import Iterable, Iterator
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from . import kernels
from . import mto as _mto
from .alignment import Shift, Window, align_candidates, best_shift
from .config import LevelConfig
from .mto import MTO, Objects, learn_mto
from .partial import Partial
from .ras import adapted, mtoc, mtoc_compiled
from .resonance import Box, intersections, kernel

__all__ = ["Level", "Scored", "Search", "search_bounds_reference"]

# Ranked candidates reported per level. Each reported candidate needs its exact RAS gain (an object
# assignment), so this is a cost on the hot path: at 1000 Ga2 categories, 5 instead of 3 made a recognize
# about 12 % slower (`artgrid bench core`). Three runner-ups are what an operator reads anyway.
N_REPORTED = 3
# MTO entries whose activity decays below this are dropped unless a stored sequence uses them.
PRUNE_ACTIVITY = 0.01
# Candidates of the first level searched (Ga1; Ga2 in flat mode) whose best translation is looked for: the
# best by the cheap bound at the first guess, as many as are reported. Each costs one alignment search; Ga2
# aligns only its best child, from the Ga1 winner's shift, and only when that child matches partially (see
# ``network``). ``Window.candidates`` carries it. Two instead of three: at 45 perturbed inputs (10 runs of
# ``artgrid experiment paper``) Ga1 made 5.6 categories instead of 5.4 (ARI 0.971 against 0.985).
N_ALIGNED = 3
N_ALIGNED_CHILDREN = 1
# Whether a bounded score-mode search runs its loop as one compiled call (``_Bounded.run_compiled``); off only to
# check it against its Python form and to time that beside it (``artgrid bench core``'s python-loop row).
COMPILED_RUN = True


@contextlib.contextmanager
def python_loop() -> Iterator[None]:
    """Within the block, bounded score-mode searches run their loop in Python (see :data:`COMPILED_RUN`)."""
    global COMPILED_RUN
    before, COMPILED_RUN = COMPILED_RUN, False
    try:
        yield
    finally:
        COMPILED_RUN = before

# What :meth:`Level.copy_rows` copies row by row: arrays indexed by row first, lists with one item per row (an
# MTO's arrays and a children list are copied, the other items are immutable). Any other attribute is copied
# whole.
_ROW_ARRAYS = frozenset({"weights", "norms", "blocks", "type_act", "type_cnt", "act_total", "obj_types", "obj_x",
                         "obj_y", "obj_act", "obj_count"})
_ROW_LISTS = frozenset({"ids", "counts", "parents", "sequences", "mtos", "children"})


def _filled_copy(value: npt.NDArray[Any], size: int, capacity: int | None = None) -> npt.NDArray[Any]:
    """A per-category array copied by its filled rows ``[0, size)`` into zeros of ``capacity`` rows (default its
    own): equal to ``value`` at its own capacity, since its rows beyond are zero (see the module docstring), while
    the rest of a fresh array stays untouched zero pages. The copy of mapped weights (:func:`_mapped_zeros`) is
    mapped in turn, so that it can grow in place later.

    A whole copy writes every row: at 1024 categories of 200 x 200 grown to 2048 rows, the catch-up copy of the
    weights took 0.16-0.62 s against 0.08 s this way (the catch-up after that growth 664-673 -> 99-106 ms).
    """
    rows = value.shape[0] if capacity is None else capacity
    if _mapping_of(value) is not None:
        fresh = _mapped_zeros(rows, value.shape[1:])
    else:
        fresh = np.zeros((rows, *value.shape[1:]), value.dtype)
    fresh[:size] = value[:size]
    return fresh


# numpy advises huge pages for arrays from 4 MiB on; the mapped weights follow it, in mappings of whole huge pages.
_HUGE_FROM = 4 << 20
_HUGE_PAGE = 2 << 20


def _length(nbytes: int) -> int:
    """The length of a mapping for ``nbytes`` of weights: whole huge pages where huge pages are advised, so that
    the kernel can place it, and move it, on huge-page boundaries."""
    return -(-nbytes // _HUGE_PAGE) * _HUGE_PAGE if nbytes >= _HUGE_FROM else nbytes


def _mapped_zeros(rows: int, shape: tuple[int, ...]) -> npt.NDArray[np.float32]:
    """Zero float32 weights of ``rows`` rows of ``shape`` in a private anonymous mapping of their own, which
    :func:`_grown` can extend in place; untouched pages cost no memory."""
    if rows * math.prod(shape) == 0 or not hasattr(mmap, "MAP_ANONYMOUS"):  # (none on Windows: numpy's, copied)
        return np.zeros((rows, *shape), np.float32)
    return _view(_mapping(_length(rows * math.prod(shape) * 4)), rows, shape)


def _view(m: mmap.mmap, rows: int, shape: tuple[int, ...]) -> npt.NDArray[np.float32]:
    """The float32 weights of ``rows`` rows of ``shape`` at the start of ``m``."""
    return np.frombuffer(m, np.float32, rows * math.prod(shape)).reshape(rows, *shape)


def _mapping(length: int) -> mmap.mmap:
    m = mmap.mmap(-1, length, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    _advise(m, length)
    return m


def _advise(m: mmap.mmap, length: int) -> None:
    if length >= _HUGE_FROM and hasattr(mmap, "MADV_HUGEPAGE"):
        with contextlib.suppress(OSError):  # a kernel without transparent huge pages
            m.madvise(mmap.MADV_HUGEPAGE)


@functools.cache
def _moves_whole_huge_pages() -> bool:
    """Whether this kernel puts a mapping of whole huge pages on a huge-page boundary (Linux does from 6.7 on), so
    that moving it (``mremap``) keeps its huge pages. Where it does not, a moved mapping's huge pages would be split
    into small ones, which slows the search (see the README on transparent huge pages): there :func:`_grown` copies
    instead. Two mappings of different lengths are tried, so that chance alignment (1 in 512) does not pass. Only
    Linux moves a mapping (``mremap``)."""
    if not sys.platform.startswith("linux"):
        return False
    for length in (2 * _HUGE_PAGE, 3 * _HUGE_PAGE):
        m = _mapping(length)
        view = np.frombuffer(m, np.uint8)
        aligned = view.ctypes.data % _HUGE_PAGE == 0
        del view
        m.close()
        if not aligned:
            return False
    return True


def _mapping_of(value: npt.NDArray[Any]) -> mmap.mmap | None:
    """The mapping :func:`_mapped_zeros` made for ``value`` (None if ``value`` lives elsewhere)."""
    base: object = value.base
    while isinstance(base, np.ndarray):
        base = base.base
    obj = base.obj if isinstance(base, memoryview) else None
    return obj if isinstance(obj, mmap.mmap) else None


def _grown(level: Level, name: str, capacity: int) -> npt.NDArray[Any]:
    """The per-category array ``name`` of ``level`` grown to ``capacity`` rows (its filled rows kept, the rest
    zero): mapped weights in place where this kernel keeps a moved mapping's huge pages and nothing else holds a view
    of them; a copy (:func:`_filled_copy`) otherwise.

    The attribute is emptied first, since a resize needs every view of the mapping gone, and set back to the
    unmoved mapping if the resize fails; the caller sets the result. The rows kept are the level's size, or all the
    array's where :meth:`Level.copy_rows` has already taken a larger size from its source (rows beyond the size are
    zero, so either keeps every filled row).
    """
    value = getattr(level, name)
    rows, shape = value.shape[0], value.shape[1:]
    kept = min(level.size, rows)
    m = _mapping_of(value)
    if m is None or capacity < rows or not _moves_whole_huge_pages():
        return _filled_copy(value, kept, capacity)
    setattr(level, name, np.zeros((0, *shape), np.float32))
    del value
    length = _length(capacity * math.prod(shape) * 4)
    try:
        m.resize(length)
    except BufferError:  # a view of the weights is held elsewhere: the mapping cannot move
        setattr(level, name, _view(m, rows, shape))
        return _filled_copy(getattr(level, name), kept, capacity)
    except BaseException:  # e.g. no address space left: the mapping is as it was
        setattr(level, name, _view(m, rows, shape))
        raise
    _advise(m, length)
    return _view(m, capacity, shape)


class Scored(NamedTuple):
    """A candidate scored exactly. A named tuple, not a frozen dataclass: a search makes several, and a tuple is
    made in a third of the time."""

    row: int
    resonance: float
    gain: float
    score: float
    passed: bool
    shift: Shift = (0, 0)  # the translation (relative to the searched frame) it was scored at
    partial: Partial | None = None  # set when it passed as a partial match (see ``partial``)


class Search(NamedTuple):
    winner: Scored | None
    ranked: tuple[Scored, ...]


class Level:
    """Storage and search of one level."""

    def __init__(self, shape: tuple[int, int], capacity: int = 8) -> None:
        self.shape = shape
        self.size = 0
        # Search with :meth:`search_exhaustive` instead (same results; for benchmarks and tests).
        self.exhaustive = False
        self.weights = _mapped_zeros(capacity, shape)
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
        # Search bounds: per-block prototype sums and the MTOs as padded arrays.
        self.blocks = np.zeros((capacity, *kernels.block_shape(shape)), np.float64)
        self.obj_types = np.zeros((capacity, 0), np.int64)
        self.obj_x = np.zeros((capacity, 0), np.float64)
        self.obj_y = np.zeros((capacity, 0), np.float64)
        self.obj_act = np.zeros((capacity, 0), np.float64)
        self.obj_count = np.zeros(capacity, np.int64)

    # -- storage ---------------------------------------------------------------------------

    def __deepcopy__(self, memo: dict[int, object]) -> Level:
        # As deepcopy would copy it, but each per-category array through `_filled_copy`: the copy's spare capacity
        # stays untouched zero pages (as the original's does), not resident memory.
        out = object.__new__(type(self))
        memo[id(self)] = out
        for name, value in vars(self).items():
            setattr(out, name, _filled_copy(value, self.size) if name in _ROW_ARRAYS else _copy.deepcopy(value, memo))
        return out

    def _grow(self) -> None:
        self._resize(max(8, 2 * self.weights.shape[0]))

    def reserve(self, n: int) -> None:
        """Room for ``n`` categories: the capacity that adding them one by one would leave (doubling), reached at
        once, so loading a state does not copy its rows again at every doubling."""
        cap = self.weights.shape[0]
        while cap < n:
            cap = max(8, 2 * cap)
        if cap != self.weights.shape[0]:
            self._resize(cap)

    def _resize(self, cap: int) -> None:
        for name in _ROW_ARRAYS:
            setattr(self, name, _grown(self, name, cap))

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
        mto = self.mtos[row]
        e = len(mto)
        if e > self.obj_types.shape[1]:
            wide = max(e, 2 * self.obj_types.shape[1])
            for name in ("obj_types", "obj_x", "obj_y", "obj_act"):
                old = getattr(self, name)
                wider = np.zeros((old.shape[0], wide), old.dtype)
                wider[:, : old.shape[1]] = old
                setattr(self, name, wider)
        self.obj_count[row] = e
        self.obj_types[row, :e] = mto.types
        self.obj_x[row, :e] = mto.poses[:, 0]
        self.obj_y[row, :e] = mto.poses[:, 1]
        self.obj_act[row, :e] = mto.activity

    def _refresh_weights(self, row: int) -> None:
        # The norm is the sum of the block sums: every weight is a multiple of 2**-24 (``quantize``), so both are
        # exact and equal to the prototype's own sum in any order of addition (one pass over the prototype, not two).
        w = self.weights[row]
        kernels.block_sums(w, (0, w.shape[0], 0, w.shape[1]), self.blocks[row])
        self.norms[row] = float(self.blocks[row].sum())

    def add(self, cid: int, grid: npt.NDArray[np.float32], mto: MTO, parent: int,
            sequence: tuple[int, ...] | None, count: int = 1) -> int:
        """Append a category whose prototype copies ``grid`` (fast learning, eq. 3)."""
        if self.size == self.weights.shape[0]:
            self._grow()
        self.weights[self.size] = grid
        return self.add_written(cid, mto, parent, sequence, count)

    def add_written(self, cid: int, mto: MTO, parent: int, sequence: tuple[int, ...] | None, count: int = 1) -> int:
        """Append a category whose prototype is already written in the first free row of :attr:`weights`: a loader
        writes the rows :meth:`reserve` made room for, all at once, then appends their categories in order (until it
        has, the rows past the size are not all zero, so nothing else may use the level meanwhile)."""
        if self.size == self.weights.shape[0]:
            raise ValueError("no free row for the category: reserve room for it first")
        row = self.size
        self._refresh_weights(row)
        self.size += 1
        self.ids.append(cid)
        self.counts.append(count)
        self.parents.append(parent)
        self.children.append([])
        self.mtos.append(mto)
        self.sequences.append(sequence)
        self._refresh_types(row)
        return row

    def copy_rows(self, src: Level, rows: Iterable[int]) -> None:
        """Make this level equal to ``src``, which differs from it only in categories ``rows`` (changed or added).

        Per-category arrays and lists are copied for those rows only; an array whose capacity ``src`` grew is grown
        here first (:func:`_grown`), one whose type or object columns ``src`` widened is copied by all its filled
        rows, and every other attribute whole (a dict of type columns, the size, an attribute this method does not
        know), so the two end up equal attribute for attribute. Nothing of ``src`` is written; nothing of it is
        shared but immutable values.
        """
        picked = sorted(set(rows))
        if picked and (picked[0] < 0 or picked[-1] >= src.size):
            raise ValueError(f"rows {picked} are not categories of the source level (size {src.size})")
        for name, value in vars(src).items():
            if name in _ROW_ARRAYS:
                mine = getattr(self, name)
                if mine.shape[0] < value.shape[0] and mine.shape[1:] == value.shape[1:] and mine.dtype == value.dtype:
                    # ``src`` grew its capacity: the rows it kept are equal here, so grow this array too (mapped
                    # weights in place) and copy the picked rows, among which are all the rows it added.
                    del mine
                    setattr(self, name, _grown(self, name, value.shape[0]))
                    mine = getattr(self, name)
                if mine.shape != value.shape or mine.dtype != value.dtype:
                    setattr(self, name, _filled_copy(value, src.size))
                else:
                    for r in picked:
                        mine[r] = value[r]
            elif name in _ROW_LISTS:
                mine = getattr(self, name)
                del mine[src.size:]
                for r in picked:
                    item = value[r]
                    if name == "mtos":
                        item = MTO(item.types.copy(), item.poses.copy(), item.activity.copy())
                    elif name == "children":
                        item = list(item)
                    if r < len(mine):
                        mine[r] = item
                    else:
                        mine.append(item)
                if len(mine) != src.size:
                    raise ValueError(f"level {name}: rows {len(mine)} .. {src.size - 1} are missing from the change")
            elif isinstance(value, int | bool | tuple | str):
                setattr(self, name, value)
            elif name != "type_cols" or getattr(self, name) != value:
                setattr(self, name, _copy.deepcopy(value))

    def set_mto(self, row: int, mto: MTO) -> None:
        self.mtos[row] = mto
        self._refresh_types(row)

    def learn(self, row: int, grid: npt.NDArray[np.float32], objects: Objects, cfg: LevelConfig,
              offered: tuple[int, ...] | None, partial: Partial | None = None) -> None:
        """Move category ``row`` toward the input by the level's law and the MTO rule.

        After a ``partial`` match only what was seen is learned: the left-out cells keep their weights, the
        unpaired input object is not offered to the MTO and the unpaired stored entry keeps its activity.
        """
        # eq. (2) (proportional): beta * I + (1 - beta) * W; eq. (1) (fuzzy): beta * min(I, W) + (1 - beta) * W;
        # in float64, quantised and clipped to [0, 1] (one compiled pass, see ``kernels.learned_weights``).
        new = kernels.learned_weights(self.weights[row], grid, cfg.beta, cfg.law != "proportional")
        seen_objects = objects
        if partial is not None:
            r0, r1, c0, c1 = partial.region
            new[r0:r1, c0:c1][partial.mask] = self.weights[row, r0:r1, c0:c1][partial.mask]
        self.weights[row] = new
        if partial is not None and partial.lone_input:
            keep = np.setdiff1d(np.arange(len(objects)), np.array(partial.lone_input, np.intp))
            seen_objects = Objects(objects.types[keep], objects.poses[keep])
        self._refresh_weights(row)
        self.counts[row] += 1
        before = self.mtos[row]
        mto, where = learn_mto(before, seen_objects, cfg.beta, cfg.d_max)
        if partial is not None:
            if partial.lone_stored:
                lone = np.array(partial.lone_stored, np.intp)
                mto.activity[lone] = before.activity[lone]
            if partial.lone_input:
                # ``where`` indexes the objects learned; map it back to the input's objects (-1: left out).
                full = np.full(len(objects), -1, np.intp)
                full[keep] = where
                where = full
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

        Returns exactly what :meth:`search_exhaustive` returns, reading less. Every candidate first
        gets an upper bound of its adapted resonance m' from block sums (|I ^ W| <= sum over blocks
        of min(|I|_b, |W|_b)) and from object distances (:func:`kernels.object_bounds`), neither of
        which reads a prototype cell or runs an assignment. Candidates are then taken in the order
        of that bound: a candidate's cells are read only while its bound can still change the
        outcome or the reported ranking, and its objects are assigned only while the bound with its
        exact m still can. The bounds are >= the exact values (see the kernels; a 1e-9 slack absorbs
        last-bit differences), so every skipped candidate is one the exhaustive search ranks below
        the reported ones; ties are broken by row as there.

        With a ``window``, the ``window.candidates`` candidates to align are found the same way, by the
        bound of the exhaustive search's selection key, and are aligned and scored exactly.
        """
        if self.exhaustive:
            return self.search_exhaustive(rows, grid, box, norm, objects, cfg, choice, choice_alpha, window)
        idx = np.arange(self.size, dtype=np.intp) if rows is None else rows
        if idx.size == 0:
            return Search(None, ())
        return _Bounded(self, idx, grid, box, norm, objects, cfg, choice, choice_alpha).run(window)

    def search_exhaustive(self, rows: npt.NDArray[np.intp] | None, grid: npt.NDArray[np.float32], box: Box,
                          norm: float, objects: Objects, cfg: LevelConfig, choice: str, choice_alpha: float,
                          window: Window | None = None) -> Search:
        """The reference search: the resonance of every candidate; assignments bounded by type counts.

        Kept to check :meth:`search` against and to time it beside (``artgrid bench core``).
        Resonance is computed for all candidates at once. The RAS needs an assignment per
        candidate, so it runs lazily: a bound on r from the vectorised mtoc1 (the other three
        checks taken at their best) bounds m', and candidates whose bound cannot change the
        outcome or the reported ranking are never assigned.

        With a ``window``, the ``window.candidates`` best candidates by that bound (by the choice value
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
            for k in np.lexsort((idx, -first))[:window.candidates].tolist():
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
        kinds, counts = objects.type_counts()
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


def search_bounds_reference(lv: Level, idx: npt.NDArray[np.intp], grid: npt.NDArray[np.float32], box: Box,
                            norm: float, objects: Objects, cfg: LevelConfig
                            ) -> tuple[npt.NDArray[np.float64], ...]:
    """The numpy form of the bounds a bounded search starts from (``kernels.search_bounds`` computes them in one
    pass, bit for bit): |I ^ W| bounded by block sums, |W|, m bounded, mtoc1, the RAS gain bound ``limit r`` and
    the m' bound, per candidate."""
    rows64 = idx.astype(np.int64, copy=False)
    top = kernels.block_bounds(lv.blocks, rows64, kernels.block_sums(grid, box), box)
    norms = lv.norms[idx]
    m_top = top / (norm + norms - top)
    v, limit = cfg.ras_weights, cfg.ras_limit
    if len(objects):
        checks = kernels.object_bounds(lv, rows64, objects.types, objects.poses, cfg.d_min, cfg.d_max,
                                       objects.type_counts())
        share = checks[:, 0]
        r_top = v[0] * (2.0 * share - 1.0)
        for i, vi in enumerate(v[1:], start=1):
            r_top = r_top + (vi * (2.0 * checks[:, i] - 1.0) if vi >= 0 else abs(vi))
        return top, norms, m_top, share, limit * r_top, m_top + limit * r_top * (1.0 - m_top) + 1e-9
    return top, norms, m_top, np.zeros(idx.size), np.zeros(idx.size), m_top.copy()


_UNBOUNDED = 2.0  # above any m' (m' <= 1): "evaluate exactly"
# Empty operands of ``kernels.score_run`` (no candidate read or moved yet).
_NO_ROWS = np.zeros(0, np.int64)
_NO_KNOWN = np.zeros((0, 2), np.float64)
_NO_SHIFTS = np.zeros((0, 2), np.int64)


class _Bounded:
    """One bounded search of a level's candidates ``idx`` (see :meth:`Level.search`)."""

    def __init__(self, lv: Level, idx: npt.NDArray[np.intp], grid: npt.NDArray[np.float32], box: Box, norm: float,
                 objects: Objects, cfg: LevelConfig, choice: str, choice_alpha: float) -> None:
        self.lv, self.idx, self.grid, self.box, self.norm = lv, idx, grid, box, norm
        self.objects, self.cfg, self.choice, self.choice_alpha = objects, cfg, choice, choice_alpha
        self.rows64 = idx.astype(np.int64, copy=False)
        self.runs = kernels.spans(grid, box)  # the input's nonzero runs: all |I ^ W| reads only these cells
        checks = None
        if len(objects):
            checks = kernels.object_bounds(lv, self.rows64, objects.types, objects.poses, cfg.d_min, cfg.d_max,
                                            objects.type_counts())
        # The numpy form is ``search_bounds_reference``.
        got = kernels.search_bounds(lv.blocks, lv.norms, self.rows64, grid, box, norm, checks, cfg.ras_weights,
                                    cfg.ras_limit)
        self.top, self.norms, self.m_top = got[0], got[1], got[2]
        self.norm_list: list[float] = self.norms.tolist()
        self.row_list: list[int] = idx.tolist()
        self.share = np.zeros(idx.size) if checks is None else checks[:, 0]
        self.gain_arr = got[3]
        self.gain_top: list[float] = got[3].tolist()
        self.bound = got[4]
        self.known: dict[int, tuple[float, float, float]] = {}  # k -> (|I ^ W|, m, bound of m' with that m)
        self.shifts: dict[int, Shift] = {}

    def resonance(self, k: int) -> tuple[float, float, float]:
        """Exact |I ^ W| and m of candidate ``k`` (at shift (0, 0) unless aligned), and m' bounded with it."""
        got = self.known.get(k)
        if got is None:
            got = self._remember(k, kernels.intersect_span(self.lv.weights[self.row_list[k]], self.grid, self.runs))
        return got

    def _remember(self, k: int, inter: float) -> tuple[float, float, float]:
        """Keep candidate ``k``'s exact |I ^ W| at (0, 0), its m and m' bounded with it; returns them."""
        mk = inter / (self.norm + self.norm_list[k] - inter)
        got = (inter, mk, mk + self.gain_top[k] * (1.0 - mk) + 1e-9 if len(self.objects) else mk)
        self.known[k] = got
        return got

    def exact(self, k: int, mk: float) -> Scored:
        cfg = self.cfg
        shift = self.shifts.get(k, (0, 0))
        if len(self.objects):
            seen = self.objects.shifted(*shift) if k in self.shifts else self.objects
            row = self.row_list[k]
            checks = mtoc_compiled(seen, self.lv.mtos[row], cfg.d_min, cfg.d_max, float(self.share[k]),
                                   float(self.lv.act_total[row]))
            gain, score = adapted(mk, checks, cfg.ras_weights, cfg.ras_limit)
        else:
            gain, score = 0.0, mk
        return Scored(self.row_list[k], mk, gain, score, score >= cfg.vigilance, shift)

    def align(self, window: Window) -> None:
        """Align the candidates the exhaustive search aligns: its ``window.candidates`` best by its key ``first``.

        ``first`` is the choice value (fuzzy) or m' bounded by type counts, both at shift (0, 0);
        they are made exact in the order of their block-sum bounds until no further one can enter.
        An aligned candidate is then scored exactly (its m at its shift is not bounded by the blocks).
        """
        cfg, lv = self.cfg, self.lv
        limit = cfg.ras_limit
        r_type = np.zeros(self.idx.size)
        if self.choice == "fuzzy":
            first_top = self.top / (self.choice_alpha + self.norms)
        elif len(self.objects):
            # The exhaustive search's numpy form (``Level._type_bounds`` and its RAS terms), compiled.
            keys = kernels.type_keys(kernels.type_bounds(lv, self.rows64, self.objects.type_counts()),
                                     self.m_top, cfg.ras_weights, limit)
            r_type, first_top = keys[0], keys[1]
        else:
            first_top = self.m_top + limit * r_type * (1.0 - self.m_top) + 1e-9
        # The choice and the compass searches in one compiled call: read at (0, 0) in the order of ``first_top``,
        # keep the best by the exact key until no further one can enter (the exhaustive search's choice), align those.
        read, picked = align_candidates(lv.weights, self.rows64, first_top, r_type, self.norms,
                                        self.choice == "fuzzy", self.choice_alpha, limit, self.grid, self.box,
                                        self.runs, self.norm, window)
        for k, inter in read.tolist():
            self._remember(int(k), inter)
        for k, dx, dy, inter, kept in picked.tolist():
            kk = int(k)
            mk = inter / (kept + self.norm_list[kk] - inter)
            self.known[kk] = (inter, mk, _UNBOUNDED)
            self.bound[kk] = _UNBOUNDED
            if dx != 0 or dy != 0:
                self.shifts[kk] = (int(dx), int(dy))

    def run(self, window: Window | None) -> Search:
        if window is not None:
            self.align(window)
        if self.choice == "fuzzy":
            return self._fuzzy()
        if COMPILED_RUN and _mto.CACHE_PAIRS and _mto.PAIR_BY_TYPE:
            return self.run_compiled()
        return self.run_python()

    def run_compiled(self) -> Search:
        """:meth:`run_python` in one compiled call (``kernels.score_run``): the same candidates reported, with the
        same floats (candidates of equal bound are taken in candidate order, not by row, which reports the same
        ones; see the kernel). A candidate whose per-type pairing is ambiguous is scored here with the general
        assignment and the loop goes on from it. Against the Python loop, 1.08-1.10x for a whole recognize or learn
        at 100 and 1000 Ga2 categories (in turn on the same inputs, one process).

        The pairs the assignments found are kept on the input as :func:`~service.artgrid.ras.mtoc_compiled` keeps
        them (later steps of the event pair it with the reported candidates again: the partial match, learning),
        for the first reported candidate and for the others whose moved input already exists; moving the input
        only to keep them costs more than pairing again where it is needed.
        """
        lv, cfg, objects = self.lv, self.cfg, self.objects
        n = self.idx.size
        if self.known:
            known_k = np.fromiter(self.known, np.int64, len(self.known))
            known = np.array([(inter, mk if tight == _UNBOUNDED else -1.0)
                              for inter, mk, tight in self.known.values()], np.float64)
        else:
            known_k, known = _NO_ROWS, _NO_KNOWN
        if self.shifts:
            shift_k = np.fromiter(self.shifts, np.int64, len(self.shifts))
            shifts = np.array(list(self.shifts.values()), np.int64)
        else:
            shift_k, shifts = _NO_ROWS, _NO_SHIFTS
        given = np.zeros(4)
        order = np.empty(n, np.int64)
        best = np.empty((N_REPORTED, 4))
        paired = np.empty((N_REPORTED, len(objects), 2), np.int64)
        near = np.empty((N_REPORTED, len(objects)))
        state = np.zeros(1 + N_REPORTED, np.int64)
        start = 0
        while True:
            start = kernels.score_run(lv.weights, self.rows64, self.bound, self.gain_arr, self.norms, self.grid,
                                      self.runs, self.norm, known_k, known, objects.types, objects.poses, shift_k,
                                      shifts, self.share, lv, cfg.d_min, cfg.d_max, cfg.ras_weights, cfg.ras_limit,
                                      start, given, order, best, paired, near, state)
            if start < 0:
                break
            k = int(order[start])
            row = self.row_list[k]
            seen = objects.shifted(*self.shifts[k]) if k in self.shifts else objects
            checks = mtoc_compiled(seen, lv.mtos[row], cfg.d_min, cfg.d_max, float(self.share[k]),
                                   float(lv.act_total[row]))
            given[:] = (1.0, *checks[1:])
        ranked: list[Scored] = []
        vigilance = cfg.vigilance
        for q, (kf, mk, gain, score) in enumerate(best[: int(state[0])].tolist()):
            k = int(kf)
            row = self.row_list[k]
            shift = self.shifts.get(k, (0, 0))
            got = int(state[1 + q])
            if got >= 0 and len(objects):
                moved: Objects | None = objects
                if shift != (0, 0):
                    moved = objects.shifted(*shift) if q == 0 else objects.kept_shift(*shift)
                mto = lv.mtos[row]
                if moved is not None and _mto.kept_pairs(moved, mto) is None:
                    _mto.keep_pairs(moved, mto, (paired[q, :got, 0].copy(), paired[q, :got, 1].copy(),
                                                 near[q, :got].copy()))
            ranked.append(Scored(row, mk, gain, score, score >= vigilance, shift))
        first = ranked[0]
        return Search(first if first.passed else None, tuple(ranked))

    def run_python(self) -> Search:
        """The score-mode search, step by step (the reference :meth:`run_compiled` is checked against)."""
        best: list[Scored] = []
        for k in np.lexsort((self.idx, -self.bound)).tolist():
            full = len(best) == N_REPORTED
            if full and self.bound[k] < best[-1].score:
                break
            _, mk, tighter = self.resonance(k)
            if full and tighter < best[-1].score:
                continue
            best.append(self.exact(k, mk))
            best.sort(key=lambda c: (-c.score, c.row))
            del best[N_REPORTED:]
        first = best[0]
        return Search(first if first.passed else None, tuple(best))

    def _fuzzy(self) -> Search:
        """The Fuzzy ART choice order T = |I ^ W| / (alpha + |W|), made exact lazily.

        A queue holds each candidate under its T bounded by the block sums; a candidate's cells are
        read when it reaches the head, and it goes back under its exact T. A candidate at the head
        with its exact T is the next in the exhaustive order (ties by row, as there). Past the
        reported places, a candidate whose m' bound is below vigilance can neither be reported nor
        pass, so it is dropped unread.
        """
        vigilance = self.cfg.vigilance
        key_top = (self.top / (self.choice_alpha + self.norms)).tolist()
        heap: list[tuple[float, int, int, bool]] = []
        for k in range(self.idx.size):
            if k in self.known:
                inter = self.known[k][0]
                heap.append((-(inter / (self.choice_alpha + self.norm_list[k])), self.row_list[k], k, True))
            else:
                heap.append((-key_top[k], self.row_list[k], k, False))
        heapq.heapify(heap)
        ranked: list[Scored] = []
        winner: Scored | None = None
        pos = 0
        while heap:
            _, row, k, is_exact = heapq.heappop(heap)
            if not is_exact:
                if pos >= N_REPORTED:
                    if winner is not None:
                        break
                    if self.bound[k] < vigilance:
                        continue
                inter = self.resonance(k)[0]
                heapq.heappush(heap, (-(inter / (self.choice_alpha + self.norm_list[k])), row, k, True))
                continue
            _, mk, tighter = self.resonance(k)
            report = pos < N_REPORTED
            hunt = winner is None and tighter >= vigilance
            pos += 1
            if not (report or hunt):
                if winner is not None:
                    break
                continue
            s = self.exact(k, mk)
            if report:
                ranked.append(s)
            if winner is None and s.passed:
                winner = s
        return Search(winner, tuple(ranked))
