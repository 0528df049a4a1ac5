"""``ARTgrid.level_with``: a copy brought level with a network that learned events, by copying only the categories
those events changed, equals a network that learned the same events itself, attribute for attribute."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from states import assert_same_network

from service.artgrid import ARTgrid, ARTgridConfig, ARTgridResult
from service.artgrid.level import _ROW_ARRAYS

SHAPE = (16, 16)
Event = tuple[np.ndarray, list[tuple[int, float, float, float]], list[int] | None]


def _grid(objs: list[tuple[int, float, float, float]], noise: list[tuple[int, int, float]]) -> np.ndarray:
    """Activity around each object (so a centroid found from the objects lands on it) plus scattered cells."""
    g = np.zeros(SHAPE, np.float32)
    for _, x, y, _ in objs:
        r, c = min(int(y), SHAPE[0] - 2), min(int(x), SHAPE[1] - 2)
        g[r:r + 2, c:c + 2] = 1.0
    for r, c, v in noise:
        g[r, c] = v
    return g


objects = st.lists(st.tuples(st.integers(100, 102), st.floats(2, 13), st.floats(2, 13), st.floats(-180, 180)),
                   min_size=0, max_size=4)
noise = st.lists(st.tuples(st.integers(0, SHAPE[0] - 1), st.integers(0, SHAPE[1] - 1),
                           st.sampled_from([0.0, 0.25, 0.5, 1.0])), max_size=12)


@st.composite
def events(draw: st.DrawFn) -> Event:
    objs = draw(objects)
    kind = draw(st.sampled_from(["ok", "ok", "ok", "ok", "zero", "bad sequence"]))
    grid = np.zeros(SHAPE, np.float32) if kind == "zero" else _grid(objs, draw(noise))
    if kind == "zero" and draw(st.booleans()):
        grid = np.zeros((3, 3), np.float32)  # the wrong shape: refused as well
    sequence: list[int] | None = None
    if objs and draw(st.booleans()):
        sequence = draw(st.permutations(range(len(objs))))
    if kind == "bad sequence":
        sequence = [len(objs) + 1]
    if kind == "ok" and not grid.any():
        grid[0, 0] = 1.0
    return grid, objs, sequence


configs = st.builds(
    lambda reg, flat, law, choice, rho1, rho2: ARTgridConfig(shape=SHAPE).with_overrides({
        "registration": reg, "align_window": 3, "flat": flat, "ga1.law": law, "ga2.law": law, "choice": choice,
        "ga1.shadow_lmax": 3, "ga2.shadow_lmax": 2, "rho1": rho1, "rho2": rho2,
    }),
    st.sampled_from(["none", "centroid", "align"]), st.booleans(), st.sampled_from(["proportional", "fuzzy"]),
    st.sampled_from(["score", "fuzzy"]), st.sampled_from([0.3, 0.6, 0.9]), st.sampled_from([0.5, 0.8, 0.95]),
)


def _learn(net: ARTgrid, event: Event) -> ARTgridResult | None:
    grid, objs, sequence = event
    try:
        return net.learn(grid, objs, sequence)
    except ValueError:
        return None  # refused: the network is unchanged (checked below by the comparison with the reference)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(configs, st.lists(st.lists(events(), min_size=1, max_size=12), min_size=1, max_size=4))
def test_a_copy_levelled_by_the_changed_categories_equals_a_network_that_learned(
    cfg: ARTgridConfig, batches: list[list[Event]]
) -> None:
    # The cell's two copies: each batch is learned by one copy and the other is levelled with it; the roles
    # alternate as front and back do. The reference learns every event itself.
    reference = ARTgrid(cfg)
    copies = [ARTgrid(cfg), ARTgrid(cfg)]
    for n, batch in enumerate(batches):
        learner, follower = copies[n % 2], copies[1 - n % 2]
        changed: list[int] = []
        for event in batch:
            got, want = _learn(learner, event), _learn(reference, event)
            assert (got is None) == (want is None)
            if got is not None:
                assert got == want
                changed += ARTgrid.changed_by(got)
        _assert_zero_beyond_size(learner)
        follower.level_with(learner, changed)
        assert_same_network(follower, reference)
        assert_same_network(learner, reference)
        assert_same_network(learner.copy(), reference)  # a copy (filled rows only, into zeros) as well


def _assert_zero_beyond_size(net: ARTgrid) -> None:
    # What level_with relies on to copy only the filled rows of an array that grew (service.artgrid.level).
    for lv in (net._ga1, net._ga2):
        for name in _ROW_ARRAYS:
            assert not getattr(lv, name)[lv.size:].any(), name


def test_level_with_refuses_a_change_that_does_not_cover_the_difference() -> None:
    cfg = ARTgridConfig(shape=SHAPE).with_overrides({"registration": "none"})
    a, b = ARTgrid(cfg), ARTgrid(cfg)
    result = a.learn(_grid([(100, 4.0, 4.0, 0.0)], []), [(100, 4.0, 4.0, 0.0)])
    with pytest.raises(ValueError, match="missing"):
        b.level_with(a, [])  # the new categories are not named
    with pytest.raises(ValueError, match="not in the source"):
        ARTgrid(cfg).level_with(a, [99])
    c = ARTgrid(cfg)
    c.level_with(a, ARTgrid.changed_by(result))
    assert_same_network(c, a)
