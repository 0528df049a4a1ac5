"""Unit tests of each equation on small hand-computed grids."""

from __future__ import annotations

import numpy as np
import pytest

from service.artgrid import ARTgrid, ARTgridConfig, LevelConfig, elasticity, mtoc, resonance, shadow_transform
from service.artgrid.mto import MTO, Objects, learn_mto
from service.artgrid.ras import adapted


def test_shadow_linear_on_l1_distance() -> None:
    g = np.zeros((5, 5), np.float32)
    g[2, 2] = 1.0
    out = shadow_transform(g, alpha=0.8, lmax=3, k=1)
    # d = 1 -> 0.8, d = 2 -> 0.4, d >= 3 -> 0 (L1 distance, so the corners at d = 4 get nothing)
    expected = np.array([
        [0.0, 0.0, 0.4, 0.0, 0.0],
        [0.0, 0.4, 0.8, 0.4, 0.0],
        [0.4, 0.8, 1.0, 0.8, 0.4],
        [0.0, 0.4, 0.8, 0.4, 0.0],
        [0.0, 0.0, 0.4, 0.0, 0.0],
    ])
    np.testing.assert_allclose(out, expected, atol=1e-7)


def test_shadow_quadratic_and_max_over_sources() -> None:
    g = np.zeros((1, 6), np.float32)
    g[0, 0] = 0.5
    g[0, 5] = 1.0
    out = shadow_transform(g, alpha=0.8, lmax=4, k=2)
    # cell 1: from 0.5 at d=1 -> 0.4; from 1.0 at d=4 -> none.  cell 2: 0.5*0.2=0.1 vs 1*0.8/9.
    # cell 3: 0.5*0.8/9 vs 1.0*0.2 -> 0.2.  cell 4: 1.0*0.8 = 0.8.
    np.testing.assert_allclose(out[0], [0.5, 0.4, 0.1, 0.2, 0.8, 1.0], atol=1e-7)


def test_shadow_keeps_nonzero_cells_even_if_halo_is_larger() -> None:
    g = np.array([[1.0, 0.1]], np.float32)
    out = shadow_transform(g, alpha=1.0, lmax=3)
    assert out[0, 1] == pytest.approx(0.1, abs=1e-7)


def test_shadow_lmax_one_is_identity() -> None:
    g = np.array([[0.0, 0.25, 0.0]], np.float32)
    np.testing.assert_array_equal(shadow_transform(g, 0.9, 1), g)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -0.25, 1.5])
def test_shadow_refuses_activities_outside_the_unit_interval(bad: float) -> None:
    # A NaN would otherwise spread into the halos (the compiled maxima are taken on bit patterns), a negative or
    # too large activity would be quantised into a transform the network never makes.
    g = np.array([[0.0, 0.25, 0.0], [0.0, bad, 0.0]], np.float32)
    with pytest.raises(ValueError, match=r"finite and lie in \[0, 1\]"):
        shadow_transform(g, 0.8, 3)


def test_resonance_hand_computed() -> None:
    a = np.array([[1.0, 0.5], [0.0, 0.2]])
    w = np.array([[0.5, 1.0], [0.5, 0.0]])
    # min sum = 0.5 + 0.5 + 0 + 0 = 1.0; max sum = 1 + 1 + 0.5 + 0.2 = 2.7
    assert resonance(a, w) == pytest.approx(1.0 / 2.7)
    stack = np.stack([w, a])
    np.testing.assert_allclose(resonance(a, stack), [1.0 / 2.7, 1.0])


def test_resonance_rejects_shape_mismatch() -> None:
    with pytest.raises(ValueError, match="weights must have shape"):
        resonance(np.zeros((2, 2)), np.zeros((3, 3)))


def test_elasticity_corrected_ramp() -> None:
    out = elasticity([0.0, 8.0, 9.75, 13.25, 15.0, 40.0], d_min=8.0, d_max=15.0)
    np.testing.assert_allclose(out, [1.0, 1.0, 0.75, 0.25, 0.0, 0.0])


def test_mtoc_hand_computed() -> None:
    # Stored: cube A at (0,0) act 1, cube B at (100,0) act 0.5, beam at (50,50) act 1.
    mto = MTO(np.array([100, 100, 101]), np.array([[0.0, 0, 0], [100, 0, 0], [50, 50, 0]]),
              np.array([1.0, 0.5, 1.0]))
    # Input: cube at (9.75, 0) (d = 9.75 to A), cylinder far away.
    obj = Objects(np.array([100, 102]), np.array([[9.75, 0, 0], [0, 100, 0]]))
    m1, m2, m3, m4 = mtoc(obj, mto, 8.0, 15.0)
    # mtoc1: cubes min(1, 1.5) = 1, cylinder 0 -> 1 / max(2, 2.5) = 0.4
    assert m1 == pytest.approx(0.4)
    # mtoc2: one pair (cube -> A, act 1) with elasticity 0.75
    assert m2 == pytest.approx(0.75)
    # mtoc3: 1 of 2 input objects matched; mtoc4: activity 1 of 2.5 matched
    assert m3 == pytest.approx(0.5)
    assert m4 == pytest.approx(0.4)


