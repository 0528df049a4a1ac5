"""Classic Fuzzy ART (Carpenter, Grossberg & Rosen 1991), the baseline the benchmark compares with.

Inputs are vectors in [0, 1]^M, complement coded inside to I = (x, 1 - x), so |I| = M. Choice
T_j = |I ^ w_j| / (alpha + |w_j|); candidates are tried in descending T, ties to the lowest index,
and the first whose match |I ^ w_j| / |I| reaches rho learns w <- beta (I ^ w) + (1 - beta) w;
if none does, a new category w = I is made.

Sums run strictly left to right (``cumsum``), as a plain loop would, so that labels and weights
agree bit for bit with artlib 0.1.12's FuzzyART given data bounds 0..1.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["FuzzyART"]

# Categories per block of a search, so the temporaries stay small for large inputs.
_BLOCK = 32


def _param(name: str, value: Any, low: float, high: float, low_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    out = float(value)
    bad_low = out <= low if low_open else out < low
    if not math.isfinite(out) or bad_low or out > high:
        bracket = "(" if low_open else "["
        raise ValueError(f"{name} must lie in {bracket}{low:g}, {high:g}], got {value!r}")
    return out


def _l1(rows: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Row sums accumulated left to right."""
    if rows.shape[-1] == 0:
        return np.zeros(rows.shape[:-1])
    return np.cumsum(rows, axis=-1)[..., -1]


class FuzzyART:
    """Fuzzy ART with complement coding.

    Parameters
    ----------
    rho : float
        Vigilance in [0, 1].
    alpha : float
        Choice parameter, >= 0.
    beta : float
        Learning rate in (0, 1].

    Examples
    --------
    >>> art = FuzzyART(rho=0.8, alpha=0.001, beta=1.0)
    >>> [art.learn(x) for x in ([0.1, 0.1], [0.12, 0.1], [0.9, 0.9])]
    [0, 0, 1]
    >>> art.weights[0].tolist()
    [0.1, 0.1, 0.88, 0.9]
    >>> art.recognize([0.85, 0.9]), art.recognize([0.5, 0.5])
    (1, None)
    """

    def __init__(self, rho: float, alpha: float, beta: float) -> None:
        self.rho = _param("rho", rho, 0.0, 1.0)
        self.alpha = _param("alpha", alpha, 0.0, math.inf)
        self.beta = _param("beta", beta, 0.0, 1.0, low_open=True)
        self._dim: int | None = None
        self._w = np.zeros((0, 0), np.float64)
        self._norms = np.zeros(0, np.float64)  # |w_j|, kept so a search reads each weight once
        self._size = 0

    @classmethod
    def from_weights(cls, weights: npt.ArrayLike, rho: float, alpha: float, beta: float) -> FuzzyART:
        """Build a network holding ``weights`` (K x 2M, complement-coded, in [0, 1]) directly.

        Each row is exactly what learning a distinct input x would have stored, (x, 1 - x); this
        is how the benchmark fills a large memory without K quadratic-cost learn calls.
        """
        w = np.array(weights, dtype=np.float64, copy=True)
        if w.ndim != 2 or w.shape[1] % 2 or w.shape[1] == 0:
            raise ValueError(f"weights must be K x 2M with M >= 1, got shape {w.shape}")
        if not np.isfinite(w).all() or (w < 0).any() or (w > 1).any():
            raise ValueError("weights must lie in [0, 1]")
        art = cls(rho, alpha, beta)
        art._dim = w.shape[1] // 2
        art._w = w
        art._norms = _l1(w) if w.shape[0] else np.zeros(0, np.float64)
        art._size = w.shape[0]
        return art

    @property
    def weights(self) -> npt.NDArray[np.float64]:
        """Copy of the K x 2M weight matrix."""
        return self._w[: self._size].copy()

    @property
    def n_categories(self) -> int:
        """Number of categories K."""
        return self._size

    def _code(self, x: npt.ArrayLike) -> npt.NDArray[np.float64]:
        arr = np.array(x, dtype=np.float64, copy=True).ravel()
        if arr.size == 0:
            raise ValueError("input must not be empty")
        if not np.isfinite(arr).all():
            raise ValueError("input contains NaN or infinite values")
        if arr.min() < 0.0 or arr.max() > 1.0:
            raise ValueError(f"input values must lie in [0, 1], got [{arr.min():g}, {arr.max():g}]")
        if self._dim is not None and arr.size != self._dim:
            raise ValueError(f"input must have {self._dim} values, got {arr.size}")
        return np.concatenate([arr, 1.0 - arr])

    def _search(self, i: npt.NDArray[np.float64]) -> int | None:
        if self._size == 0:
            return None
        inter = np.empty(self._size, np.float64)
        for start in range(0, self._size, _BLOCK):
            stop = min(start + _BLOCK, self._size)
            inter[start:stop] = _l1(np.minimum(i, self._w[start:stop]))
        choice = inter / (self.alpha + self._norms[: self._size])
        order = np.lexsort((np.arange(self._size), -choice))
        passing = inter[order] / float(i.size // 2) >= self.rho
        if not passing.any():
            return None
        return int(order[int(np.argmax(passing))])

    def learn(self, x: npt.ArrayLike) -> int:
        """Present ``x`` (M values in [0, 1]) and learn; return its category index."""
        i = self._code(x)
        j = self._search(i)
        if j is None:
            if self._dim is None:
                self._dim = i.size // 2
                self._w = np.zeros((8, i.size), np.float64)
            if self._size == self._w.shape[0]:
                grown = np.zeros((max(8, 2 * self._size), i.size), np.float64)
                grown[: self._size] = self._w[: self._size]
                self._w = grown
            if self._size == self._norms.shape[0]:
                self._norms = np.concatenate([self._norms, np.zeros(max(8, self._size))])
            self._w[self._size] = i
            self._norms[self._size] = _l1(i)
            self._size += 1
            return self._size - 1
        self._w[j] = self.beta * np.minimum(i, self._w[j]) + (1.0 - self.beta) * self._w[j]
        self._norms[j] = _l1(self._w[j])
        return j

    def recognize(self, x: npt.ArrayLike) -> int | None:
        """Category ``learn`` would choose for ``x`` without changing anything; None if it would
        create one."""
        return self._search(self._code(x))
