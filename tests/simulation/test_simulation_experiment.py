"""The experiment harness's treatment of inputs."""

from __future__ import annotations

import numpy as np

from service.perception.objects import SceneObject
from service.simulation.experiment import _centred
from service.simulation.generator import Structure, StructureSet


def test_fuzzy_baseline_is_centred_like_the_network() -> None:
    # One object at x = 99.5 on a 200-wide grid: the network's registration shifts by
    # floor(100 - 99.5 + 0.5) = 1 column, so the active cell in column 99 lands in column 100.
    grid = np.zeros((200, 200), np.float32)
    grid[100, 99] = 1.0
    st = Structure(family=0, objects=(SceneObject(100, 99.5, 100.0, 0.0),), parents=(-1,), grid=grid)
    (x,) = _centred(StructureSet(structures=(st,), families=(), seed=0))
    expected = np.zeros((200, 200))
    expected[100, 100] = 1.0
    assert np.array_equal(x, expected.reshape(-1))
