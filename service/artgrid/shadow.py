"""Shadow transform (paper eq. 4-5): a soft halo around a structure's contours.

A zero cell at L1 distance ``d`` (``1 <= d < l_max``) from the nonzero cells takes the largest
``I_src * b(d)`` over those source cells, with ``b(d) = alpha / d**k``; nonzero cells keep their
value. Because ``b`` falls with ``d``, this equals the maximum over ``d`` of ``b(d)`` times the grey
dilation of the grid by the L1 ball of radius ``d``; the ball of radius ``d`` is the ``d``-fold
Minkowski sum of the 3 x 3 cross, so ``l_max - 1`` small dilations do the whole transform.

The design fixes the transform as this single pass from the original structure (the paper's
"I <- I^1" re-initialisation would otherwise let the halo feed on itself).
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from .quantize import quantize

__all__ = ["shadow_transform"]

_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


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
    src = np.asarray(grid, dtype=np.float32)
    if src.ndim != 2:
        raise ValueError(f"grid must be 2-D, got shape {src.shape}")
    if k not in (1, 2):
        raise ValueError(f"k must be 1 or 2, got {k!r}")
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must lie in [0, 1], got {alpha!r}")
    rows = np.flatnonzero(src.any(axis=1))
    if rows.size == 0 or lmax <= 1:
        return quantize(src)
    cols = np.flatnonzero(src.any(axis=0))
    # The halo reaches at most lmax - 1 cells beyond the support, so work on that window only.
    reach = int(lmax) - 1
    r0, r1 = max(0, int(rows[0]) - reach), min(src.shape[0], int(rows[-1]) + 1 + reach)
    c0, c1 = max(0, int(cols[0]) - reach), min(src.shape[1], int(cols[-1]) + 1 + reach)
    full = np.zeros_like(src)
    full[r0:r1, c0:c1] = _window(np.ascontiguousarray(src[r0:r1, c0:c1]), alpha, int(lmax), k)
    return quantize(full)


def _window(src: npt.NDArray[np.float32], alpha: float, lmax: int, k: int) -> npt.NDArray[np.float32]:
    halo = np.zeros_like(src)
    dilated: npt.NDArray[np.float32] = src
    for d in range(1, int(lmax)):
        # Border value 0: content never leaks in from beyond the grid edge.
        dilated = np.asarray(
            cv2.dilate(dilated, _CROSS, borderType=cv2.BORDER_CONSTANT, borderValue=0), np.float32
        )
        np.maximum(halo, np.float32(alpha / d**k) * dilated, out=halo)
    return np.where(src != 0, src, halo).astype(np.float32, copy=False)
