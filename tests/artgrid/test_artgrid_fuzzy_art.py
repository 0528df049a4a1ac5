"""The Fuzzy ART baseline: hand-computed steps and agreement with artlib 0.1.12."""

from __future__ import annotations

import numpy as np
import pytest

from service.artgrid import FuzzyART


def test_hand_computed_learning() -> None:
    art = FuzzyART(rho=0.7, alpha=0.5, beta=0.5)
    assert art.learn([0.2, 0.6]) == 0  # w0 = (0.2, 0.6, 0.8, 0.4)
    # x = (0.4, 0.6): I = (0.4, 0.6, 0.6, 0.4); I ^ w0 = (0.2, 0.6, 0.6, 0.4), |.| = 1.8, match 0.9
    assert art.learn([0.4, 0.6]) == 0
    np.testing.assert_allclose(art.weights[0], [0.2, 0.6, 0.7, 0.4])
    # x = (0.9, 0.1): I = (0.9, 0.1, 0.1, 0.9); I ^ w0 = (0.2, 0.1, 0.1, 0.4) = 0.8 -> match 0.4 < 0.7
    assert art.learn([0.9, 0.1]) == 1
    np.testing.assert_allclose(art.weights[1], [0.9, 0.1, 0.1, 0.9])
    assert art.weights.shape == (2, 4) and art.n_categories == 2


def test_ties_go_to_lowest_index_and_first_passing_wins() -> None:
    art = FuzzyART.from_weights(np.array([[0.5, 0.5], [0.5, 0.5], [0.0, 0.0]]), rho=0.0, alpha=0.1, beta=1.0)
    assert art.recognize([0.5]) == 0
    # Highest choice fails vigilance, the next passing one wins: w = (0, 0) has T = 0 but
    # rho = 0 lets it pass; with rho = 1 only an exact box passes.
    strict = FuzzyART.from_weights(np.array([[0.2, 0.2], [0.5, 0.5]]), rho=1.0, alpha=0.1, beta=1.0)
    assert strict.recognize([0.5]) == 1
    assert strict.recognize([0.3]) is None


def test_recognize_changes_nothing() -> None:
    art = FuzzyART(0.5, 0.01, 0.3)
    art.learn([0.1, 0.9])
    before = art.weights
    assert art.recognize([0.2, 0.8]) == 0
    np.testing.assert_array_equal(before, art.weights)


@pytest.mark.parametrize(
    ("args", "message"),
    [((1.5, 0.1, 0.5), "rho"), ((0.5, -1.0, 0.5), "alpha"), ((0.5, 0.1, 0.0), "beta"), ((0.5, 0.1, True), "beta")],
)
def test_parameter_validation(args: tuple[float, float, float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        FuzzyART(*args)


def test_input_validation() -> None:
    art = FuzzyART(0.5, 0.1, 0.5)
    art.learn([0.1, 0.2])
    for bad, message in (([0.1], "2 values"), ([np.nan, 0.1], "NaN"), ([1.2, 0.0], r"\[0, 1\]"), ([], "empty")):
        with pytest.raises(ValueError, match=message):
            art.learn(bad)
    assert art.n_categories == 1


def test_same_labels_and_weights_as_artlib() -> None:
    artlib = pytest.importorskip(
        "artlib", reason="artlib 0.1.12 is not installed (optional: pip install artlib==0.1.12)"
    )
    rng = np.random.default_rng(5)
    cases = [(0.55, 0.001, 0.3, 17), (0.8, 0.0, 1.0, 9), (0.3, 0.5, 0.05, 32)]
    for rho, alpha, beta, dim in cases:
        data = rng.random((150, dim))
        data[rng.random(data.shape) < 0.3] = 0.0
        data[::7] = np.round(data[::7] * 4) / 4  # coarse values create exact ties in T
        data[10:20] = data[0]  # repeated inputs
        ref = artlib.FuzzyART(rho=rho, alpha=alpha, beta=beta)
        ref.set_data_bounds(np.zeros(dim), np.ones(dim))
        ref.fit(ref.prepare_data(data))
        ours = FuzzyART(rho, alpha, beta)
        labels = [ours.learn(x) for x in data]
        assert labels == [int(v) for v in ref.labels_]
        np.testing.assert_array_equal(ours.weights, np.asarray(ref.W))
