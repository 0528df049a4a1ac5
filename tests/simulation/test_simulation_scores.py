"""Scores and statistics on tiny hand-made cases."""

from __future__ import annotations

import math

import pytest

from service.simulation.scores import adjusted_rand_index, choice_scores, purity, summary


def test_choice_scores_hand_made() -> None:
    learned = [(1, 10), (1, 11), (2, 20), (2, 21)]
    tested = [(1, 10), (1, 10), (2, None), (3, 21)]
    s = choice_scores(learned, tested)
    assert s == {"ga1": 0.75, "ga2": 0.5, "both": 0.25}


def test_choice_scores_none_never_matches() -> None:
    assert choice_scores([(None, None)], [(None, None)]) == {"ga1": 0.0, "ga2": 0.0, "both": 0.0}


def test_choice_scores_length_mismatch() -> None:
    with pytest.raises(ValueError):
        choice_scores([(1, 1)], [])


def test_summary_matches_paper_table_row() -> None:
    # Table 2, 45 inputs without CCS: max 7, min 4, median 5, mean 5.5, std 0.97, e.g. these ten.
    s = summary([4, 5, 5, 5, 5, 6, 6, 6, 6, 7])
    assert s["mean"] == 5.5 and s["max"] == 7 and s["min"] == 4 and s["median"] == 5.5
    assert math.isclose(s["std"], math.sqrt(6.5 / 9))


def test_summary_even_median_and_single_value() -> None:
    assert summary([1, 3])["median"] == 2.0
    assert summary([3])["std"] == 0.0
    with pytest.raises(ValueError):
        summary([])


def test_ari_hand_made() -> None:
    assert adjusted_rand_index([0, 0, 1, 1], [1, 1, 0, 0]) == 1.0
    assert math.isclose(adjusted_rand_index([0, 0, 1, 1], [0, 1, 0, 1]), -0.5)
    # truth {a,b,c}{d,e}, pred {a,b}{c,d,e}: pairs 2, rows 4, cols 4, total 10 -> (2-1.6)/(4-1.6)
    assert math.isclose(adjusted_rand_index([0, 0, 0, 1, 1], [0, 0, 1, 1, 1]), 0.4 / 2.4)


def test_ari_none_is_singleton() -> None:
    # Two unassigned inputs are not one cluster: with them as singletons the partitions differ.
    assert adjusted_rand_index([0, 0, 1, 1], [5, 5, None, None]) < 1.0
    assert adjusted_rand_index([0, 0, 1, 2], [5, 5, None, None]) == 1.0


def test_purity_hand_made() -> None:
    assert purity([0, 0, 1, 1, 1], [9, 9, 9, 8, 8]) == 0.8
    assert purity([0, 1, 2], [0, 0, 0]) == pytest.approx(1 / 3)
    assert purity([0, 1], [None, None]) == 1.0
