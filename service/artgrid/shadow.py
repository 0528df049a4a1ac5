"""Shadow transform (paper eq. 4-5): a soft halo around a structure's contours.

A zero cell at L1 distance ``d`` (``1 <= d < l_max``) from the nonzero cells takes the largest
``I_src * b(d)`` over those source cells, with ``b(d) = alpha / d**k``; nonzero cells keep their
value. Because ``b`` falls with ``d``, this equals the maximum over ``d`` of ``b(d)`` times the grey
dilation of the grid by the L1 ball of radius ``d``; the ball of radius ``d`` is the ``d``-fold
Minkowski sum of the 3 x 3 cross, so ``l_max - 1`` small dilations do the whole transform
(one compiled pass, ``kernels.shadow``, for all levels at once).

The design fixes the transform as this single pass from the original structure (the paper's
"I <- I^1" re-initialisation would otherwise let the halo feed on itself).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from . import kernels
from .quantize import quantize

__all__ = ["shadow_levels", "shadow_transform", "shadow_transforms"]

def shadow_transform(
    grid: npt.ArrayLike, alpha: float, lmax: int, k: int = 1
) -> npt.NDArray[np.float32]:
    """Return the shadowed copy of ``grid`` (float32, same shape).

    Parameters
    ----------
    grid : array_like, shape (m, n)
        Activities in [0, 1].
    alpha : float
        Shadow intensity in [0, 1].
    lmax : int
        Cells with ``1 <= d < lmax`` receive shadow; ``lmax <= 1`` returns the grid unchanged.
    k : {1, 2}
        Linear or quadratic fall-off.

    Returns
    -------
    numpy.ndarray
        The transformed grid, values quantised to multiples of 2**-24 (see ``quantize``).

    Examples
    --------
    >>> g = np.zeros((1, 5), np.float32); g[0, 0] = 1.0
    >>> shadow_transform(g, alpha=0.8, lmax=3).astype(np.float64).round(3).tolist()
    [[1.0, 0.8, 0.4, 0.0, 0.0]]
    """
    return shadow_transforms(grid, [(alpha, lmax, k)])[0][0]


def shadow_transforms(
    grid: npt.ArrayLike, specs: Sequence[tuple[float, int, int]]
) -> list[tuple[npt.NDArray[np.float32], tuple[int, int, int, int]]]:
    """Shadowed copies of ``grid`` for several ``(alpha, lmax, k)`` at once.

    The levels of a network shadow the same input with the same structuring element, so the
    dilations are computed once, up to the largest ``lmax``, and shared; each copy equals
    :func:`shadow_transform` with its own parameters, bit for bit. With each copy comes a window
    ``(r0, r1, c0, c1)`` outside which it is zero.
    """
    src = _checked(grid, specs)
    if src.size and not (np.isfinite(src).all() and float(src.min()) >= 0.0 and float(src.max()) <= 1.0):
        raise ValueError("grid activities must be finite and lie in [0, 1]")
    box = kernels.nonzero_box(src)
    if box is None:
        whole = (0, src.shape[0], 0, src.shape[1])
        return [(quantize(src), whole) for _ in specs]
    full, _, window = _transforms(src, specs, box)
    return [(full[s], window) for s in range(len(specs))]


def shadow_levels(
    grid: npt.NDArray[np.float32], specs: Sequence[tuple[float, int, int]], box: tuple[int, int, int, int]
) -> list[tuple[npt.NDArray[np.float32], tuple[int, int, int, int] | None, float]]:
    """:func:`shadow_transforms` of a grid whose nonzero cells have the bounding box ``box``, each copy with its own
    support box and its sum |I| (float64, exact), from the same compiled pass. The grid's activities must already
    be checked finite and in [0, 1] (the network's inputs are); they are not checked again here."""
    src = _checked(grid, specs)
    full, stats, _ = _transforms(src, specs, box)
    out: list[tuple[npt.NDArray[np.float32], tuple[int, int, int, int] | None, float]] = []
    for s, row in enumerate(stats.tolist()):
        support = None if row[0] < 0 else (int(row[0]), int(row[1]), int(row[2]), int(row[3]))
        out.append((full[s], support, row[4]))
    return out


def _checked(grid: npt.ArrayLike, specs: Sequence[tuple[float, int, int]]) -> npt.NDArray[np.float32]:
    src = np.asarray(grid, dtype=np.float32)
    if src.ndim != 2:
        raise ValueError(f"grid must be 2-D, got shape {src.shape}")
    for alpha, _, k in specs:
        if k not in (1, 2):
            raise ValueError(f"k must be 1 or 2, got {k!r}")
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha must lie in [0, 1], got {alpha!r}")
    return src


def _transforms(src: npt.NDArray[np.float32], specs: Sequence[tuple[float, int, int]], box: tuple[int, int, int, int]
                ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64], tuple[int, int, int, int]]:
    """The transforms (levels, m, n), their support boxes and sums (see ``kernels.shadow_into``) and the window."""
    coeffs = _coefficients(tuple((float(alpha), int(lmax), int(k)) for alpha, lmax, k in specs))
    # The halo reaches at most lmax - 1 cells beyond the support, so work on that window only.
    reach = coeffs.shape[1] - 1
    r0, r1 = max(0, box[0] - reach), min(src.shape[0], box[1] + reach)
    c0, c1 = max(0, box[2] - reach), min(src.shape[1], box[3] + reach)
    window = np.ascontiguousarray(src[r0:r1, c0:c1])
    full = np.zeros((len(specs), *src.shape), np.float32)
    stats = kernels.shadow_into(window, coeffs, (r0, c0), full)
    return full, stats, (r0, r1, c0, c1)


@functools.lru_cache(maxsize=64)
def _coefficients(specs: tuple[tuple[float, int, int], ...]) -> npt.NDArray[np.float32]:
    """b(d) per level as float32 (the factor the halo is multiplied by), 0 from its l_max on, for d up to the
    largest l_max - 1. Made once per set of levels (a network's levels keep theirs): building it took about 8 us of
    each input's 0.2 ms preparation. Only the compiled pass reads it."""
    reach = max(0, max(lmax for _, lmax, _ in specs) - 1)
    coeffs = np.zeros((len(specs), reach + 1), np.float32)
    for s, (alpha, lmax, k) in enumerate(specs):
        for d in range(1, lmax):
            coeffs[s, d] = np.float32(alpha / d**k)
    return coeffs
