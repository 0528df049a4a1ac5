"""Fixed-point rounding of activities to multiples of 2**-24.

Every grid the network stores or compares is rounded this way (a change of at most 3e-8). Then
each activity is an integer times 2**-24, and any sum of up to 2**29 of them is exact in float64:
|I ^ W| computed on the input's support equals the same sum over the whole grid, sums do not depend
on the order of addition, an input identical to a prototype resonates with exactly m = 1, and the
same inputs in the same order give bit-identical memory whatever the array layout.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["SCALE", "quantize"]

SCALE = np.float32(2.0**24)


def quantize(values: npt.NDArray[np.floating]) -> npt.NDArray[np.float32]:
    """Round activities in [0, 1] to the nearest multiple of 2**-24 (float32, new array).

    Examples
    --------
    >>> float(quantize(np.array([1e-9, 0.5], np.float32))[0])
    0.0
    """
    scaled = np.asarray(values, dtype=np.float32) * SCALE
    # Products and quotients by a power of two are exact, so only rint rounds.
    out: npt.NDArray[np.float32] = np.rint(scaled) / SCALE
    return out
