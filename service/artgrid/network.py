"""The ARTgrid network: a two-level (Ga1 -> Ga2) ART memory of 2-D spatial structures.

One input event runs: validation and copy -> registration (optional) -> per level shadow
transform -> resonance of all candidates -> alignment of the best few (``registration="align"``) ->
RAS -> vigilance test in ranking order -> learning or creation. Ga1 searches all its categories,
Ga2 only the children of the Ga1 category that resonated; an input that no Ga1 category accepts
founds a new Ga1 category and a new Ga2 child, one that Ga1 accepts but no child does founds a new
Ga2 child.

Decisions where the paper and design are silent:

- Category ids come from one counter across both levels, in creation order.
- An all-zero grid is rejected (its resonance is 0 / 0). Registration uses whole-cell shifts.
- After a learn event that created a category, that level's result is the new category with
  resonance 1, gain 0, score 1 (it copies the input) and ``passed=False``; ``recognized`` is False.
- In recognize mode Ga2 is only searched when a Ga1 category passed, mirroring learn (which would
  found a new Ga1 category otherwise).
- Flat mode keeps no Ga1 level; its ``ga1`` result is empty (category None, not passed) and
  ``recognized`` means ``ga2.passed``.
- Ga1 categories keep an MTO too (the paper gives both levels a RAS); assembly sequences are kept
  by Ga2 categories only.
- An empty ``sequence`` counts as none offered.
- Alignment (``registration="align"``, see ``alignment``): Ga1's best three candidates by the cheap bound
  are each scored at their own shift within ``align_window`` of the centroid guess (in flat mode, Ga2's);
  stopping at the first that passes made the choice depend on which came first (ARI of Ga1 1.0 -> 0.89
  on perturbed sets of 45 inputs, 3 runs). Ga2 scores the children in the Ga1 winner's frame, the one
  frame all of a family's children were learned in; only when its best child matches there as a partial
  match (a block unpaired, see ``partial``) is that child aligned, keeping the total within the window.
  The reported children are also scored as partial matches (one block missing and/or one extra), each
  keeping its better score. Measured with the robustness runs of ``artgrid experiment paper`` (10 runs
  of 22/45/73/111 inputs, align, clean / perturbed both-level score, Ga2 perturbed / clean):

  - the best child always aligned (the earlier rule): clean 99.1 / 99.8 / 97.1 / 96.4 %, 0.9 points below
    centroid registration (97.3 %) at 111 inputs, as each child learned at its own shift and the choice
    among siblings depended on which one was aligned; perturbed 100 / 98.4 / 97.8 / 95.2 %, 1.29x at 45;
  - no child aligned: clean 100 / 99.8 / 97.3 / 97.1 %, perturbed 100 / 98.7 / 98.2 / 95.3 %, but at 45
    inputs Ga2 made 1.32x its clean count (a member with a block missing shifts Ga1's frame and misses
    its own child), as did aligning the best child only when none passed (clean 111: 96.5 %);
  - the best child aligned only when it matches partially (chosen): clean as with no child aligned,
    perturbed 100 / 98.4 / 98.2 / 94.7 %, Ga2 0.86 / 1.29 / 0.91 / 1.23x its clean counts.

- Commitment (``align_policy`` 2, the default; 1 is the choice by score alone, kept for memories learned with it):
  Ga2 takes, among its passing reported children, the one with the highest score plus ``COMMITMENT * (1 - 1 / n)``,
  ``n`` the times it was learned (see :func:`committed`). A prototype averaged over many members resonates with
  each of them less than a sibling founded later as the copy of one member does: at 111 perturbed inputs 55 of the
  59 misses of policy 1 (10 runs) were members whose test pass chose such a sibling, most by 0.01-0.05 in score.
  Measured at 111 perturbed inputs (10 runs, both-level score; policy 1: 94.7 %): a margin of 0.02 / 0.03 / 0.045 /
  0.05 / 0.06 / 0.07 / 0.08 gave 95.8 / 96.1 / 96.7 / 96.9 / 97.0 / 97.0 / 96.7 % (0.06 chosen); ``margin *
  log(n)`` 0.01 / 0.015 / 0.02: 96.0 / 96.7 / 97.0 %; ``margin * (1 - (1 - beta2) ** (n - 1))`` 0.06 / 0.1: 96.2 /
  96.6 %; a tolerance instead of a margin (among children within ``tol`` of the best, the one learned most often,
  or the oldest) 0.005-0.05: 95.2-96.6 %; a child that passes in full preferred over one that passes only as a
  partial match: 92.8 % (within 0.03: 94.3 %).

  A winner
  learns at its shift; a new Ga1 category copies the input at the centroid guess, a new Ga2 child at its
  parent's shift. The result's ``offset`` is the centroid offset plus the shift of the reported Ga2 category (the Ga1
  winner's when no Ga2 category won), so ``mto``, ``assembly`` and their poses minus ``offset`` land
  on the observed objects.
"""

