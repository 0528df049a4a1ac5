"""Contract checks shared by every model of the package (in the spirit of river's estimator checks):
state round trip, a fresh untrained copy from the config, seeded determinism, no shared mutable state.

Each entry of MODELS builds a model from a config, feeds it inputs, and exposes its state; a model
that cannot take part in a check lists it in ``skip`` with the reason.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from service.artgrid import ARTgrid, ARTgridConfig, FuzzyART

SHAPE = (16, 16)


def _inputs(seed: int, n: int = 6) -> list[tuple[np.ndarray, list[tuple[int, float, float, float]]]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        g = np.zeros(SHAPE)
        objs = []
        for _ in range(int(rng.integers(1, 4))):
            x, y = int(rng.integers(2, 12)), int(rng.integers(2, 12))
            g[y - 2: y + 2, x - 2: x + 2] = 1.0
            objs.append((int(rng.integers(100, 104)), float(x), float(y), float(rng.uniform(-90, 90))))
        out.append((g, objs))
    return out


def _state_equal(a: Any, b: Any) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_state_equal(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    return bool(a == b)


@dataclass
class Model:
    name: str
    make: Callable[[], Any]
    feed: Callable[[Any, int], None]
    state: Callable[[Any], Any]
    restore: Callable[[Any], Any] | None
    fresh: Callable[[Any], Any]
    skip: dict[str, str] = field(default_factory=dict)


def _feed_artgrid(net: ARTgrid, seed: int) -> None:
    for g, objs in _inputs(seed):
        net.learn(g, objs, sequence=list(range(len(objs))))


def _feed_fuzzy(art: FuzzyART, seed: int) -> None:
    for g, _ in _inputs(seed):
        art.learn(g)


MODELS = [
    Model("two-level", lambda: ARTgrid(ARTgridConfig(shape=SHAPE)), _feed_artgrid,
          lambda m: m.state_dict(), ARTgrid.from_state, lambda m: ARTgrid(m.config)),
    Model("flat", lambda: ARTgrid(ARTgridConfig(shape=SHAPE, flat=True)), _feed_artgrid,
          lambda m: m.state_dict(), ARTgrid.from_state, lambda m: ARTgrid(m.config)),
    Model("fuzzy-art", lambda: FuzzyART(0.7, 0.001, 0.5), _feed_fuzzy,
          lambda m: m.weights, lambda w: FuzzyART.from_weights(w, 0.7, 0.001, 0.5),
          lambda m: FuzzyART(m.rho, m.alpha, m.beta)),
]


@pytest.fixture(params=MODELS, ids=[m.name for m in MODELS])
def model(request: pytest.FixtureRequest) -> Model:
    spec: Model = request.param
    return spec


def test_state_round_trip(model: Model) -> None:
    if model.restore is None:
        pytest.skip(model.skip.get("round_trip", "no state restore"))
    m = model.make()
    model.feed(m, 1)
    restored = model.restore(model.state(m))
    assert _state_equal(model.state(m), model.state(restored))
    # Both go on identically after the round trip.
    model.feed(m, 2)
    model.feed(restored, 2)
    assert _state_equal(model.state(m), model.state(restored))


def test_fresh_copy_from_config_is_untrained(model: Model) -> None:
    m = model.make()
    model.feed(m, 1)
    fresh = model.fresh(m)
    assert _state_equal(model.state(fresh), model.state(model.make()))
    assert not _state_equal(model.state(fresh), model.state(m))


def test_seeded_determinism(model: Model) -> None:
    a, b = model.make(), model.make()
    model.feed(a, 7)
    model.feed(b, 7)
    assert _state_equal(model.state(a), model.state(b))
    c = model.make()
    model.feed(c, 8)
    assert not _state_equal(model.state(a), model.state(c))


def test_instances_share_no_mutable_state(model: Model) -> None:
    a, b = model.make(), model.make()
    model.feed(a, 3)
    assert _state_equal(model.state(b), model.state(model.make()))


def test_artgrid_copy_is_independent() -> None:
    net = ARTgrid(ARTgridConfig(shape=SHAPE))
    _feed_artgrid(net, 1)
    snap = net.copy()
    before = snap.state_dict()
    _feed_artgrid(net, 2)
    assert _state_equal(before, snap.state_dict())
    assert not _state_equal(before, net.state_dict())
