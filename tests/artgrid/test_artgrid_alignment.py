"""Alignment-search registration: the shift search, the network scoring and learning at the found shift."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from service.artgrid import ARTgrid, ARTgridConfig, resonance, shadow_transform
from service.artgrid.alignment import best_shift, window_around
from service.artgrid.registration import shift_grid
from service.artgrid.resonance import support_box
from service.simulation.generator import GeneratorConfig, generate_set

SHAPE = (80, 80)
Obj = tuple[int, float, float, float]


def render(objects: list[Obj]) -> np.ndarray:
    """Cubes (type 100) of 8 x 8 and beams (101) of 16 x 8 centred on their poses."""
    g = np.zeros(SHAPE)
    for t, x, y, _ in objects:
        w, h = (8, 8) if t == 100 else (16, 8)
        g[round(y - h / 2): round(y + h / 2), round(x - w / 2): round(x + w / 2)] = 1.0
    return g


# An L of touching blocks with a long beam arm: dropping the arm's far end moves the centroid by several units.
FULL: list[Obj] = [(100, 28.0, 40.0, 0.0), (100, 36.0, 40.0, 0.0), (100, 44.0, 40.0, 0.0), (100, 28.0, 32.0, 0.0),
                   (101, 56.0, 40.0, 0.0), (101, 72.0, 40.0, 0.0)]
DROPPED = FULL[:-1]


def cfg(registration: str, window: int = 12) -> ARTgridConfig:
    return ARTgridConfig(shape=SHAPE, registration=registration, align_window=window)  # type: ignore[arg-type]


def brute_force(level_grid: np.ndarray, prototype: np.ndarray, radius: int) -> tuple[float, tuple[int, int]]:
    """Best resonance over every shift in the window, by the public functions alone; ties to the first found."""
    best = (-1.0, (0, 0))
    for dy, dx in itertools.product(range(-radius, radius + 1), repeat=2):
        m = float(resonance(shift_grid(level_grid, dx, dy), prototype))
        if m > best[0]:
            best = (m, (dx, dy))
    return best


def test_best_shift_finds_the_exhaustive_optimum_and_reports_exact_sums() -> None:
    level = ARTgridConfig().ga1
    proto = shadow_transform(render(FULL), level.shadow_alpha, level.shadow_lmax)
    moved = shadow_transform(shift_grid(render(DROPPED).astype(np.float32), -5, 3), level.shadow_alpha,
                             level.shadow_lmax)
    box = support_box(moved)
    assert box is not None
    shift, inter, kept = best_shift(proto, float(proto.sum(dtype=np.float64)), moved, box,
                                    float(moved.sum(dtype=np.float64)), window_around(8))
    m_best, _ = brute_force(moved, proto, 8)
    there = shift_grid(moved, *shift)
    assert float(resonance(there, proto)) == pytest.approx(m_best, abs=1e-12)
    assert inter == pytest.approx(float(np.minimum(there, proto).sum(dtype=np.float64)), abs=1e-9)
    assert kept == pytest.approx(float(there.sum(dtype=np.float64)), abs=1e-9)
    assert abs(shift[0] - 5) <= 4 and abs(shift[1] + 3) <= 1  # the arm's missing half lets x slide


def test_best_shift_stays_inside_its_window_and_rejects_a_start_outside() -> None:
    proto = np.zeros((20, 20), np.float32)
    proto[2:4, 2:4] = 1.0
    grid = np.zeros((20, 20), np.float32)
    grid[14:16, 14:16] = 1.0
    win = window_around(3)
    shift, inter, _ = best_shift(proto, 4.0, grid, (14, 16, 14, 16), 4.0, win)
    assert shift in win and inter == 0.0 and shift == (0, 0)  # nothing within reach: stay
    with pytest.raises(ValueError, match="outside the window"):
        best_shift(proto, 4.0, grid, (14, 16, 14, 16), 4.0, win, start=(4, 0))


def test_a_member_without_one_block_resonates_at_its_best_shift_and_its_poses_land_on_its_blocks() -> None:
    results = {}
    for mode in ("centroid", "align"):
        net = ARTgrid(cfg(mode))
        net.learn(render(FULL), FULL, sequence=list(range(len(FULL))))
        results[mode] = (net, net.recognize(render(DROPPED), DROPPED))
    net, got = results["align"]
    _, centred = results["centroid"]
    level = net.config.ga1
    # The oracle: the dropped member registered on its centroid, shadowed, tried at every shift.
    c = np.mean([(x, y) for _, x, y, _ in DROPPED], axis=0)
    dx0, dy0 = (int(np.floor(SHAPE[1] / 2 - c[0] + 0.5)), int(np.floor(SHAPE[0] / 2 - c[1] + 0.5)))
    registered = shift_grid(render(DROPPED).astype(np.float32), dx0, dy0)
    shadowed = shadow_transform(registered, level.shadow_alpha, level.shadow_lmax)
    m_best, _ = brute_force(shadowed, net.category(0).prototype, 12)
    assert got.ga1.category == 0 and got.ga1.resonance == pytest.approx(m_best, abs=1e-12)
    assert centred.ga1.resonance < m_best - 0.05
    assert got.recognized and not centred.recognized
    # The stored sequence, taken back to the observation's frame, lies on the five blocks still there.
    for step, obj in zip(got.assembly[:5], DROPPED, strict=True):
        assert abs(step.x - got.offset[0] - obj[1]) <= 0.5 and abs(step.y - got.offset[1] - obj[2]) <= 0.5
    misses = [abs(s.x - centred.offset[0] - o[1]) for s, o in zip(centred.assembly[:5], DROPPED, strict=False)]
    assert not misses or max(misses) > 2.0  # centroid registration puts them where the centroid moved


def test_learning_moves_the_prototype_toward_the_aligned_input() -> None:
    net = ARTgrid(cfg("align"))
    first = net.learn(render(FULL), FULL)
    before = net.category(0).prototype.copy()
    res = net.learn(render(DROPPED), DROPPED)
    assert res.ga1.category == 0 and not res.ga1.created
    # Aligned, the member's blocks lie where the full structure's did: the same total offset.
    assert res.offset == first.offset
    after = net.category(0).prototype
    dx, dy = (int(v) for v in first.offset)

    def frame(objs: list[Obj]) -> np.ndarray:
        return shift_grid(render(objs).astype(np.float32), dx, dy) > 0

    # Where the five remaining blocks lie the prototype keeps 1; the missing block fades.
    assert (before[frame(DROPPED)] == 1.0).all() and (after[frame(DROPPED)] == 1.0).all()
    assert (after[frame(FULL[-1:])] < 1.0).all()


def test_window_zero_is_centroid_registration_array_for_array_and_align_replays_exactly() -> None:
    s = generate_set(14, n_families=3, seed=2, config=GeneratorConfig(p_drop=0.3, p_add=0.3))
    def states(config: ARTgridConfig) -> dict[str, object]:
        net = ARTgrid(config)
        for st in s.structures:
            net.learn(st.grid, st.mto)
        return net.state_dict()

    def same(a: dict[str, object], b: dict[str, object]) -> bool:
        keys = set(a) - {"config"}
        return keys == set(b) - {"config"} and all(
            np.array_equal(np.asarray(a[k]), np.asarray(b[k])) if isinstance(a[k], np.ndarray) else a[k] == b[k]
            for k in keys
        )

    centroid = states(ARTgridConfig(registration="centroid"))
    assert same(states(ARTgridConfig(registration="align", align_window=0)), centroid)
    aligned = states(ARTgridConfig())
    assert same(states(ARTgridConfig()), aligned)
    assert not same(aligned, centroid)


def test_registration_config_values_and_memories_learned_before_alignment() -> None:
    assert ARTgridConfig().registration == "align" and ARTgridConfig().align_window == 12
    assert ARTgridConfig(registration=True).registration == "centroid"  # type: ignore[arg-type]
    assert ARTgridConfig(registration=False).registration == "none"  # type: ignore[arg-type]
    # Stored configurations: the old bool, or no field at all, load as centroid registration.
    assert ARTgridConfig.from_dict({"registration": True}).registration == "centroid"
    assert ARTgridConfig.from_dict({}).registration == "centroid"
    cfg2 = ARTgridConfig(registration="align", align_window=5)
    assert ARTgridConfig.from_dict(cfg2.to_dict()) == cfg2
    for bad in ({"registration": "middle"}, {"align_window": -1}, {"align_window": 49}, {"align_window": 2.5}):
        with pytest.raises(ValueError, match=r"registration|align_window"):
            ARTgridConfig(**bad)  # type: ignore[arg-type]


def test_align_policy_2_prefers_committed_children_and_a_config_without_the_field_replays_policy_1() -> None:
    s = generate_set(45, n_families=5, seed=0, config=GeneratorConfig(p_drop=0.2, p_add=0.2))

    def learned(config: ARTgridConfig) -> tuple[list[int | None], dict[str, object]]:
        net = ARTgrid(config)
        got = [net.learn(st.grid, st.mto).ga2.category for st in s.structures]
        return got, net.state_dict()

    first, state1 = learned(ARTgridConfig(align_policy=1))
    newest, _ = learned(ARTgridConfig())
    assert ARTgridConfig().align_policy == 2
    # The two rules choose differently for some members of this set (a committed child over a newer sibling).
    assert first != newest
    # A stored configuration written before the field existed replays as it learned: policy 1, event for event.
    stored = dict(state1["config"])  # type: ignore[call-overload]
    del stored["align_policy"]
    replayed, state = learned(ARTgridConfig.from_dict(stored))
    assert replayed == first
    assert all(np.array_equal(np.asarray(state[k]), np.asarray(v)) for k, v in state1.items() if k != "config")