from __future__ import annotations

import copy as _copy
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Literal, NamedTuple

import numpy as np
import numpy.typing as npt

from . import kernels
from .alignment import Shift, Window, window_around
from .config import ARTgridConfig, LevelConfig
from .inputs import InputObjects, as_grid, as_objects, as_sequence
from .kernels import nonzero_box
from .level import N_ALIGNED, N_ALIGNED_CHILDREN, Level, Scored, Search
from .mto import MTO, MTOEntry, Objects, moved_by
from .partial import Partial, partial_match
from .ras import adapted, mtoc_compiled
from .registration import centroid_shift, register, shift_grid
from .resonance import Box, support_box
from .results import ARTgridResult, Candidate, CategoryView, LevelResult
from .shadow import shadow_levels

__all__ = ["ARTgrid", "committed"]

STATE_FORMAT = "artgrid-state/1"
_FAST_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))
#: Largest preference (in score) of ``align_policy >= 2`` for a Ga2 child learned many times over a newer
#: sibling (see :func:`committed` and the module docstring).
COMMITMENT = 0.06


class _Prepared:
    """An input after validation and registration, with one shadowed grid per level.

    ``frame(number, shift)`` is that level's grid, box, norm and objects moved by a further ``shift``
    (the alignment's), cached per shift.
    """

    def __init__(self, net: ARTgrid, grid: npt.ArrayLike, objects: InputObjects) -> None:
        cfg = net.config
        fast = _registered(grid, objects, cfg.shape) if cfg.registration != "none" else None
        if fast is not None:
            raw, objs, offset, support = fast
            if support is None:
                raise ValueError(
                    "registration moved the whole grid off the workspace: the objects' centroid is "
                    "far from the grid's activity"
                )
        elif cfg.registration != "none":
            raw = as_grid(grid, cfg.shape)
            objs = as_objects(objects)
            raw, objs, offset = register(raw, objs)
            support = nonzero_box(raw)
            if support is None:
                raise ValueError(
                    "registration moved the whole grid off the workspace: the objects' centroid is "
                    "far from the grid's activity"
                )
        else:
            raw = as_grid(grid, cfg.shape)
            objs = as_objects(objects)
            offset = (0.0, 0.0)
            support = nonzero_box(raw)
            assert support is not None  # ``as_grid`` rejects a grid without activity
        self.objects: Objects = objs
        self.offset = offset
        self.window = cfg.align_window if cfg.registration == "align" else 0
        self.levels: dict[int, tuple[npt.NDArray[np.float32], Any, float]] = {}
        numbers = [n for n, _ in ((1, cfg.ga1), (2, cfg.ga2)) if not (n == 1 and cfg.flat)]
        specs = [(lc.shadow_alpha, lc.shadow_lmax, lc.shadow_k) for lc in (cfg.ga1 if n == 1 else cfg.ga2
                                                                            for n in numbers)]
        # One set of dilations serves both levels (same input, same structuring element); the pass also gives each
        # level's support box and |I|.
        for number, level in zip(numbers, shadow_levels(raw, specs, support), strict=True):
            self.levels[number] = level
        self._moved: dict[tuple[int, Shift], _Frame] = {}
        self._partials: dict[tuple[int, Shift], Partial | None] = {}  # Ga2 row, shift -> its partial match

    def frame(self, number: int, shift: Shift = (0, 0)) -> _Frame:
        key = (number, shift)
        got = self._moved.get(key)
        if got is None:
            grid, box, norm = self.levels[number]
            objs = self.objects
            if shift != (0, 0):
                moved = None if box is None else (box[0] + shift[1], box[1] + shift[1], box[2] + shift[0],
                                                  box[3] + shift[0])
                grid = shift_grid(grid, shift[0], shift[1], box)
                if moved is not None and moved[0] >= 0 and moved[2] >= 0 and moved[1] <= grid.shape[0] \
                        and moved[3] <= grid.shape[1]:
                    # Nothing left the grid: the support moved whole and its sum is the same sum (exact, see
                    # ``quantize``: it does not depend on the order of addition).
                    box = moved
                else:
                    box = support_box(grid)
                    norm = float(grid.sum(dtype=np.float64))
                objs = objs.shifted(*shift)
            got = _Frame(grid, box, norm, objs, shift)
            self._moved[key] = got
        return got

    def partial(self, lv: Level, row: int, f: _Frame, d_max: float) -> Partial | None:
        """The partial match of ``f`` with ``lv``'s category ``row`` (see ``partial``), computed once per frame."""
        key = (row, f.shift)
        if key not in self._partials:
            got = None
            if f.box is not None:
                got = partial_match(lv.weights[row], float(lv.norms[row]), f.grid, f.box, f.norm, f.objects,
                                    lv.mtos[row], d_max)
            self._partials[key] = got
        return self._partials[key]

    def search_window(self, start: Shift, candidates: int = N_ALIGNED) -> Window | None:
        """Shifts the alignment may add to ``start``, keeping the total within the window; None: no search."""
        return window_around(self.window, start, candidates) if self.window > 0 else None

    def total_offset(self, shift: Shift) -> tuple[float, float]:
        return (self.offset[0] + shift[0], self.offset[1] + shift[1])


