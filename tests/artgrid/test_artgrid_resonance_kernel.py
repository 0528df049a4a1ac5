"""The resonance the network reports is :func:`resonance` of the grids it compared: one kernel, not copies."""

from __future__ import annotations

import numpy as np
import pytest

from service.artgrid import ARTgrid, ARTgridConfig, dissimilarity, resonance, shadow_transform

CFG = ARTgridConfig(shape=(20, 20)).with_overrides({"registration": False, "rho1": 0.3, "rho2": 0.6})


def _scenes(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        g = np.zeros((20, 20))
        for _ in range(3):
            r, c = rng.integers(2, 16, size=2)
            g[r : r + 3, c : c + 2] = rng.choice([0.5, 1.0])
        out.append(g)
    return out


def _shadowed(grid: np.ndarray, level: int) -> np.ndarray:
    lc = CFG.ga1 if level == 1 else CFG.ga2
    return shadow_transform(grid.astype(np.float32), lc.shadow_alpha, lc.shadow_lmax, lc.shadow_k)


def test_every_reported_resonance_is_resonance_of_input_and_prototype() -> None:
    rng = np.random.default_rng(7)
    net = ARTgrid(CFG)
    for g in _scenes(rng, 12):
        net.learn(g)
    assert net.n_ga1 >= 2 and net.n_ga2 >= 3
    checked = 0
    for probe in _scenes(rng, 6):
        result = net.recognize(probe)
        for level, candidates in ((1, result.ga1_candidates), (2, result.ga2_candidates)):
            seen = _shadowed(probe, level)
            for cand in candidates:
                expected = resonance(seen, net.category(cand.category).prototype)
                assert cand.resonance == pytest.approx(expected, rel=1e-12, abs=1e-15)
                checked += 1
        if result.ga1.category is not None:
            proto = net.category(result.ga1.category).prototype
            assert result.ga1.resonance == pytest.approx(resonance(_shadowed(probe, 1), proto), rel=1e-12)
    assert checked >= 20


def test_cluster_centre_dissimilarity_is_one_minus_resonance() -> None:
    grids = _scenes(np.random.default_rng(3), 5)
    d = dissimilarity(grids, CFG)
    for i, a in enumerate(grids):
        for j, b in enumerate(grids):
            if i != j:
                assert d[i, j] == pytest.approx(1.0 - resonance(_shadowed(a, 1), _shadowed(b, 1)), rel=1e-12)
