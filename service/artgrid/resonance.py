"""Resonance (paper eq. 6): m = |I ^ W| / |I v W| with ^ = min, v = max and the L1 norm.

Since |I v W| = |I| + |W| - |I ^ W| and |I ^ W| vanishes off the input's support, the network only
needs |I ^ W| on the bounding box of the input's support, for all categories of a level at once,
plus the |W| it keeps per category. With activities quantised to 2**-24 (see ``quantize``) this
is exact, not an approximation.

:func:`kernel` is the one place the formula is written: :func:`resonance`, the levels' search
(``Level.search``) and the cluster-centre selection (``ccs``) all call it with their (|I ^ W|, |I|, |W|).
"""

from __future__ import annotations

from typing import Any, overload

import numpy as np
import numpy.typing as npt

from . import kernels

__all__ = ["Box", "intersections", "kernel", "resonance", "support_box"]

# Categories per block when summing |I ^ W|: keeps the temporary small enough to stay in cache.
_BLOCK = 64

Box = tuple[int, int, int, int]


@overload
def kernel(inter: float, norm_input: float, norm_weights: float) -> float: ...
@overload
def kernel(
    inter: npt.NDArray[np.float64], norm_input: float | npt.NDArray[np.float64], norm_weights: npt.ArrayLike
) -> npt.NDArray[np.float64]: ...
@overload
def kernel(
    inter: npt.ArrayLike, norm_input: float | npt.NDArray[np.float64], norm_weights: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]: ...


def kernel(inter: Any, norm_input: Any, norm_weights: Any) -> Any:
    """m = |I ^ W| / (|I| + |W| - |I ^ W|): plain floats give a float, arrays broadcast; two empty grids give 1.

    The scalar case stays plain arithmetic: the alignment search calls it once per shift it tries.

    Examples
    --------
    >>> kernel(np.array([1.0, 0.0, 0.0]), 2.0, np.array([3.0, 1.0, 0.0])).tolist()   # 1/(2+3-1); disjoint; input only
    [0.25, 0.0, 0.0]
    >>> kernel(0.0, 0.0, 0.0)
    1.0
    """
    if isinstance(inter, float) and isinstance(norm_input, float) and isinstance(norm_weights, float):
        union = norm_input + norm_weights - inter
        return inter / union if union > 0 else 1.0
    both = np.asarray(inter, dtype=np.float64)
    either = np.asarray(norm_input, dtype=np.float64) + np.asarray(norm_weights, dtype=np.float64) - both
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(either > 0, both / np.where(either > 0, either, 1.0), 1.0)


def support_box(grid: npt.NDArray[np.float32]) -> Box | None:
    """Return ``(r0, r1, c0, c1)``, the bounding box of the nonzero cells, or None if there are none."""
    if grid.dtype == np.float32 and grid.ndim == 2:
        return kernels.nonzero_box(grid)
    rows = np.flatnonzero(grid.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(grid.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def intersections(
    weights: npt.NDArray[np.float32],
    rows: npt.NDArray[np.intp] | None,
    grid: npt.NDArray[np.float32],
    box: Box,
) -> npt.NDArray[np.float64]:
    """|I ^ W_j| for the categories ``rows`` of a (K, m, n) weight array (all K when None).

    Only the box of the input's support is read; the grid must be zero outside it.
    """
    r0, r1, c0, c1 = box
    patch = grid[r0:r1, c0:c1]
    count = weights.shape[0] if rows is None else rows.shape[0]
    out = np.empty(count, dtype=np.float64)
    buf = np.empty((min(_BLOCK, max(count, 1)), r1 - r0, c1 - c0), dtype=np.float32)
    for start in range(0, count, _BLOCK):
        stop = min(start + _BLOCK, count)
        block = weights[start:stop, r0:r1, c0:c1] if rows is None else weights[rows[start:stop], r0:r1, c0:c1]
        tmp = buf[: stop - start]
        np.minimum(block, patch, out=tmp)
        # One contiguous axis reduces faster than two; the sum is exact either way.
        out[start:stop] = tmp.reshape(stop - start, -1).sum(axis=1, dtype=np.float64)
    return out


def resonance(grid: npt.ArrayLike, weights: npt.ArrayLike) -> float | npt.NDArray[np.float64]:
    """Resonance of ``grid`` with one prototype (2-D) or a stack of them (3-D, one per row).

    Two empty grids are identical and resonate with 1.

    Parameters
    ----------
    grid : array_like, shape (m, n)
        Input activities in [0, 1].
    weights : array_like, shape (m, n) or (K, m, n)
        Prototype(s) in [0, 1].

    Returns
    -------
    float or numpy.ndarray
        m in [0, 1]; an array of K values for a stack.

    Examples
    --------
    >>> a = np.array([[1.0, 0.5, 0.0]]); w = np.array([[0.5, 0.5, 0.5]])
    >>> resonance(a, w)   # (0.5 + 0.5 + 0) / (1 + 0.5 + 0.5)
    0.5
    """
    inp = np.asarray(grid, dtype=np.float64)
    stack = np.asarray(weights, dtype=np.float64)
    if inp.ndim != 2:
        raise ValueError(f"grid must be 2-D, got shape {inp.shape}")
    single = stack.ndim == 2
    if single:
        stack = stack[None]
    if stack.ndim != 3 or stack.shape[1:] != inp.shape:
        raise ValueError(f"weights must have shape {inp.shape} or (K, *{inp.shape}), got {stack.shape}")
    m = kernel(np.minimum(stack, inp).sum(axis=(1, 2)), inp.sum(), stack.sum(axis=(1, 2)))
    return float(m[0]) if single else m