def _registered(grid: npt.ArrayLike, objects: InputObjects, shape: tuple[int, int]
                ) -> tuple[npt.NDArray[np.float32], Objects, tuple[float, float], Box | None] | None:
    """What ``as_grid``, ``as_objects``, ``register`` and ``nonzero_box`` give a float array of ``shape`` with
    objects, the grid quantised straight into its registered place (one copy, its support box from the same
    pass); None (the caller takes those steps, which name any problem in their order) for another input, an
    invalid one, or one without objects."""
    if not (isinstance(grid, np.ndarray) and grid.dtype in _FAST_DTYPES and grid.shape == shape):
        return None
    try:
        objs = as_objects(objects)
    except ValueError:
        return None
    if not len(objs):
        return None
    try:
        dx, dy = centroid_shift(objs, shape)
    except ValueError:
        return None
    got = kernels.checked_quantize_shifted(grid, dx, dy)
    if got is None:
        return None
    # ``objs`` was made above and nothing else holds it: moved in place, it is what ``objs.shifted(dx, dy)`` would
    # give (the same additions) without a second copy.
    np.add(objs.poses, moved_by(dx, dy), out=objs.poses)
    return got[0], objs, (float(dx), float(dy)), got[1]


class _Frame(NamedTuple):
    grid: npt.NDArray[np.float32]
    box: Any
    norm: float
    objects: Objects
    shift: Shift


def _plus(a: Shift, b: Shift) -> Shift:
    return (a[0] + b[0], a[1] + b[1])


