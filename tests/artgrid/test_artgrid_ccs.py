"""Cluster centre seeking."""

from __future__ import annotations

import numpy as np
import pytest

from service.artgrid import ARTgridConfig, cluster_centres, dissimilarity

CFG = ARTgridConfig(shape=(8, 8)).with_overrides({"ga1.shadow_lmax": 1, "registration": False})


def _grid(cells: list[tuple[int, int]]) -> np.ndarray:
    g = np.zeros((8, 8))
    for r, c in cells:
        g[r, c] = 1.0
    return g


A = _grid([(0, 0), (0, 1)])
B = _grid([(0, 0)])
C = _grid([(7, 7)])


def test_dissimilarity_hand_computed() -> None:
    d = dissimilarity([A, B, C], CFG)
    # m(A, B) = 1 / 2; m(A, C) = m(B, C) = 0
    np.testing.assert_allclose(d, [[0.0, 0.5, 1.0], [0.5, 0.0, 1.0], [1.0, 1.0, 0.0]])


def test_greedy_farthest_point_order() -> None:
    # Sums of dissimilarity: A 1.5, B 1.5, C 2.0 -> C first; then A and B are both at 1 from C,
    # tie to the lower index -> A.
    assert cluster_centres([A, B, C], fraction=1.0, config=CFG) == [2, 0, 1]
    # 12.5 % of 8 inputs is one centre
    assert cluster_centres([A, B, C, A, B, A, B, A], config=CFG) == [2]


def test_validation() -> None:
    with pytest.raises(ValueError, match="fraction"):
        cluster_centres([A], fraction=0.0, config=CFG)
    with pytest.raises(ValueError, match="non-empty"):
        cluster_centres([], config=CFG)
    with pytest.raises(ValueError, match=r"grids\[1\]"):
        cluster_centres([A, np.zeros((3, 3))], config=CFG)


def test_objects_register_the_inputs_as_the_network_does() -> None:
    """Two copies of one shape whose objects sit off the shape's middle: registered on the objects, the copies
    land on different cells, so they are dissimilar; registered on the grid's activity, they coincide."""
    cfg = ARTgridConfig(shape=(10, 10)).with_overrides({"ga1.shadow_lmax": 1, "registration": "centroid"})
    grid = np.zeros((10, 10))
    grid[4:6, 2:8] = 1.0
    left = [(100, 2.5, 5.0, 0.0)]  # the one object listed sits at the shape's left end
    right = [(100, 7.5, 5.0, 0.0)]  # ... and at its right end
    assert dissimilarity([grid, grid], config=cfg)[0, 1] == 0.0
    # By hand: the left copy shifts 3 cells right (cols 5-9), the right one 2 left (cols 0-5): 2 common cells
    # of 10 and 12, so m = 2 / 20 and the dissimilarity is 0.9.
    assert dissimilarity([grid, grid], config=cfg, objects=[left, right])[0, 1] == pytest.approx(0.9)
    # Aligned, the 5-cell gap between the two guesses lies within the window: the copies coincide again.
    aligned = cfg.with_overrides({"registration": "align", "align_window": 5})
    assert dissimilarity([grid, grid], config=aligned, objects=[left, right])[0, 1] == 0.0
    narrow = cfg.with_overrides({"registration": "align", "align_window": 2})
    assert dissimilarity([grid, grid], config=narrow, objects=[left, right])[0, 1] > 0.0
    with pytest.raises(ValueError, match=r"objects\[1\]"):
        cluster_centres([grid, grid], config=cfg, objects=[left, [(100, float("nan"), 0.0, 0.0)]])
    with pytest.raises(ValueError, match="one object list per grid"):
        cluster_centres([grid, grid], config=cfg, objects=[left])
