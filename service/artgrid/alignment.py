"""Alignment search: the whole-cell translation of an input that maximises its resonance with one prototype.

Centroid registration is only the first guess: leaving out one block of a structure, or adding one, moves the
objects' centroid by several units, and the registered input no longer lies on its own family's prototype.
The network therefore searches, for the few candidates of a level that matter (the best by the cheap bound at
the centroid guess, see ``Level.search``), the shift ``(dx, dy)`` within a window of ``+-align_window`` units
around that guess that maximises the resonance m = |I ^ W| / (|I| + |W| - |I ^ W|), and scores, learns and
reports that candidate at its shift.

The search is a coarse-to-fine compass search on the exact resonance: from the start shift, move to the best
of the four axis neighbours at distance 4 as long as that improves m, then the same at distance 1. Every value
it compares is the exact |I ^ W| (a sum of multiples of 2**-24, see ``quantize``), so the chosen shift is
the same on every machine and a log replay gives the same memory array for array; ties keep the current
shift, neighbours are tried in a fixed order (up, left, right, down), so the first of equal maxima wins.

Measured on 244 same-family pairs of a perturbed set (45 inputs, 5 families, ``p_drop = p_add = 0.2``, Ga1
and Ga2 shadows, window +-12), against the exhaustive search over all 625 shifts (41 ms per pair):

- compass search 4 -> 1 (chosen): the exhaustive optimum in 95 % of the pairs, m short of it by 0.0002 on
  average (0.008 at worst), about a third less time than the same search over all eight neighbours;
- eight neighbours 4 -> 1: the optimum in 100 % of the pairs, 23.5 evaluations (~0.18 ms); steps 4 -> 2 -> 1
  the same optimum with 29.5 evaluations, 6 -> 3 -> 1 missed 1 pair. It was the first choice, but at 1000 Ga2
  categories (`artgrid bench core`) the search then made align recognize cost 2-3x centroid;
- a coarse stage on 4 x 4 block sums (exact in float64) before the exact climb: the same shifts, but slower
  than the compiled exact sums it meant to save;
- cross-correlation of the shadowed grids by ``cv2.matchTemplate`` (0.27 ms; 0.12 ms at half resolution) to
  propose a shift, then the exact climb: 99.6 % of the optima with 10 more evaluations, slower in total, and
  its float32 products could rank near-ties differently on another machine, so it was rejected;
- no search (the centroid alone): the optimum in 13.5 % of the pairs, m short of it by 0.066 on average
  (0.24 at worst), which is what split families into extra Ga1 categories.

A shift that moves part of the input beyond the grid drops that part, exactly as ``shift_grid`` does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from . import kernels
from .kernels import intersect_at
from .resonance import Box, kernel

__all__ = ["Shift", "Window", "align_candidates", "best_shift", "best_shift_compiled", "window_around"]

Shift = tuple[int, int]  # (dx, dy) in whole cells
# Step lengths of the pattern search, coarse to fine (see the module docstring for the measurements).
STEPS = (4, 1)
# The four axis neighbours (a compass search): half the evaluations of all eight, see the module docstring.
_NEIGHBOURS = ((0, -1), (-1, 0), (1, 0), (0, 1))
_STEPS_ARRAY = np.array(STEPS, np.int64)
_NEIGHBOURS_ARRAY = np.array(_NEIGHBOURS, np.int64).reshape(-1, 2)


@dataclass(frozen=True)
class Window:
    """Allowed shifts relative to the frame searched: ``x0 <= dx <= x1`` and ``y0 <= dy <= y1``.

    ``candidates`` is how many of a level's candidates are aligned (the best by the cheap bound).
    """

    x0: int
    x1: int
    y0: int
    y1: int
    candidates: int = 3

    def __contains__(self, shift: object) -> bool:
        if not isinstance(shift, tuple) or len(shift) != 2:
            return False
        dx, dy = shift
        return bool(self.x0 <= dx <= self.x1 and self.y0 <= dy <= self.y1)


def window_around(radius: int, start: Shift = (0, 0), candidates: int = 3) -> Window:
    """The window of total shifts ``[-radius, radius]`` per axis, relative to a frame already moved by ``start``.

    Examples
    --------
    >>> window_around(12, (3, -2))
    Window(x0=-15, x1=9, y0=-10, y1=14, candidates=3)
    """
    return Window(-radius - start[0], radius - start[0], -radius - start[1], radius - start[1], candidates)


def best_shift(
    weight: npt.NDArray[np.float32], weight_norm: float, grid: npt.NDArray[np.float32], box: Box, norm: float,
    window: Window, start: Shift = (0, 0),
) -> tuple[Shift, float, float]:
    """The shift of ``grid`` within ``window`` that maximises its resonance with the prototype ``weight``.

    Parameters
    ----------
    weight : ndarray, shape (m, n)
        The prototype.
    weight_norm : float
        Its |W|.
    grid : ndarray, shape (m, n)
        The (shadowed) input, zero outside ``box``.
    box : (r0, r1, c0, c1)
        The support box of ``grid``.
    norm : float
        |I| of ``grid``.
    window : Window
        The allowed shifts; ``start`` must lie in it.
    start : (dx, dy)
        Where the search begins.

    Returns
    -------
    shift, intersection, norm
        The chosen ``(dx, dy)``, |I ^ W| there and |I| of the shifted input (smaller than ``norm`` only if
        part of it left the grid).

    Examples
    --------
    >>> from service.artgrid import shadow_transform
    >>> from service.artgrid.resonance import support_box
    >>> b = np.zeros((16, 16), np.float32); b[7:9, 8:10] = 1.0
    >>> w = shadow_transform(b, 0.5, 4)  # a 2 x 2 block with its halo
    >>> g = shadow_transform(np.roll(b, (-2, -3), axis=(0, 1)), 0.5, 4)  # the same, 2 up and 3 left
    >>> norm = float(g.sum(dtype=np.float64))
    >>> shift, inter, kept = best_shift(w, norm, g, support_box(g), norm, window_around(4))
    >>> shift, inter == kept == norm
    ((3, 2), True)
    """
    if start not in window:
        raise ValueError(f"start shift {start} lies outside the window {window}")
    rows, cols = grid.shape
    r0, r1, c0, c1 = box
    h, w = r1 - r0, c1 - c0
    patch = grid[r0:r1, c0:c1]
    # The prototype over every place the patch can reach, zero beyond the grid: off-grid input meets nothing.
    top, left = r0 + window.y0, c0 + window.x0
    sub = np.zeros((h + window.y1 - window.y0, w + window.x1 - window.x0), np.float32)
    sr0, sr1 = max(0, top), min(rows, r1 + window.y1)
    sc0, sc1 = max(0, left), min(cols, c1 + window.x1)
    if sr0 < sr1 and sc0 < sc1:
        sub[sr0 - top:sr1 - top, sc0 - left:sc1 - left] = weight[sr0:sr1, sc0:sc1]
    inside = r0 + window.y0 >= 0 and r1 + window.y1 <= rows and c0 + window.x0 >= 0 and c1 + window.x1 <= cols
    seen: dict[Shift, tuple[float, float, float]] = {}

    def measure(shift: Shift) -> tuple[float, float, float]:
        got = seen.get(shift)
        if got is None:
            dx, dy = shift
            y, x = dy - window.y0, dx - window.x0
            inter = intersect_at(sub, grid, box, y, x)
            kept = norm if inside else _kept(patch, r0 + dy, c0 + dx, rows, cols)
            got = (kernel(inter, kept, weight_norm) if kept > 0 else 0.0, inter, kept)
            seen[shift] = got
        return got

    here = start
    best = measure(here)
    for step in STEPS:
        while True:
            move = None
            for a, b in _NEIGHBOURS:
                cand = (here[0] + a * step, here[1] + b * step)
                if cand in window:
                    got = measure(cand)
                    if got[0] > best[0]:
                        move, best = cand, got
            if move is None:
                break
            here = move
    return here, best[1], best[2]


def _kept(patch: npt.NDArray[np.float32], r: int, c: int, rows: int, cols: int) -> float:
    """|I| of the part of ``patch`` placed with its corner at (r, c) that stays on the grid."""
    h, w = patch.shape
    pr0, pr1 = max(0, -r), min(h, rows - r)
    pc0, pc1 = max(0, -c), min(w, cols - c)
    if pr0 >= pr1 or pc0 >= pc1:
        return 0.0
    return float(patch[pr0:pr1, pc0:pc1].sum(dtype=np.float64))


def best_shift_compiled(
    weight: npt.NDArray[np.float32], weight_norm: float, grid: npt.NDArray[np.float32], box: Box,
    runs: npt.NDArray[np.int64], norm: float, window: Window, start_inter: float = -1.0,
) -> tuple[Shift, float, float]:
    """:func:`best_shift` from (0, 0) in one compiled call: the same shift and the same exact sums.

    ``runs`` are the input's nonzero runs (:func:`~service.artgrid.kernels.spans` of ``grid`` over ``box``);
    the sums read only those cells, and the prototype directly (no padded copy). ``start_inter``, when
    known, is |I ^ W| at (0, 0) and saves that evaluation. The network's bounded search uses this; the
    exhaustive reference search keeps :func:`best_shift`, and the tests check that both agree.
    """
    inside = _from_origin(grid, box, window)
    return kernels.compass(weight, weight_norm, grid, runs, norm, (window.x0, window.x1, window.y0, window.y1),
                           (0, 0), start_inter, inside, _STEPS_ARRAY, _NEIGHBOURS_ARRAY)


def _from_origin(grid: npt.NDArray[np.float32], box: Box, window: Window) -> bool:
    """Check that a compiled search may start at (0, 0) of ``window``; returns whether every shift of the window
    keeps all of ``box`` on the grid."""
    if (0, 0) not in window:
        raise ValueError(f"start shift (0, 0) lies outside the window {window}")
    rows, cols = grid.shape
    r0, r1, c0, c1 = box
    return r0 + window.y0 >= 0 and r1 + window.y1 <= rows and c0 + window.x0 >= 0 and c1 + window.x1 <= cols


def align_candidates(
    weights: npt.NDArray[np.float32], rows: npt.NDArray[np.int64], first_top: npt.NDArray[np.float64],
    r_type: npt.NDArray[np.float64], norms: npt.NDArray[np.float64], fuzzy: bool, alpha: float, limit: float,
    grid: npt.NDArray[np.float32], box: Box, runs: npt.NDArray[np.int64], norm: float, window: Window,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The ``window.candidates`` best of a level's candidates by the alignment's key, each aligned by
    :func:`best_shift_compiled` (one compiled call: :func:`~service.artgrid.kernels.align_pick`, where the choice is
    described).

    Returns the candidates read at (0, 0), rows ``(k, |I ^ W|)``, and the aligned ones, rows
    ``(k, dx, dy, |I ^ W|, |I| kept)``, best key first (``k`` indexes ``rows``).
    """
    inside = _from_origin(grid, box, window)
    return kernels.align_pick(weights, rows, first_top, r_type, norms, fuzzy, alpha, limit, grid, runs, norm,
                              window.candidates, (window.x0, window.x1, window.y0, window.y1), inside, _STEPS_ARRAY,
                              _NEIGHBOURS_ARRAY)