class ARTgrid:
    """Two-level ARTgrid memory (paper Section 4, with the design's fixes).

    Parameters
    ----------
    config : ARTgridConfig, optional
        Network parameters; the defaults are the paper's.

    Examples
    --------
    >>> cfg = ARTgridConfig(shape=(20, 20))
    >>> net = ARTgrid(cfg)
    >>> g = np.zeros((20, 20)); g[6:14, 4:10] = 1.0
    >>> first = net.learn(g, [(100, 7.0, 10.0, 0.0)], sequence=[0])
    >>> first.ga1.created, first.ga2.created, net.n_ga1, net.n_ga2
    (True, True, 1, 1)
    >>> again = net.recognize(g, [(100, 7.0, 10.0, 0.0)])
    >>> again.recognized, again.ga2.category, again.ga2.resonance, again.sequence
    (True, 1, 1.0, (0,))
    >>> other = np.zeros((20, 20)); other[9:11, 0:20] = 1.0
    >>> net.recognize(other).recognized
    False
    """

    def __init__(self, config: ARTgridConfig | None = None) -> None:
        if config is None:
            config = ARTgridConfig()
        if not isinstance(config, ARTgridConfig):
            raise ValueError(f"config must be an ARTgridConfig, got {type(config).__name__}")
        self._config = config
        self._ga1 = Level(config.shape)
        self._ga2 = Level(config.shape)
        self._next_id = 0
        self._n_events = 0
        self._where: dict[int, tuple[int, int]] = {}  # id -> (level, row)

    # -- properties ------------------------------------------------------------------------

    @property
    def config(self) -> ARTgridConfig:
        """The network's parameters (immutable)."""
        return self._config

    @property
    def n_ga1(self) -> int:
        """Number of Ga1 categories (0 in flat mode)."""
        return self._ga1.size

    @property
    def n_ga2(self) -> int:
        """Number of Ga2 categories."""
        return self._ga2.size

    @property
    def n_events(self) -> int:
        """Number of learn events so far."""
        return self._n_events

    # -- learning and recognition ----------------------------------------------------------

    def learn(
        self, grid: npt.ArrayLike, objects: InputObjects = (), sequence: Sequence[int] | None = None
    ) -> ARTgridResult:
        """Classify the input and learn from it.

        Parameters
        ----------
        grid : array_like, shape ``config.shape``
            Activities in [0, 1], at least one nonzero.
        objects : InputObjects
            ``(type_id, x, y, rotation)`` tuples (:data:`~service.artgrid.inputs.ObjectTuple`), or objects with
            attributes ``type``, ``x``, ``y``, ``rotation`` (:class:`~service.artgrid.inputs.Posed`), in workspace
            units (cell (i, j) covers x in [j, j+1), y in [i, i+1)).
        sequence : sequence of int, optional
            Assembly order as indices into ``objects``. A new Ga2 category stores it; an existing
            one without a sequence adopts it.

        Returns
        -------
        ARTgridResult
        """
        prep = _Prepared(self, grid, objects)
        offered = as_sequence(sequence, len(prep.objects))
        cfg = self._config
        row1: int | None = None
        ga1_res = _empty(cfg.ga1)
        ga1_cands: tuple[Candidate, ...] = ()
        # Both searches run before anything changes, so a failing event leaves the memory as it
        # was (the Ga2 search depends only on the Ga1 winner's children, which learning keeps).
        s1, s2, base2 = self._search(prep)
        if s1 is not None:
            ga1_cands = self._candidates(self._ga1, s1)
            if s1.winner is not None:
                row1 = s1.winner.row
                f1 = prep.frame(1, s1.winner.shift)
                self._ga1.learn(row1, f1.grid, f1.objects, cfg.ga1, None)
                ga1_res = self._level_result(self._ga1, s1.winner, cfg.ga1)
            else:
                f1 = prep.frame(1)
                row1 = self._ga1.add(self._new_id(1), f1.grid, MTO.from_objects(f1.objects), -1, None)
                ga1_res = _created(self._ga1.ids[row1], cfg.ga1)
        ga2_cands = self._candidates(self._ga2, s2)
        if s2.winner is not None:
            row2 = s2.winner.row
            f2 = prep.frame(2, _plus(base2.shift, s2.winner.shift))
            self._ga2.learn(row2, f2.grid, f2.objects, cfg.ga2, offered, s2.winner.partial)
            ga2_res = self._level_result(self._ga2, s2.winner, cfg.ga2)
        else:
            # A new Ga2 child copies the input in its parent's frame (where the Ga1 category resonated).
            f2 = base2
            parent = -1 if row1 is None else row1
            row2 = self._ga2.add(self._new_id(2), f2.grid, MTO.from_objects(f2.objects), parent, offered)
            if row1 is not None:
                self._ga1.children[row1].append(row2)
            ga2_res = _created(self._ga2.ids[row2], cfg.ga2)
        self._n_events += 1
        return self._result(ga1_res, ga2_res, ga1_cands, ga2_cands, row2, prep.total_offset(f2.shift))

    def recognize(self, grid: npt.ArrayLike, objects: InputObjects = ()) -> ARTgridResult:
        """Classify the input without learning (beta = 0): nothing is created or changed.

        A level's ``category`` is None when no candidate passes its vigilance; ``resonance``,
        ``gain`` and ``score`` then describe the best candidate.
        """
        prep = _Prepared(self, grid, objects)
        cfg = self._config
        ga1_res = _empty(cfg.ga1)
        ga1_cands: tuple[Candidate, ...] = ()
        s1, s2, base2 = self._search(prep)
        if s1 is not None:
            ga1_cands = self._candidates(self._ga1, s1)
            ga1_res = self._probe_result(self._ga1, s1, cfg.ga1)
        ga2_res = self._probe_result(self._ga2, s2, cfg.ga2)
        row2, shift = None, base2.shift
        if s2.winner is not None:
            row2, shift = s2.winner.row, _plus(shift, s2.winner.shift)
        return self._result(ga1_res, ga2_res, ga1_cands, self._candidates(self._ga2, s2), row2,
                            prep.total_offset(shift))

    def _search(self, prep: _Prepared) -> tuple[Search | None, Search, _Frame]:
        """Search Ga1 (None in flat mode), then Ga2; also the frame Ga2 was searched in.

        Ga2 is searched among the Ga1 winner's children from the Ga1 winner's shift (flat: all categories
        from the centroid guess); without a Ga1 winner it is not searched.
        """
        cfg = self._config
        if cfg.flat:
            f2 = prep.frame(2)
            s2 = self._ga2.search(None, f2.grid, f2.box, f2.norm, f2.objects, cfg.ga2, cfg.choice,
                                  cfg.choice_alpha, prep.search_window(f2.shift))
            return None, self._partial(prep, s2, f2), f2
        f1 = prep.frame(1)
        s1 = self._ga1.search(None, f1.grid, f1.box, f1.norm, f1.objects, cfg.ga1, cfg.choice, cfg.choice_alpha,
                              prep.search_window(f1.shift))
        if s1.winner is None:
            return s1, Search(None, ()), prep.frame(2)
        f2 = prep.frame(2, s1.winner.shift)
        rows = np.asarray(self._ga1.children[s1.winner.row], dtype=np.intp)
        # Ga2 scores the children where Ga1 resonated (they were learned in that frame); only a best child that
        # matches there partially is aligned (a missing or extra block moves Ga1's frame, see the module docstring).
        s2 = self._ga2.search(rows, f2.grid, f2.box, f2.norm, f2.objects, cfg.ga2, cfg.choice, cfg.choice_alpha, None)
        s2 = self._partial(prep, self._align_partial(prep, s2, f2), f2)
        if cfg.align_policy >= 2 and prep.window > 0 and cfg.choice == "score":
            s2 = committed(s2, self._ga2.counts)
        return s1, s2, f2

    def _align_partial(self, prep: _Prepared, s2: Search, f2: _Frame) -> Search:
        """Ga2's search with its best child aligned if that child matches ``f2`` only partially.

        The aligned child keeps its shift only if it scores better there; the ranking is then redone as in
        :meth:`_partial`. Nothing changes without a window, without objects or without a partial match.
        """
        window = prep.search_window(f2.shift, N_ALIGNED_CHILDREN)
        if window is None or not s2.ranked or not len(prep.objects) or f2.box is None:
            return s2
        top = s2.ranked[0]
        if prep.partial(self._ga2, top.row, f2, self._config.ga2.d_max) is None:
            return s2
        cfg = self._config
        aligned = self._ga2.search(np.array([top.row], np.intp), f2.grid, f2.box, f2.norm, f2.objects, cfg.ga2,
                                   cfg.choice, cfg.choice_alpha, window)
        if not aligned.ranked or aligned.ranked[0].shift == (0, 0) or aligned.ranked[0].score <= top.score:
            return s2
        return self._rerank(s2, [aligned.ranked[0], *s2.ranked[1:]])

    def _rerank(self, s2: Search, scored: list[Scored]) -> Search:
        """``s2`` with its reported candidates rescored: ranked as the search ranks them, and its winner."""
        if self._config.choice == "fuzzy":
            # The search's winner may lie past the reported places; a reported one that now passes comes first.
            winner = next((s for s in scored if s.passed), s2.winner)
            return Search(winner, tuple(scored))
        ranked = sorted(scored, key=lambda c: (-c.score, c.row))
        return Search(ranked[0] if ranked[0].passed else None, tuple(ranked))

    def _partial(self, prep: _Prepared, s2: Search, f2: _Frame) -> Search:
        """Ga2's reported candidates scored as partial matches too (see ``partial``); each keeps the better score.

        Only with ``registration="align"`` and a window (``align_window=0`` stays centroid registration, array
        for array) and objects. A candidate whose partial score is higher is scored by it (and, if it wins, learns
        as a partial match); the ranking is re-sorted as the search sorts it (by score, ties by row) and the
        winner is its first if that passes (Fuzzy ART choice: the first passing one in the search's order).
        Scoring every reported candidate both ways, not only when none passes, keeps an input's choice the same
        whether its own category or a sibling was learned first.
        """
        cfg = self._config
        if not s2.ranked or prep.window == 0 or not len(prep.objects):
            return s2
        lc, lv = cfg.ga2, self._ga2
        scored: list[Scored] = []
        better = False
        for s in s2.ranked:
            f = prep.frame(2, _plus(f2.shift, s.shift))
            part = prep.partial(lv, s.row, f, lc.d_max)
            if part is not None:
                checks = mtoc_compiled(f.objects, lv.mtos[s.row], lc.d_min, lc.d_max, None, float(lv.act_total[s.row]))
                gain, score = adapted(part.resonance, checks, lc.ras_weights, lc.ras_limit)
                if score > s.score:
                    s = Scored(s.row, part.resonance, gain, score, score >= lc.vigilance, s.shift, part)
                    better = True
            scored.append(s)
        return self._rerank(s2, scored) if better else s2

    @property
    def exhaustive_search(self) -> bool:
        """Whether both levels use the exhaustive reference search instead of the bounded one.

        Both return the same results; the exhaustive search reads every candidate's prototype
        and is kept to check and benchmark the bounded one against. Not part of the state.
        """
        return self._ga1.exhaustive

    @exhaustive_search.setter
    def exhaustive_search(self, value: bool) -> None:
        self._ga1.exhaustive = self._ga2.exhaustive = bool(value)

    # -- inspection ------------------------------------------------------------------------

    def categories(self, level: int | None = None) -> list[CategoryView]:
        """Views of all categories (or of one level), in creation order."""
        if level not in (None, 1, 2):
            raise ValueError(f"level must be 1, 2 or None, got {level!r}")
        ids = sorted(cid for cid, (lv, _) in self._where.items() if level is None or lv == level)
        return [self.category(cid) for cid in ids]

    def category(self, id: int) -> CategoryView:
        """View of category ``id``; KeyError if there is none."""
        if isinstance(id, bool) or not isinstance(id, int | np.integer) or int(id) not in self._where:
            raise KeyError(id)
        number, row = self._where[int(id)]
        lv = self._ga1 if number == 1 else self._ga2
        if number == 1:
            parent = None
            children = tuple(self._ga2.ids[r] for r in self._ga1.children[row])
        else:
            parent = None if lv.parents[row] < 0 else self._ga1.ids[lv.parents[row]]
            children = ()
        level: Literal[1, 2] = 1 if number == 1 else 2
        return CategoryView(
            id=int(id), level=level, parent=parent, children=children, count=lv.counts[row],
            prototype=lv.weights[row].copy(), mto=lv.mtos[row].entries(), sequence=lv.sequences[row],
        )

    # -- state -----------------------------------------------------------------------------

    def state_dict(self, *, copy: bool = True) -> dict[str, Any]:
        """The whole memory as plain values.

        With ``copy=False`` the weight arrays are views of this network's own (every other array is new
        anyway): for a caller that encodes the state at once while nothing can change the network, such as a
        checkpoint read from a cell's front copy. At 1000 Ga2 categories of 200 x 200 the copies are 154 MB,
        0.08-0.48 s to make (warm or fresh memory), against 0.16-0.29 s to LZ4-encode the whole state.

        Arrays (numpy, fixed dtypes) are, for ``L`` in ``ga1``, ``ga2``: ``L.weights`` float32
        (K, m, n), ``L.ids`` int64 (K,), ``L.counts`` int64 (K,), ``L.parents`` int64 (K,) (row of
        the parent in ga1, -1 for none), ``L.mto_types`` int64 (E,), ``L.mto_poses`` float64 (E, 3)
        (x, y, rotation), ``L.mto_activity`` float64 (E,), ``L.mto_offsets`` int64 (K + 1,) (entries
        of row k are ``offsets[k]:offsets[k+1]``). Everything else is JSON-able: ``format``,
        ``config`` (nested dict), ``next_id``, ``n_events`` and ``L.sequences`` (list of lists or
        None). Children are implied by ``ga2.parents`` in creation order.
        """
        out: dict[str, Any] = {
            "format": STATE_FORMAT,
            "config": self._config.to_dict(),
            "next_id": self._next_id,
            "n_events": self._n_events,
        }
        for name, lv in (("ga1", self._ga1), ("ga2", self._ga2)):
            k = lv.size
            out[f"{name}.weights"] = lv.weights[:k].copy() if copy else lv.weights[:k]
            out[f"{name}.ids"] = np.array(lv.ids, np.int64)
            out[f"{name}.counts"] = np.array(lv.counts, np.int64)
            out[f"{name}.parents"] = np.array(lv.parents, np.int64)
            sizes = [len(mto) for mto in lv.mtos]
            out[f"{name}.mto_offsets"] = np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)]).astype(
                np.int64
            )
            out[f"{name}.mto_types"] = np.concatenate(
                [np.zeros(0, np.int64), *(m.types for m in lv.mtos)]).astype(np.int64)
            out[f"{name}.mto_poses"] = np.concatenate(
                [np.zeros((0, 3), np.float64), *(m.poses for m in lv.mtos)]).astype(np.float64)
            out[f"{name}.mto_activity"] = np.concatenate(
                [np.zeros(0, np.float64), *(m.activity for m in lv.mtos)]).astype(np.float64)
            out[f"{name}.sequences"] = [None if s is None else list(s) for s in lv.sequences]
        return out

    @classmethod
    def from_state(cls, state: Mapping[str, Any]) -> ARTgrid:
        """Rebuild a network from :meth:`state_dict` output; ValueError if it is inconsistent."""
        if not isinstance(state, Mapping):
            raise ValueError(f"state must be a mapping, got {type(state).__name__}")
        if state.get("format") != STATE_FORMAT:
            raise ValueError(f"state format must be {STATE_FORMAT!r}, got {state.get('format')!r}")
        try:
            config = ARTgridConfig.from_dict(state["config"])
            net = cls(config)
            ids_seen: set[int] = set()
            for number, name in ((1, "ga1"), (2, "ga2")):
                _load_level(net, number, name, state, ids_seen)
            next_id = _as_int(state["next_id"], "next_id")
            n_events = _as_int(state["n_events"], "n_events")
        except KeyError as exc:
            raise ValueError(f"state is missing key {exc.args[0]!r}") from None
        # Distinct, non-negative and as many as next_id, all below it: exactly 0 .. next_id - 1 (never build
        # range(next_id): it comes from the input).
        if len(ids_seen) != next_id or (ids_seen and max(ids_seen) >= next_id):
            raise ValueError(f"state category ids must be exactly 0 .. next_id - 1 (next_id is {next_id})")
        if config.flat and net._ga1.size:
            raise ValueError("state of a flat network must not contain Ga1 categories")
        for row, parent in enumerate(net._ga2.parents):
            if config.flat != (parent < 0):
                raise ValueError(f"ga2 row {row} has an invalid parent {parent}")
            if parent >= 0:
                if parent >= net._ga1.size:
                    raise ValueError(f"ga2 row {row} has parent row {parent} beyond ga1")
                net._ga1.children[parent].append(row)
        if any(not ch for ch in net._ga1.children):
            raise ValueError("every Ga1 category needs at least one Ga2 child")
        net._next_id = next_id
        net._n_events = n_events
        return net

    def copy(self) -> ARTgrid:
        """Deep copy (independent arrays)."""
        return _copy.deepcopy(self)

    @staticmethod
    def changed_by(result: ARTgridResult) -> tuple[int, ...]:
        """The categories a learn event changed: the ones its result names (Ga1's and Ga2's, learned or created).

        A learn event changes nothing else of the memory but the id counter and the event count.
        """
        return tuple(c for c in (result.ga1.category, result.ga2.category) if c is not None)

    def level_with(self, src: ARTgrid, categories: Iterable[int]) -> None:
        """Make this network equal to ``src``, which was equal to it and has since changed only ``categories``.

        ``categories`` is the union of :meth:`changed_by` over the learn events ``src`` took since (in any
        order, repeats allowed). Each level copies those categories' rows (and whatever grew, see
        :meth:`Level.copy_rows`), so this costs a few rows' copies however large the memory is, instead of
        the learn events again; afterwards every attribute of the two equals the other's, array for array.
        ``src`` is only read. ValueError (this network then half-changed: copy ``src`` whole instead) if an
        id is not one of ``src``'s categories or ``src`` added categories not among them.
        """
        if src._config != self._config:
            raise ValueError("level_with needs a copy of the same configuration")
        rows: dict[int, list[int]] = {1: [], 2: []}
        for cid in set(categories):
            where = src._where.get(cid)
            if where is None:
                raise ValueError(f"category {cid} is not in the source network")
            rows[where[0]].append(where[1])
            self._where[cid] = where
        self._ga1.copy_rows(src._ga1, rows[1])
        self._ga2.copy_rows(src._ga2, rows[2])
        if len(self._where) != len(src._where):
            raise ValueError("the source network has categories beyond the ones given")
        self._next_id = src._next_id
        self._n_events = src._n_events

    # -- internals -------------------------------------------------------------------------

    def _new_id(self, level: int) -> int:
        cid = self._next_id
        self._next_id += 1
        lv = self._ga1 if level == 1 else self._ga2
        self._where[cid] = (level, lv.size)
        return cid

    @staticmethod
    def _candidates(lv: Level, search: Search) -> tuple[Candidate, ...]:
        return tuple(
            Candidate(lv.ids[s.row], s.resonance, s.gain, s.score, s.passed) for s in search.ranked
        )

    @staticmethod
    def _level_result(lv: Level, s: Scored, cfg: LevelConfig) -> LevelResult:
        return LevelResult(lv.ids[s.row], s.resonance, s.gain, s.score, cfg.vigilance, False, True)

    def _probe_result(self, lv: Level, search: Search, cfg: LevelConfig) -> LevelResult:
        if search.winner is not None:
            return self._level_result(lv, search.winner, cfg)
        if search.ranked:
            best = search.ranked[0]
            return LevelResult(None, best.resonance, best.gain, best.score, cfg.vigilance, False, False)
        return _empty(cfg)

    def _result(self, ga1: LevelResult, ga2: LevelResult, c1: tuple[Candidate, ...],
                c2: tuple[Candidate, ...], row2: int | None, offset: tuple[float, float]
                ) -> ARTgridResult:
        mto: tuple[MTOEntry, ...] = ()
        sequence: tuple[int, ...] | None = None
        if row2 is not None:
            mto = self._ga2.mtos[row2].entries()
            sequence = self._ga2.sequences[row2]
        assembly = tuple(mto[i] for i in sequence) if sequence is not None else ()
        recognized = ga2.passed if self._config.flat else (ga1.passed and ga2.passed)
        return ARTgridResult(ga1, ga2, c1, c2, mto, sequence, assembly, offset, recognized)


