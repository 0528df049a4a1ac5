"""The published figures of Section 5, transcribed, to print beside ours.

Tables 2-4 give per set size and CCS setting the mean, max, min, median and standard deviation of
the Ga1, Ga2 and total category counts over 10 runs. The scores are only quoted in the text
(Figs. 6, 7 and 9 are plots): 88.5 % average category match after a single iteration (5.3 and 6),
97 % (5.3) or "higher than 95 %" (6) after the second, and > 98 % after the sixth.
"""

from __future__ import annotations

from typing import Final

__all__ = ["PAPER_CCS_GAIN", "PAPER_COUNTS", "PAPER_SCORES", "STATS"]

STATS: Final = ("mean", "max", "min", "median", "std")

Row = dict[str, float]


def _row(*values: float) -> Row:
    return dict(zip(STATS, map(float, values), strict=True))

# PAPER_COUNTS[level][inputs][ccs] -> {"mean", "max", "min", "median", "std"}; ccs is 1 or 0.
PAPER_COUNTS: Final[dict[str, dict[int, dict[int, Row]]]] = {
    "ga1": {  # Table 2
        22: {1: _row(5, 5, 5, 5, 0), 0: _row(4.3, 5, 4, 4, 0.48)},
        45: {1: _row(5, 5, 5, 5, 0), 0: _row(5.5, 7, 4, 5, 0.97)},
        73: {1: _row(6, 6, 6, 6, 0), 0: _row(4.8, 6, 4, 5, 0.63)},
        111: {1: _row(7, 7, 7, 7, 0), 0: _row(6.7, 7, 6, 7, 0.48)},
    },
    "ga2": {  # Table 3
        22: {1: _row(9.4, 10, 9, 9, 0.52), 0: _row(10.4, 12, 9, 10, 1.07)},
        45: {1: _row(19.1, 20, 18, 19, 0.74), 0: _row(19.6, 21, 17, 20, 1.35)},
        73: {1: _row(15, 15, 15, 15, 0), 0: _row(14.8, 17, 13, 14, 1.40)},
        111: {1: _row(19.5, 21, 18, 19.5, 0.85), 0: _row(20.5, 23, 17, 20.5, 1.90)},
    },
    "total": {  # Table 4
        22: {1: _row(14.4, 15, 14, 14, 0.52), 0: _row(14.7, 17, 13, 14.5, 1.34)},
        45: {1: _row(24.1, 25, 23, 24, 0.74), 0: _row(25.1, 27, 22, 25, 1.37)},
        73: {1: _row(21, 21, 21, 21, 0), 0: _row(19.6, 22, 18, 19.5, 1.43)},
        111: {1: _row(26.5, 28, 25, 26.5, 0.85), 0: _row(27.1, 30, 23, 27, 1.91)},
    },
}

#: Category choice score (both levels) quoted in the text, as fractions; iteration -> score.
#: Iteration 2 is given as 97 % in 5.3 and as "higher than 95 %" in 6; 6 is "> 98 %".
PAPER_SCORES: Final[dict[int, float]] = {1: 0.885, 2: 0.97, 6: 0.98}
#: CCS raises the single-iteration score by 1.8 points on average (Section 6).
PAPER_CCS_GAIN: Final[float] = 0.018
