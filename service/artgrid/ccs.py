"""Cluster centre seeking (CCS): pick the most distinct inputs to present first (paper Section 5).

Greedy farthest-point selection on the dissimilarity 1 - m between inputs, with m the resonance of
their Ga1-level representations (registered and shadowed as the network would see them: centred on
their objects' centroid when the objects are given, else on the grid's activity; with
``registration="align"`` each pair at the shift within the window that maximises its resonance, the
network's alignment search). The first centre
is the input with the largest summed dissimilarity to all others; each next one maximises its
smallest dissimilarity to the centres chosen so far; ties go to the lower index. The experiments
present the centres first and the rest in random order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from .alignment import best_shift, window_around
from .config import ARTgridConfig
from .inputs import as_grid, as_objects
from .mto import Objects
from .registration import register
from .resonance import intersections, kernel, support_box
from .shadow import shadow_transform

__all__ = ["cluster_centres", "dissimilarity"]


def dissimilarity(grids: Sequence[npt.ArrayLike], config: ARTgridConfig | None = None,
                  objects: Sequence[Any] | None = None) -> npt.NDArray[np.float64]:
    """Pairwise 1 - m of the inputs' Ga1-level representations (symmetric, zero diagonal).

    ``objects``, when given, holds each input's objects (as ``ARTgrid.learn`` takes them), so that the inputs
    are registered exactly as the network registers them.
    """
    if isinstance(grids, np.ndarray) and grids.ndim == 3:
        grids = list(grids)
    if not isinstance(grids, Sequence) or len(grids) == 0:
        raise ValueError("grids must be a non-empty sequence of 2-D arrays")
    if config is None:
        config = ARTgridConfig(shape=np.asarray(grids[0]).shape)
    if objects is not None and len(objects) != len(grids):
        raise ValueError(f"objects must give one object list per grid: {len(objects)} lists for {len(grids)} grids")
    lc = config.ga1
    window = config.align_window if config.registration == "align" else 0
    stack = np.zeros((len(grids), *config.shape), np.float32)
    for k, g in enumerate(grids):
        try:
            grid = as_grid(g, config.shape)
        except ValueError as exc:
            raise ValueError(f"grids[{k}]: {exc}") from None
        try:
            objs = Objects.empty() if objects is None else as_objects(objects[k])
        except ValueError as exc:
            raise ValueError(f"objects[{k}]: {exc}") from None
        if config.registration != "none":
            grid = register(grid, objs)[0]
        stack[k] = shadow_transform(grid, lc.shadow_alpha, lc.shadow_lmax, lc.shadow_k)
    norms = stack.sum(axis=(1, 2), dtype=np.float64)
    n = len(grids)
    out = np.zeros((n, n), np.float64)
    for k in range(n):
        box = support_box(stack[k])
        if box is None:  # registration moved everything off the grid; treat as unlike all
            out[k, :] = out[:, k] = 1.0
            continue
        inter = intersections(stack, None, stack[k], box)
        out[k] = 1.0 - kernel(inter, norms[k], norms)
        if window:
            # Each pair once (the lower index's prototype, the higher one moved); mirrored below.
            around = window_around(window)
            for i in range(k):
                _, both, kept = best_shift(stack[i], float(norms[i]), stack[k], box, float(norms[k]), around)
                out[k, i] = 1.0 - (kernel(both, kept, float(norms[i])) if kept > 0 else 0.0)
    if window:
        out = np.tril(out) + np.tril(out, -1).T
    out = np.minimum(out, out.T)  # exact anyway; guards symmetry of the greedy ties
    np.fill_diagonal(out, 0.0)
    return out


def cluster_centres(grids: Sequence[npt.ArrayLike], fraction: float = 0.125,
                    config: ARTgridConfig | None = None, objects: Sequence[Any] | None = None) -> list[int]:
    """Indices of the CCS centres, in the order they should be presented.

    Parameters
    ----------
    grids : sequence of 2-D arrays
        The inputs (all of ``config.shape``; without a config, the first grid's shape).
    fraction : float
        Share of inputs chosen as centres, in (0, 1]; at least one is chosen
        (``round(fraction * len(grids))``, halves rounded up).
    config : ARTgridConfig, optional
        Supplies the Ga1 shadow transform, registration and shape.
    objects : sequence of object lists, optional
        Each input's objects, so that registration centres them as the network does.

    Examples
    --------
    >>> a = np.zeros((10, 10)); a[2:8, 2:8] = 1
    >>> b = np.zeros((10, 10)); b[4:6, 0:10] = 1
    >>> cluster_centres([a, a, b, a], fraction=0.5, config=ARTgridConfig(shape=(10, 10)))
    [2, 0]
    """
    if isinstance(fraction, bool) or not isinstance(fraction, int | float) or not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must lie in (0, 1], got {fraction!r}")
    dist = dissimilarity(grids, config, objects)
    n = dist.shape[0]
    k = min(n, max(1, math.floor(fraction * n + 0.5)))
    chosen = [int(np.argmax(dist.sum(axis=1)))]
    nearest = dist[chosen[0]].copy()
    while len(chosen) < k:
        nearest[chosen] = -1.0
        nxt = int(np.argmax(nearest))
        chosen.append(nxt)
        nearest = np.minimum(nearest, dist[nxt])
    return chosen