def test_mtoc_pairs_beyond_dmax_do_not_match() -> None:
    mto = MTO(np.array([100]), np.array([[0.0, 0, 0]]), np.ones(1))
    obj = Objects(np.array([100]), np.array([[20.0, 0, 0]]))
    assert mtoc(obj, mto, 8.0, 15.0) == (1.0, 0.0, 0.0, 0.0)


def test_mtoc_uses_optimal_assignment() -> None:
    # Greedy nearest-first would pair input 0 with entry 1 (d=1) and leave input 1 with d=19.
    mto = MTO(np.array([7, 7]), np.array([[0.0, 0, 0], [10, 0, 0]]), np.ones(2))
    obj = Objects(np.array([7, 7]), np.array([[9.0, 0, 0], [19.0, 0, 0]]))
    # Optimal: 0 -> entry 0 (d=9, e=6/7), 1 -> entry 1 (d=9, e=6/7); total 18 < 1 + 19.
    m1, m2, m3, m4 = mtoc(obj, mto, 8.0, 15.0)
    assert m2 == pytest.approx(6.0 / 7.0)
    assert (m1, m3, m4) == (1.0, 1.0, 1.0)


def test_ras_gain_formula() -> None:
    v = (0.4, 0.2, 0.2, 0.2)
    # r = 0.4*(2*0.5-1) + 0.2*(2*1-1) + 0.2*(2*0-1) + 0.2*(2*0.25-1) = 0 + 0.2 - 0.2 - 0.1 = -0.1
    gain, score = adapted(0.6, (0.5, 1.0, 0.0, 0.25), v, 0.3)
    assert gain == pytest.approx(0.3 * -0.1 * 0.4)
    assert score == pytest.approx(0.6 - 0.012)
    # Full agreement closes 30 % of the gap, full disagreement opens it by 30 %.
    assert adapted(0.5, (1.0, 1.0, 1.0, 1.0), v, 0.3)[1] == pytest.approx(0.65)
    assert adapted(0.5, (0.0, 0.0, 0.0, 0.0), v, 0.3)[1] == pytest.approx(0.35)


def test_mto_learning_rules() -> None:
    mto = MTO(np.array([100, 101]), np.array([[10.0, 10.0, 350.0], [50.0, 50.0, 0.0]]),
              np.array([0.5, 0.8]))
    obj = Objects(np.array([100, 103]), np.array([[14.0, 10.0, 10.0], [90.0, 90.0, 30.0]]))
    new, where = learn_mto(mto, obj, beta=0.25, d_max=15.0)
    # matched cube: activity 0.5 + 0.25 * 0.5; x 10 + 0.25 * 4; angle 350 + 0.25 * 20 (short arc)
    np.testing.assert_allclose(new.poses[0], [11.0, 10.0, 355.0])
    np.testing.assert_allclose(new.activity, [0.625, 0.6, 0.25])
    # unmatched beam decays; the prism joins with activity beta
    assert new.types.tolist() == [100, 101, 103]
    np.testing.assert_allclose(new.poses[2], [90.0, 90.0, 30.0])
    assert where.tolist() == [0, 2]


def _tiny(law: str = "proportional", beta: float = 0.5) -> ARTgrid:
    level = LevelConfig(vigilance=0.0, beta=beta, law=law, shadow_lmax=1)  # type: ignore[arg-type]
    return ARTgrid(ARTgridConfig(ga1=level, ga2=level, shape=(2, 2), registration=False))


def test_learning_law_proportional_eq2() -> None:
    net = _tiny("proportional", 0.5)
    net.learn(np.array([[1.0, 0.0], [0.5, 0.0]]))
    net.learn(np.array([[0.0, 1.0], [0.5, 0.0]]))
    proto = net.category(1).prototype
    np.testing.assert_allclose(proto, [[0.5, 0.5], [0.5, 0.0]])
    assert net.category(1).count == 2


def test_learning_law_fuzzy_eq1() -> None:
    net = _tiny("fuzzy", 0.5)
    net.learn(np.array([[1.0, 0.0], [0.5, 0.0]]))
    net.learn(np.array([[0.0, 1.0], [0.5, 0.0]]))
    # W = 0.5 * min(I, W) + 0.5 * W: only decreases
    np.testing.assert_allclose(net.category(0).prototype, [[0.5, 0.0], [0.5, 0.0]])


def test_fast_learning_copies_input_eq3() -> None:
    net = _tiny()
    g = np.array([[0.25, 0.0], [0.0, 0.75]])
    net.learn(g)
    np.testing.assert_allclose(net.category(0).prototype, g)
    np.testing.assert_allclose(net.category(1).prototype, g)
