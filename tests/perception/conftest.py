"""Shared helpers for the perception tests: resonance and ground-truth matching."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from service.artgrid import resonance as artgrid_resonance


def _match(truth: Sequence[object], found: Sequence[object]) -> list[tuple[int, int, float]]:
    """Pair ground-truth and detected objects by centre distance (optimal assignment)."""
    if not truth or not found:
        return []
    cost = np.array([[np.hypot(t.x - f.x, t.y - f.y) for f in found] for t in truth])  # type: ignore[attr-defined]
    rows, cols = linear_sum_assignment(cost)
    return [(int(r), int(c), float(cost[r, c])) for r, c in zip(rows, cols, strict=True)]


@pytest.fixture
def resonance() -> Callable[[np.ndarray, np.ndarray], float]:
    def of(a: np.ndarray, b: np.ndarray) -> float:
        return float(artgrid_resonance(a, b))

    return of


@pytest.fixture
def match() -> Callable[[Sequence[object], Sequence[object]], list[tuple[int, int, float]]]:
    return _match