def committed(search: Search, counts: Sequence[int], margin: float = COMMITMENT) -> Search:
    """``search`` with its winner chosen among its passing reported candidates by score plus commitment.

    A candidate learned ``n`` times counts ``margin * (1 - 1 / n)`` above its score (ties by row); the
    ranking and every score stay as they are, only the winner may change. Nothing changes without a winner.

    Examples
    --------
    >>> old, new = Scored(0, 0.8, 0.1, 0.85, True), Scored(1, 0.82, 0.1, 0.87, True)
    >>> committed(Search(new, (new, old)), [5, 1]).winner.row     # 0.85 + 0.048 against 0.87 + 0
    0
    >>> committed(Search(new, (new, old)), [1, 1]).winner.row     # no commitment on either side
    1
    """
    if search.winner is None:
        return search
    passing = [s for s in search.ranked if s.passed]
    pick = max(passing, key=lambda s: (s.score + margin * (1.0 - 1.0 / counts[s.row]), -s.row))
    return search if pick is search.winner else Search(pick, search.ranked)


def _empty(cfg: LevelConfig) -> LevelResult:
    return LevelResult(None, 0.0, 0.0, 0.0, cfg.vigilance, False, False)


def _created(cid: int, cfg: LevelConfig) -> LevelResult:
    return LevelResult(cid, 1.0, 0.0, 1.0, cfg.vigilance, True, False)


