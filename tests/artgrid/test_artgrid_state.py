"""state_dict layout and from_state validation."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from states import assert_same_network, assert_same_state

from service.artgrid import ARTgrid, ARTgridConfig
from service.artgrid.level import Level
from service.artgrid.mto import MTO

SHAPE = (16, 16)


def _net() -> ARTgrid:
    net = ARTgrid(ARTgridConfig(shape=SHAPE))
    g = np.zeros(SHAPE)
    g[4:8, 4:12] = 1.0
    net.learn(g, [(100, 6.0, 6.0, 0.0), (101, 10.0, 6.0, 0.0)], sequence=[1, 0])
    h = np.zeros(SHAPE)
    h[2:14, 7:9] = 1.0
    net.learn(h, [(102, 8.0, 8.0, 0.0)])
    return net


def test_state_splits_into_npz_arrays_and_json() -> None:
    state = _net().state_dict()
    arrays = {k: v for k, v in state.items() if isinstance(v, np.ndarray)}
    rest = {k: v for k, v in state.items() if not isinstance(v, np.ndarray)}
    assert arrays["ga1.weights"].dtype == np.float32 and arrays["ga1.weights"].shape == (2, *SHAPE)
    assert arrays["ga2.mto_poses"].shape == (3, 3)
    assert arrays["ga2.ids"].tolist() == [1, 3]
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]
    buf.seek(0)
    loaded = dict(np.load(buf))
    back = {**json.loads(json.dumps(rest)), **loaded}
    net = ARTgrid.from_state(back)
    assert net.category(1).sequence == (1, 0) and net.category(2).children == (3,)
    assert net.n_events == 2 and net.n_ga1 == 2


def test_a_state_without_copies_holds_the_networks_own_weights_and_the_same_values() -> None:
    net = _net()
    copied, held = net.state_dict(), net.state_dict(copy=False)
    assert_same_state(held, copied)
    for name in ("ga1", "ga2"):
        own = getattr(net, f"_{name}").weights
        assert np.shares_memory(held[f"{name}.weights"], own)
        assert not np.shares_memory(copied[f"{name}.weights"], own)


def test_a_loaded_network_shares_no_memory_with_the_state_it_was_loaded_from() -> None:
    # The loader reads the state's arrays in place (no copies of them): it must keep none of them, so whatever
    # happens to the state afterwards cannot reach the network, nor the network's learning the state.
    state = _net().state_dict()
    before = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in state.items()}
    net = ARTgrid.from_state(state)
    assert_same_state(net.state_dict(), before)
    g = np.zeros(SHAPE)
    g[1:5, 1:5] = 1.0
    net.learn(g, [(103, 3.0, 3.0, 0.0)])
    assert_same_state(state, before)
    for value in state.values():
        if isinstance(value, np.ndarray):
            value[...] = 0
    again = ARTgrid.from_state(before)
    again.learn(g, [(103, 3.0, 3.0, 0.0)])
    assert_same_state(net.state_dict(), again.state_dict())


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda s: s.pop("ga2.weights"), "missing key 'ga2.weights'"),
        (lambda s: s.update({"format": "other"}), "format"),
        (lambda s: s.update({"ga2.weights": s["ga2.weights"][:1]}), "disagree in length"),
        (lambda s: s.update({"ga2.weights": s["ga2.weights"] * 2}), r"\[0, 1\]"),
        (lambda s: s["ga2.weights"].__setitem__((0, 0, 0), np.nan), r"ga2.weights must lie in \[0, 1\]"),
        (lambda s: s["ga1.weights"].__setitem__((1, 3, 3), np.inf), r"ga1.weights must lie in \[0, 1\]"),
        (lambda s: s["ga2.weights"].__setitem__((1, 15, 15), -np.inf), r"ga2.weights must lie in \[0, 1\]"),
        (lambda s: s["ga1.weights"].__setitem__((0, 5, 5), -1e-30), r"ga1.weights must lie in \[0, 1\]"),
        (lambda s: s.update({"ga2.parents": np.array([0, 0])}), "at least one Ga2 child"),
        (lambda s: s.update({"ga2.ids": np.array([1, 1])}), "duplicate"),
        (lambda s: s.update({"next_id": 7}), "next_id"),
        (lambda s: s.update({"ga2.sequences": [[0, 5], None]}), "out of range"),
        (lambda s: s.update({"ga2.mto_offsets": np.array([0, 1, 2])}), "mto_offsets"),
        (lambda s: s.update({"config": {"bogus": 1}}), "unknown config key"),
    ],
)
def test_from_state_rejects_inconsistent_state(change: object, message: str) -> None:
    state = _net().state_dict()
    change(state)  # type: ignore[operator]
    with pytest.raises(ValueError, match=message):
        ARTgrid.from_state(state)


@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 16, 17, 40])
def test_a_loaded_level_has_the_capacity_that_learning_its_categories_leaves(n: int) -> None:
    # Level.reserve (used by from_state) against growing one category at a time, the way learning grows a level.
    grown, reserved = Level(SHAPE), Level(SHAPE)
    reserved.reserve(n)
    for k in range(n):
        grid = np.zeros(SHAPE, np.float32)
        grid[k % SHAPE[0], (k * 7) % SHAPE[1]] = 1.0
        for lv in (grown, reserved):
            lv.add(k, grid, MTO(np.array([100]), np.array([[1.0, 2.0, 0.0]]), np.array([1.0])), -1, None)
    assert_same_network(reserved, grown)
