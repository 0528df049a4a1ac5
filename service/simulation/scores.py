"""Scores and statistics of the Section 5 experiments.

- :func:`choice_scores`: the paper's category choice score (5.1) for Ga1, Ga2 and both levels.
- :func:`summary`: mean, max, min, median and standard deviation, as in Tables 2-4.
- :func:`adjusted_rand_index` and :func:`purity`: agreement of a clustering with the generating
  families (beyond the paper).

Category labels are ``int | None``; None stands for "no category passed vigilance" and never
equals anything, not even another None.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence

import numpy as np
from scipy.special import comb

__all__ = ["adjusted_rand_index", "choice_scores", "purity", "summary"]

Label = int | None


def choice_scores(
    learned: Sequence[tuple[Label, Label]], tested: Sequence[tuple[Label, Label]]
) -> dict[str, float]:
    """Fraction of inputs whose test-pass categories equal the categories they were learned in.

    Parameters
    ----------
    learned, tested : sequence of (ga1, ga2) category pairs
        One pair per input, in the same input order. ``None`` (nothing passed vigilance) is a
        mismatch.

    Returns
    -------
    dict
        ``ga1``, ``ga2`` and ``both`` (Ga1 and Ga2 both equal) as fractions in [0, 1].

    Examples
    --------
    >>> choice_scores([(1, 10), (1, 11), (2, 12)], [(1, 10), (1, 10), (None, None)])
    {'ga1': 0.6666666666666666, 'ga2': 0.3333333333333333, 'both': 0.3333333333333333}
    """
    if len(learned) != len(tested):
        raise ValueError(f"learned has {len(learned)} inputs, tested {len(tested)}")
    if not learned:
        raise ValueError("no inputs to score")
    g1 = [a[0] is not None and a[0] == b[0] for a, b in zip(learned, tested, strict=True)]
    g2 = [a[1] is not None and a[1] == b[1] for a, b in zip(learned, tested, strict=True)]
    n = len(learned)
    return {
        "ga1": sum(g1) / n,
        "ga2": sum(g2) / n,
        "both": sum(x and y for x, y in zip(g1, g2, strict=True)) / n,
    }


def summary(values: Sequence[float]) -> dict[str, float]:
    """Mean, max, min, median and sample standard deviation (n - 1), the statistics of Tables 2-4.

    The paper's standard deviations are sample ones: Table 2's 0.48 for ten runs with seven 4s
    and three 5s is ``sqrt(2.1 / 9)``; the population value would be 0.46. One value has std 0.

    Examples
    --------
    >>> s = summary([4, 4, 4, 4, 4, 4, 4, 5, 5, 5])
    >>> s["mean"], s["median"], round(s["std"], 2)
    (4.3, 4.0, 0.48)
    """
    if len(values) == 0:
        raise ValueError("no values to summarise")
    a = np.asarray(values, dtype=np.float64)
    return {
        "mean": float(a.mean()),
        "max": float(a.max()),
        "min": float(a.min()),
        "median": float(np.median(a)),
        "std": float(a.std(ddof=1)) if len(a) > 1 else 0.0,
    }


def _codes(labels: Sequence[Hashable]) -> np.ndarray:
    # None means "unassigned": each such input is its own cluster, so it can only lower agreement.
    out = np.empty(len(labels), dtype=np.int64)
    index: dict[Hashable, int] = {}
    for i, lab in enumerate(labels):
        key: Hashable = ("__none__", i) if lab is None else lab
        out[i] = index.setdefault(key, len(index))
    return out


def _contingency(truth: Sequence[Hashable], pred: Sequence[Hashable]) -> np.ndarray:
    if len(truth) != len(pred):
        raise ValueError(f"{len(truth)} true labels but {len(pred)} predicted")
    t, p = _codes(truth), _codes(pred)
    table = np.zeros((int(t.max(initial=-1)) + 1, int(p.max(initial=-1)) + 1), dtype=np.int64)
    np.add.at(table, (t, p), 1)
    return table


def adjusted_rand_index(truth: Sequence[Hashable], pred: Sequence[Hashable]) -> float:
    """Adjusted Rand index (Hubert and Arabie) of a clustering against the true classes.

    1 for identical partitions (up to renaming), about 0 for chance agreement, negative below.
    Two trivial partitions that agree (both one cluster, or both all singletons) score 1.

    Examples
    --------
    >>> adjusted_rand_index([0, 0, 1, 1], [5, 5, 7, 7])
    1.0
    >>> round(adjusted_rand_index([0, 0, 1, 1], [0, 1, 0, 1]), 12)
    -0.5
    """
    table = _contingency(truth, pred)
    n = int(table.sum())
    if n < 2:
        return 1.0
    pairs = float(comb(table, 2).sum())
    rows = float(comb(table.sum(axis=1), 2).sum())
    cols = float(comb(table.sum(axis=0), 2).sum())
    total = float(comb(n, 2))
    expected = rows * cols / total
    maximum = 0.5 * (rows + cols)
    if math.isclose(maximum, expected):
        return 1.0
    return (pairs - expected) / (maximum - expected)


def purity(truth: Sequence[Hashable], pred: Sequence[Hashable]) -> float:
    """Share of inputs that belong to the majority true class of their predicted cluster.

    Examples
    --------
    >>> purity([0, 0, 1, 1, 1], [9, 9, 9, 8, 8])
    0.8
    """
    table = _contingency(truth, pred)
    n = int(table.sum())
    if n == 0:
        raise ValueError("no inputs to score")
    return float(table.max(axis=0).sum()) / n