def _as_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or int(value) < 0:
        raise ValueError(f"state {name} must be a non-negative integer, got {value!r}")
    return int(value)


def _array(state: Mapping[str, Any], key: str, dtype: Any, ndim: int) -> npt.NDArray[Any]:
    """``state[key]`` as a ``dtype`` array, the state's own when it has that dtype: the loader only reads these
    arrays (it keeps copies and values, never them), and copying 1000 categories' weights cost about 80 ms."""
    arr = np.asarray(state[key])
    if arr.ndim != ndim:
        raise ValueError(f"state {key} must be {ndim}-D, got shape {arr.shape}")
    if arr.size and not np.can_cast(arr.dtype, dtype, casting="same_kind"):
        raise ValueError(f"state {key} must have dtype {np.dtype(dtype)}, got {arr.dtype}")
    return arr.astype(dtype, copy=False)


def _load_level(net: ARTgrid, number: int, name: str, state: Mapping[str, Any], ids_seen: set[int]) -> None:
    shape = net.config.shape
    weights = _array(state, f"{name}.weights", np.float32, 3)
    k = weights.shape[0]
    if weights.shape[1:] != shape:
        raise ValueError(f"state {name}.weights must have shape (K, {shape[0]}, {shape[1]}), got {weights.shape}")
    lv = net._ga1 if number == 1 else net._ga2
    lv.reserve(k)
    # The prototypes quantised straight into the rows they take, in the pass that checks their range (a NaN is out
    # of it): no temporaries and no second copy; the categories are appended below, over those rows.
    if not kernels.quantize_into(weights, lv.weights[lv.size : lv.size + k]):
        raise ValueError(f"state {name}.weights must lie in [0, 1]")
    ids = _array(state, f"{name}.ids", np.int64, 1)
    counts = _array(state, f"{name}.counts", np.int64, 1)
    parents = _array(state, f"{name}.parents", np.int64, 1)
    offsets = _array(state, f"{name}.mto_offsets", np.int64, 1)
    types = _array(state, f"{name}.mto_types", np.int64, 1)
    poses = _array(state, f"{name}.mto_poses", np.float64, 2)
    activity = _array(state, f"{name}.mto_activity", np.float64, 1)
    sequences = state[f"{name}.sequences"]
    if not isinstance(sequences, list | tuple):
        raise ValueError(f"state {name}.sequences must be a list")
    if not (ids.shape[0] == counts.shape[0] == parents.shape[0] == len(sequences) == k):
        raise ValueError(f"state {name}: per-category arrays disagree in length")
    e = types.shape[0]
    if offsets.shape[0] != k + 1 or offsets[0] != 0 or offsets[-1] != e or (np.diff(offsets) < 0).any():
        raise ValueError(f"state {name}.mto_offsets is inconsistent")
    if poses.shape != (e, 3) or activity.shape != (e,):
        raise ValueError(f"state {name}: MTO arrays disagree in shape")
    if not np.isfinite(poses).all() or not np.isfinite(activity).all():
        raise ValueError(f"state {name}: MTO values must be finite")
    if ((activity < 0) | (activity > 1)).any():
        raise ValueError(f"state {name}.mto_activity must lie in [0, 1]")
    if (counts < 1).any():
        raise ValueError(f"state {name}.counts must be >= 1")
    if number == 1 and (parents != -1).any():
        raise ValueError("state ga1.parents must all be -1")
    for row in range(k):
        cid = int(ids[row])
        if cid in ids_seen or cid < 0:
            raise ValueError(f"state {name}.ids has a duplicate or negative id {cid}")
        ids_seen.add(cid)
        lo, hi = int(offsets[row]), int(offsets[row + 1])
        mto = MTO(types[lo:hi].copy(), poses[lo:hi].copy(), activity[lo:hi].copy())
        raw_seq = sequences[row]
        seq: tuple[int, ...] | None = None
        if raw_seq is not None:
            if number == 1:
                raise ValueError("state ga1.sequences must all be None")
            seq = as_sequence(raw_seq, hi - lo)
            if seq is None:
                raise ValueError(f"state {name}.sequences[{row}] must not be empty")
        net._where[cid] = (number, lv.size)
        lv.add_written(cid, mto, int(parents[row]), seq, count=int(counts[row]))
