"""Property tests (hypothesis) on small grids."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from service.artgrid import ARTgrid, ARTgridConfig, resonance, shadow_transform

Obj = tuple[int, float, float, float]
Inputs = list[tuple[np.ndarray, list[Obj]]]

SHAPE = (12, 12)
# Without registration: random object lists and random grids need not agree on a centroid.
CFG = ARTgridConfig(shape=SHAPE).with_overrides(
    {"ga1.shadow_lmax": 3, "ga2.shadow_lmax": 2, "registration": False}
)
FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Activities below 2**-24 round to zero inside the network; keep generated ones clearly above.
cells = st.one_of(st.just(0.0), st.floats(0.0009765625, 1.0, width=32))
grids = arrays(np.float32, SHAPE, elements=cells).filter(lambda g: bool(g.any()))
objects = st.lists(
    st.tuples(st.integers(100, 103), st.floats(0, 12), st.floats(0, 12), st.floats(-180, 180)),
    max_size=4,
)
inputs = st.lists(st.tuples(grids, objects), min_size=1, max_size=5)


def _same_state(a: dict[str, object], b: dict[str, object]) -> bool:
    if a.keys() != b.keys():
        return False
    for key, value in a.items():
        other = b[key]
        if isinstance(value, np.ndarray):
            if not isinstance(other, np.ndarray) or value.dtype != other.dtype:
                return False
            if not np.array_equal(value, other):
                return False
        elif value != other:
            return False
    return True


@FAST
@given(grids, grids)
def test_resonance_within_unit_interval(a: np.ndarray, b: np.ndarray) -> None:
    m = resonance(a, b)
    assert isinstance(m, float) and 0.0 <= m <= 1.0


@FAST
@given(grids, objects)
def test_input_identical_to_prototype_resonates_with_one(grid: np.ndarray, objs: list[Obj]) -> None:
    net = ARTgrid(CFG)
    net.learn(grid, objs)
    res = net.recognize(grid, objs)
    assert res.ga1.resonance == 1.0 and res.ga2.resonance == 1.0
    assert res.recognized


@FAST
@given(inputs)
def test_learning_keeps_weights_and_activities_in_unit_interval(seq: Inputs) -> None:
    net = ARTgrid(CFG.with_overrides({"rho1": 0.2, "rho2": 0.3}))
    for grid, objs in seq:
        net.learn(grid, objs)
    for view in net.categories():
        assert view.prototype.dtype == np.float32
        assert view.prototype.min() >= 0.0 and view.prototype.max() <= 1.0
        assert all(0.0 <= e.activity <= 1.0 for e in view.mto)
    assert net.n_events == len(seq)
    assert all(net.category(c).children for c in (v.id for v in net.categories(1)))


@FAST
@given(inputs, grids, objects)
def test_recognize_never_changes_state(seq: Inputs, probe: np.ndarray, objs: list[Obj]) -> None:
    net = ARTgrid(CFG)
    for grid, o in seq:
        net.learn(grid, o)
    before = net.state_dict()
    net.recognize(probe, objs)
    assert _same_state(before, net.state_dict())


@FAST
@given(inputs, grids)
def test_save_load_round_trip_is_exact(seq: Inputs, probe: np.ndarray) -> None:
    net = ARTgrid(CFG)
    for grid, o in seq:
        net.learn(grid, o, sequence=list(range(len(o))) or None)
    loaded = ARTgrid.from_state(net.state_dict())
    assert _same_state(net.state_dict(), loaded.state_dict())
    for lv, mine in ((loaded._ga1, net._ga1), (loaded._ga2, net._ga2)):
        assert lv.weights.shape == mine.weights.shape  # the capacity learning left, reserved at once
    assert net.recognize(probe) == loaded.recognize(probe)
    assert net.learn(probe) == loaded.learn(probe)
    assert _same_state(net.state_dict(), loaded.state_dict())


@FAST
@given(inputs)
def test_determinism(seq: Inputs) -> None:
    a, b = ARTgrid(CFG), ARTgrid(CFG)
    for grid, o in seq:
        assert a.learn(grid, o) == b.learn(grid.copy(), list(o))
    assert _same_state(a.state_dict(), b.state_dict())


@FAST
@given(grids, st.floats(0, 1), st.integers(1, 5), st.sampled_from([1, 2]))
def test_shadow_only_adds_to_zero_cells(grid: np.ndarray, alpha: float, lmax: int, k: int) -> None:
    out = shadow_transform(grid, alpha, lmax, k)
    nz = grid != 0
    np.testing.assert_allclose(out[nz], grid[nz], atol=6e-8)
    assert out.min() >= 0.0 and out.max() <= 1.0
    assert (out[~nz] <= alpha + 1e-7).all()
