"""The bounded search against the exhaustive reference search, and the kernels' bounds.

The bounded search (block-sum and object-distance bounds, compiled kernels, lazy reads) must
return exactly what the exhaustive search returns: the same winners, candidates, scores and so
the same memory, learn after learn, in every configuration that changes the search.
"""

from __future__ import annotations

import itertools
from dataclasses import replace
from typing import Any

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from states import assert_same_state

from service.artgrid import ARTgrid, ARTgridConfig, kernels, mtoc, shadow_transform
from service.artgrid.mto import MTO, Objects
from service.artgrid.quantize import quantize
from service.artgrid.ras import type_share
from service.artgrid.shadow import shadow_transforms

SHAPE = (44, 37)  # not a multiple of the block side: partial blocks on both axes
FAST = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])

Obj = tuple[int, float, float, float]


@st.composite
def scenes(draw: Any) -> tuple[np.ndarray, list[Obj]]:
    """A few filled rectangles on a family's layout, each with an object near its centre."""
    family = draw(st.integers(0, 3))
    rng = np.random.default_rng(family)
    grid = np.zeros(SHAPE, np.float32)
    objs: list[Obj] = []
    for _ in range(int(rng.integers(1, 5))):
        r, c = int(rng.integers(0, SHAPE[0] - 12)), int(rng.integers(0, SHAPE[1] - 12))
        dr, dc = draw(st.integers(-2, 2)), draw(st.integers(-2, 2))
        r, c = min(max(r + dr, 0), SHAPE[0] - 12), min(max(c + dc, 0), SHAPE[1] - 12)
        value = draw(st.sampled_from([1.0, 0.75, 0.5]))
        grid[r:r + 12, c:c + 12] = np.maximum(grid[r:r + 12, c:c + 12], value)
        kind = int(rng.integers(100, 104)) if draw(st.booleans()) else draw(st.integers(100, 103))
        objs.append((kind, c + 6 + draw(st.floats(-9, 9)), r + 6 + draw(st.floats(-9, 9)), 0.0))
    if draw(st.booleans()):
        objs = objs[: draw(st.integers(0, len(objs)))]
    return grid, objs


configs = st.fixed_dictionaries({
    "choice": st.sampled_from(["score", "fuzzy"]),
    "flat": st.booleans(),
    "registration": st.sampled_from(["none", "centroid", "align"]),
    "align_window": st.integers(0, 5),
    "ga1.vigilance": st.sampled_from([0.3, 0.58, 0.8, 0.9]),
    "ga2.vigilance": st.sampled_from([0.5, 0.81, 0.95, 0.99]),
    "ga1.shadow_lmax": st.integers(1, 4),
    "ga2.shadow_lmax": st.integers(1, 3),
    "ga2.law": st.sampled_from(["proportional", "fuzzy"]),
    "ga1.ras_weights": st.sampled_from([(0.4, 0.2, 0.2, 0.2), (0.25, 0.25, -0.25, 0.25), (-0.1, 0.5, 0.2, 0.2)]),
    "ga1.ras_limit": st.sampled_from([0.0, 0.3, 1.0]),
    "ga1.d_min": st.sampled_from([0.0, 2.0]),
    "ga1.d_max": st.sampled_from([3.0, 8.0]),
})


@FAST
@given(configs, st.lists(scenes(), min_size=8, max_size=30), scenes())
def test_bounded_search_returns_exactly_what_the_exhaustive_search_returns(
    overrides: dict[str, Any], stream: list[tuple[np.ndarray, list[Obj]]], probe: tuple[np.ndarray, list[Obj]]
) -> None:
    cfg = ARTgridConfig(shape=SHAPE).with_overrides(overrides)
    fast, reference = ARTgrid(cfg), ARTgrid(cfg)
    reference.exhaustive_search = True
    for grid, objs in stream:
        assert fast.recognize(grid, objs) == reference.recognize(grid, objs)
        assert fast.learn(grid, objs) == reference.learn(grid, objs)
    for grid, objs in [*stream, probe]:
        assert fast.recognize(grid, objs) == reference.recognize(grid, objs)
    assert_same_state(fast.state_dict(), reference.state_dict())
    # A memory loaded from its state searches alike too (the bounds' bookkeeping is rebuilt).
    loaded = ARTgrid.from_state(fast.state_dict())
    assert loaded.recognize(*probe) == reference.recognize(*probe)


def _family_stream(seed: int, count: int) -> list[tuple[np.ndarray, list[Obj]]]:
    """Jittered variants of three families of blocks, some with a block left out: many close categories."""
    rng = np.random.default_rng(seed)
    families = [[(int(rng.integers(100, 104)), int(rng.integers(4, SHAPE[1] - 12)), int(rng.integers(4, SHAPE[0] - 12)))
                 for _ in range(int(rng.integers(2, 5)))] for _ in range(3)]
    out = []
    for j in range(count):
        grid = np.zeros(SHAPE, np.float32)
        objs: list[Obj] = []
        for kind, c, r in families[j % 3]:
            if rng.random() < 0.15:
                continue
            c2 = int(np.clip(c + rng.integers(-2, 3), 0, SHAPE[1] - 8))
            r2 = int(np.clip(r + rng.integers(-2, 3), 0, SHAPE[0] - 8))
            grid[r2:r2 + 8, c2:c2 + 8] = 1.0
            objs.append((kind, c2 + 4.0 + float(rng.normal(0, 1)), r2 + 4.0 + float(rng.normal(0, 1)), 0.0))
        if not grid.any():
            grid[0:4, 0:4] = 1.0
        out.append((grid, objs))
    return out


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["score", "fuzzy"]), st.booleans(),
       st.sampled_from(["centroid", "align"]))
def test_bounded_search_equals_the_exhaustive_one_on_close_families(seed: int, choice: str, flat: bool,
                                                                   registration: str) -> None:
    cfg = ARTgridConfig(shape=SHAPE).with_overrides({
        "choice": choice, "flat": flat, "registration": registration, "align_window": 4,
        "ga1.vigilance": 0.85, "ga2.vigilance": 0.97,
    })
    fast, reference = ARTgrid(cfg), ARTgrid(cfg)
    reference.exhaustive_search = True
    stream = _family_stream(seed, 40)
    for grid, objs in stream:
        assert fast.learn(grid, objs) == reference.learn(grid, objs)
    for grid, objs in _family_stream(seed + 1, 12):
        assert fast.recognize(grid, objs) == reference.recognize(grid, objs)
    assert_same_state(fast.state_dict(), reference.state_dict())


def test_exhaustive_search_is_a_switch_of_the_network_not_of_its_state() -> None:
    net = ARTgrid(ARTgridConfig(shape=SHAPE))
    assert net.exhaustive_search is False
    net.exhaustive_search = True
    assert net.copy().exhaustive_search is True
    assert ARTgrid.from_state(net.state_dict()).exhaustive_search is False


quantised = arrays(np.float32, SHAPE, elements=st.one_of(st.just(0.0), st.floats(0.0, 1.0, width=32))).map(quantize)


@FAST
@given(st.lists(quantised, min_size=1, max_size=5), quantised, st.data())
def test_kernels_sum_exactly_and_block_bounds_hold(stack: list[np.ndarray], grid: np.ndarray, data: Any) -> None:
    weights = np.ascontiguousarray(np.stack(stack))
    rows = np.array(data.draw(st.lists(st.integers(0, len(stack) - 1), max_size=6)), np.int64)
    r0 = data.draw(st.integers(0, SHAPE[0] - 1))
    c0 = data.draw(st.integers(0, SHAPE[1] - 1))
    box = (r0, data.draw(st.integers(r0 + 1, SHAPE[0])), c0, data.draw(st.integers(c0 + 1, SHAPE[1])))
    inside = np.zeros_like(grid)
    inside[box[0]:box[1], box[2]:box[3]] = grid[box[0]:box[1], box[2]:box[3]]
    # Reference: plain float64 sums over the whole grid.
    expected = [float(np.minimum(weights[j].astype(np.float64), inside.astype(np.float64)).sum()) for j in rows]
    assert kernels.intersect_rows(weights, rows, inside, box).tolist() == expected
    blocks = np.stack([kernels.block_sums(w, (0, SHAPE[0], 0, SHAPE[1])) for w in weights])
    for w, b in zip(weights, blocks, strict=True):
        assert b.sum() == float(w.astype(np.float64).sum())
    bounds = kernels.block_bounds(blocks, rows, kernels.block_sums(inside, box), box)
    assert all(b >= e for b, e in zip(bounds.tolist(), expected, strict=True))


def test_block_bound_is_tight_when_one_side_dominates_each_block() -> None:
    w = np.zeros(SHAPE, np.float32)
    w[:8, :8] = 0.5
    grid = np.zeros(SHAPE, np.float32)
    grid[:8, :8] = 1.0
    grid[8:16, 8:16] = 1.0
    box = (0, 16, 0, 16)
    bound = kernels.block_bounds(kernels.block_sums(w, (0, 20, 0, 21))[None], np.array([0], np.int64),
                                 kernels.block_sums(grid, box), box)
    assert bound.tolist() == [32.0]  # 64 cells of min(0.5, 1)


class _Stored:
    """The arrays object_bounds reads, for MTOs given directly (as a level keeps them)."""

    def __init__(self, mtos: list[MTO]) -> None:
        width = max([len(m) for m in mtos] + [1])
        kinds = sorted({int(t) for m in mtos for t in m.types})
        self.type_cols = {t: i for i, t in enumerate(kinds)}
        self.obj_types = np.zeros((len(mtos), width), np.int64)
        self.obj_x = np.zeros((len(mtos), width))
        self.obj_y = np.zeros((len(mtos), width))
        self.obj_act = np.zeros((len(mtos), width))
        self.obj_count = np.array([len(m) for m in mtos], np.int64)
        self.act_total = np.array([float(m.activity.sum()) for m in mtos])
        self.type_act = np.zeros((len(mtos), len(kinds)))
        for j, m in enumerate(mtos):
            e = len(m)
            self.obj_types[j, :e], self.obj_act[j, :e] = m.types, m.activity
            self.obj_x[j, :e], self.obj_y[j, :e] = m.poses[:, 0], m.poses[:, 1]
            for t, a in m.type_activity().items():
                self.type_act[j, self.type_cols[t]] = a


kinds_ = st.integers(1, 3)
coord = st.floats(0, 30)
entries = st.lists(st.tuples(kinds_, coord, coord, st.floats(0.0, 1.0)), max_size=6)
inputs = st.lists(st.tuples(kinds_, coord, coord), min_size=1, max_size=6)


@settings(max_examples=150, deadline=None)
@given(st.lists(entries, min_size=1, max_size=4), inputs, st.sampled_from([(0.0, 5.0), (8.0, 15.0), (2.0, 3.0)]))
def test_object_bounds_hold_over_the_exact_checks(stored: list[list[tuple[int, float, float, float]]],
                                                  given_objs: list[tuple[int, float, float]],
                                                  ramp: tuple[float, float]) -> None:
    mtos = [MTO(np.array([e[0] for e in s], np.int64), np.array([[e[1], e[2], 0.0] for e in s]).reshape(-1, 3),
                np.array([e[3] for e in s], np.float64)) for s in stored]
    objs = Objects(np.array([o[0] for o in given_objs], np.int64), np.array([[o[1], o[2], 0.0] for o in given_objs]))
    level = _Stored(mtos)
    got = kernels.object_bounds(level, np.arange(len(mtos), dtype=np.int64), objs.types, objs.poses, *ramp)
    for row, mto in zip(got.tolist(), mtos, strict=True):
        exact = mtoc(objs, mto, *ramp)
        assert row[0] == type_share(objs, mto)
        for bound, value in zip(row[1:], exact[1:], strict=True):
            assert bound >= value - 1e-12


def _shadow_by_definition(grid: np.ndarray, alpha: float, lmax: int, k: int) -> np.ndarray:
    """Eq. 4-5 cell by cell: a zero cell takes max over sources of I * alpha / d**k for 1 <= d < lmax."""
    out = grid.astype(np.float64).copy()
    sources = list(zip(*np.nonzero(grid), strict=True))
    for r, c in itertools.product(range(grid.shape[0]), range(grid.shape[1])):
        if grid[r, c] != 0:
            continue
        best = 0.0
        for sr, sc in sources:
            d = abs(sr - r) + abs(sc - c)
            if 1 <= d < lmax:
                best = max(best, float(grid[sr, sc]) * float(np.float32(alpha / d**k)))
        out[r, c] = best
    return out


@settings(max_examples=25, deadline=None)
@given(arrays(np.float32, (9, 11), elements=st.sampled_from([0.0, 0.0, 0.0, 0.5, 1.0])),
       st.lists(st.tuples(st.floats(0, 1), st.integers(1, 6), st.sampled_from([1, 2])), min_size=1, max_size=3))
def test_shared_dilations_give_each_level_its_own_transform(grid: np.ndarray,
                                                             specs: list[tuple[float, int, int]]) -> None:
    together = shadow_transforms(grid, specs)
    for (alpha, lmax, k), (shadowed, (r0, r1, c0, c1)) in zip(specs, together, strict=True):
        np.testing.assert_allclose(shadowed, _shadow_by_definition(grid, alpha, lmax, k), rtol=0, atol=1e-7)
        np.testing.assert_array_equal(shadowed, shadow_transform(grid, alpha, lmax, k))
        outside = shadowed.copy()
        outside[r0:r1, c0:c1] = 0
        assert not outside.any()


@settings(max_examples=40, deadline=None)
@given(arrays(np.float32, st.tuples(st.integers(1, 30), st.integers(1, 30)),
              elements=st.one_of(st.just(0.0), st.just(0.0), st.floats(0, 1, width=32))),
       st.lists(st.tuples(st.floats(0, 1), st.integers(1, 11), st.sampled_from([1, 2])), min_size=1, max_size=3))
def test_shadow_levels_give_the_transforms_with_their_support_and_sum(grid: np.ndarray,
                                                                      specs: list[tuple[float, int, int]]) -> None:
    from service.artgrid.resonance import support_box
    from service.artgrid.shadow import shadow_levels

    grid = quantize(grid)
    box = support_box(grid)
    if box is None:
        return
    for (shadowed, window), (got, got_box, got_norm) in zip(shadow_transforms(grid, specs),
                                                            shadow_levels(grid, specs, box), strict=True):
        assert got.tobytes() == shadowed.tobytes()
        r0, r1, c0, c1 = window
        inner = support_box(shadowed[r0:r1, c0:c1])
        assert inner is not None  # the input's own cells stay
        assert got_box == (inner[0] + r0, inner[1] + r0, inner[2] + c0, inner[3] + c0) == support_box(shadowed)
        assert got_norm == float(shadowed.astype(np.float64).sum())


@FAST
@given(quantised, quantised, st.integers(0, 6), st.integers(-4, 4), st.integers(-4, 4), st.data())
def test_compiled_alignment_search_equals_the_python_one(weight: np.ndarray, raw: np.ndarray, radius: int,
                                                         sx: int, sy: int, data: Any) -> None:
    # Inputs near the edges: parts of the input leave the grid at some shifts of the window.
    from service.artgrid.alignment import best_shift, best_shift_compiled, window_around
    from service.artgrid.resonance import support_box

    grid = raw.copy()
    if data.draw(st.booleans()):
        grid[:, : data.draw(st.integers(0, SHAPE[1] - 1))] = 0.0
    box = support_box(grid)
    if box is None:
        return
    norm = float(grid.astype(np.float64).sum())
    w_norm = float(weight.astype(np.float64).sum())
    window = window_around(radius, (sx, sy) if radius else (0, 0))
    if (0, 0) not in window:
        return
    runs = kernels.spans(grid, box)
    # The runs cover exactly the nonzero cells of the box.
    covered = np.zeros(SHAPE, bool)
    for r, a, b in runs.tolist():
        covered[r, a:b] = True
    assert np.array_equal(covered, grid != 0)
    expected = best_shift(weight, w_norm, grid, box, norm, window)
    assert best_shift_compiled(weight, w_norm, grid, box, runs, norm, window) == expected
    start = float(np.minimum(weight.astype(np.float64), grid.astype(np.float64)).sum())
    assert kernels.intersect_spans(weight[None], np.zeros(1, np.int64), grid, runs).tolist() == [start]
    assert kernels.intersect_span(weight, grid, runs) == start
    assert best_shift_compiled(weight, w_norm, grid, box, runs, norm, window, start) == expected


@FAST
@given(st.lists(quantised, min_size=1, max_size=7), quantised, st.integers(1, 4), st.booleans(), st.data())
def test_compiled_choice_of_candidates_to_align_equals_its_python_form(stack: list[np.ndarray], grid: np.ndarray,
                                                                       want: int, fuzzy: bool, data: Any) -> None:
    # The alignment's choice, step by step as the bounded search made it in Python: candidates in the order of
    # np.lexsort((rows, -first_top)), each read at (0, 0), kept by (-key, row) until the next one's first_top falls
    # below the last kept key; then each kept one aligned by the compass search. Keys drawn from few values, so
    # that ties (broken by row) happen; rows in any order.
    from service.artgrid.alignment import align_candidates, best_shift, window_around
    from service.artgrid.resonance import support_box

    box = support_box(grid)
    if box is None:
        return
    n = len(stack)
    weights = np.stack(stack)
    rows = np.array(data.draw(st.permutations(range(n))), np.int64)
    norms = np.array([float(weights[r].astype(np.float64).sum()) for r in rows.tolist()])
    first_top = np.array(data.draw(st.lists(st.sampled_from([0.2, 0.5, 0.5, 0.9, 2.0]), min_size=n, max_size=n)))
    r_type = np.array(data.draw(st.lists(st.sampled_from([-0.5, 0.0, 0.25]), min_size=n, max_size=n)))
    alpha, limit = 0.001, 0.3
    norm = float(grid.astype(np.float64).sum())
    window = window_around(data.draw(st.integers(0, 3)), candidates=want)
    read, picked = align_candidates(weights, rows, first_top, r_type, norms, fuzzy, alpha, limit, grid, box,
                                    kernels.spans(grid, box), norm, window)

    expect_read: list[list[float]] = []
    chosen: list[tuple[float, int, int]] = []
    for k in np.lexsort((rows, -first_top)).tolist():
        if len(chosen) == want and first_top[k] < -chosen[-1][0]:
            break
        inter = float(np.minimum(weights[rows[k]].astype(np.float64), grid.astype(np.float64)).sum())
        expect_read.append([k, inter])
        m0 = inter / (norm + norms[k] - inter)
        first = inter / (alpha + norms[k]) if fuzzy else m0 + limit * r_type[k] * (1.0 - m0)
        chosen.append((-first, int(rows[k]), k))
        chosen.sort()
        del chosen[want:]
    expect_picked = []
    for _, row, k in chosen:
        (dx, dy), inter, kept = best_shift(weights[row], norms[k], grid, box, norm, window)
        expect_picked.append([k, dx, dy, inter, kept])
    assert read.tolist() == expect_read
    assert picked.tolist() == expect_picked


def _shadow_by_cv2(grid: np.ndarray, alpha: float, lmax: int, k: int) -> np.ndarray:
    """The previous implementation: ``lmax - 1`` cv2 dilations by the cross, then numpy max / where / quantise."""
    import cv2

    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    src = grid.astype(np.float32)
    if lmax <= 1:
        return quantize(src)
    halo = np.zeros_like(src)
    dilated = src
    for d in range(1, lmax):
        dilated = np.asarray(cv2.dilate(dilated, cross, borderType=cv2.BORDER_CONSTANT, borderValue=0), np.float32)
        np.maximum(halo, np.float32(alpha / d**k) * dilated, out=halo)
    return quantize(np.where(src != 0, src, halo))


@settings(max_examples=40, deadline=None)
@given(arrays(np.float32, st.tuples(st.integers(1, 30), st.integers(1, 30)),
              elements=st.one_of(st.just(0.0), st.floats(0, 1, width=32))),
       st.lists(st.tuples(st.floats(0, 1), st.integers(1, 11), st.sampled_from([1, 2])), min_size=1, max_size=3))
def test_compiled_shadow_equals_the_cv2_dilations_bit_for_bit(grid: np.ndarray,
                                                               specs: list[tuple[float, int, int]]) -> None:
    # Arbitrary activities (not only 0 / 0.5 / 1), halos reaching the grid's edges: the memory a log replays to
    # depends on every bit of the transform.
    grid = quantize(grid)
    for (alpha, lmax, k), (shadowed, _) in zip(specs, shadow_transforms(grid, specs), strict=True):
        assert shadowed.dtype == np.float32
        np.testing.assert_array_equal(shadowed.view(np.uint32), _shadow_by_cv2(grid, alpha, lmax, k).view(np.uint32))


@settings(max_examples=60, deadline=None)
@given(arrays(np.float32, st.tuples(st.integers(1, 40), st.integers(1, 40)),
              elements=st.one_of(st.just(0.0), st.floats(0, 1, width=32))),
       st.data(),
       st.lists(st.tuples(st.floats(0, 1), st.integers(1, 11), st.sampled_from([1, 2])), min_size=1, max_size=3))
def test_compiled_shadow_of_a_small_support_equals_the_cv2_dilations_bit_for_bit(
        grid: np.ndarray, data: st.DataObject, specs: list[tuple[float, int, int]]) -> None:
    # The activity kept to a box inside the grid (with -0.0 cells around it, or +0.0): the transforms are made on a
    # window of that box grown by the halo's reach; what lies beyond must be what the whole-grid dilations give.
    from service.artgrid.resonance import support_box
    from service.artgrid.shadow import shadow_levels

    rows, cols = grid.shape
    r0 = data.draw(st.integers(0, rows - 1))
    r1 = data.draw(st.integers(r0 + 1, rows))
    c0 = data.draw(st.integers(0, cols - 1))
    c1 = data.draw(st.integers(c0 + 1, cols))
    small = np.full_like(grid, -0.0) if data.draw(st.booleans()) else np.zeros_like(grid)
    small[r0:r1, c0:c1] = quantize(grid[r0:r1, c0:c1])
    box = support_box(small)
    assume(box is not None)
    together = shadow_transforms(small, specs)
    levels = shadow_levels(small, specs, box)
    for (alpha, lmax, k), (shadowed, _), (got, _, _) in zip(specs, together, levels, strict=True):
        expected = _shadow_by_cv2(np.where(small == 0, np.float32(0), small), alpha, lmax, k).view(np.uint32)
        np.testing.assert_array_equal(shadowed.view(np.uint32), expected)
        np.testing.assert_array_equal(got.view(np.uint32), expected)


@settings(max_examples=40, deadline=None)
@given(arrays(np.float32, st.tuples(st.integers(1, 30), st.integers(1, 30)),
              elements=st.one_of(st.just(0.0), st.floats(0, 1, width=32))),
       arrays(np.bool_, (30, 30)),
       st.lists(st.tuples(st.floats(0, 1), st.integers(1, 11), st.sampled_from([1, 2])), min_size=1, max_size=3))
def test_compiled_shadow_takes_negative_zeros_for_zeros(grid: np.ndarray, negative: np.ndarray,
                                                        specs: list[tuple[float, int, int]]) -> None:
    # -0.0 lies in [0, 1], so a grid may carry it. Such a cell is a zero cell: it takes the halo, and what the
    # dilations carry out of it (-0.0 times b(d)) never raises a halo, whichever way the kernel takes its maxima.
    grid = quantize(grid)
    assume(bool((grid != 0).any()))
    signed = grid.copy()
    signed[(grid == 0) & negative[:grid.shape[0], :grid.shape[1]]] = -0.0
    assume(bool(np.signbit(signed).any()))
    for (plain, _), (got, _) in zip(shadow_transforms(grid, specs), shadow_transforms(signed, specs), strict=True):
        np.testing.assert_array_equal(got.view(np.uint32), plain.view(np.uint32))


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1), st.lists(st.tuples(st.integers(99, 104), coord, coord), min_size=1, max_size=7))
def test_compiled_type_bounds_equal_the_numpy_ones_bit_for_bit(seed: int,
                                                                given_objs: list[tuple[int, float, float]]) -> None:
    net = ARTgrid(ARTgridConfig(shape=SHAPE).with_overrides({"ga1.vigilance": 0.85, "ga2.vigilance": 0.97}))
    for grid, objs in _family_stream(seed, 30):
        net.learn(grid, objs)
    # Types 99 and 104 are never stored: they have no column in the level's per-type arrays.
    objs = Objects(np.array([o[0] for o in given_objs], np.int64), np.array([[o[1], o[2], 0.0] for o in given_objs]))
    for level in (net._ga1, net._ga2):
        rows = np.arange(level.size, dtype=np.int64)[::-1].copy()
        share, upper = level._type_bounds(rows, objs)
        got = kernels.type_bounds(level, rows, objs.type_counts())
        assert got.shape == (4, level.size)
        for column, expected in zip(got, (share, *upper), strict=True):
            assert column.tobytes() == expected.tobytes()


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (4, 9), elements=st.floats(0.0, 1.0)), arrays(np.float64, 9, elements=st.floats(0.0, 1.0)),
       st.tuples(*[st.floats(-2.0, 2.0)] * 4), st.floats(0.0, 1.0))
def test_compiled_type_keys_equal_the_numpy_form_bit_for_bit(bounds: np.ndarray, m_top: np.ndarray, v: Any,
                                                             limit: float) -> None:
    r = v[0] * (2.0 * bounds[0] - 1.0)
    for vi, ub in zip(v[1:], bounds[1:], strict=True):
        r = r + (vi * (2.0 * ub - 1.0) if vi >= 0 else abs(vi))
    key = m_top + limit * r * (1.0 - m_top) + 1e-9
    got = kernels.type_keys(bounds, m_top, v, limit)
    assert got[0].tobytes() == r.tobytes()
    assert got[1].tobytes() == key.tobytes()


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**32 - 1), st.tuples(*[st.floats(-2.0, 2.0)] * 4), st.floats(0.0, 1.0), st.booleans())
def test_compiled_search_bounds_equal_the_numpy_form_bit_for_bit(seed: int, v: Any, limit: float,
                                                                 with_objects: bool) -> None:
    from service.artgrid.level import _Bounded, search_bounds_reference
    from service.artgrid.network import _Prepared

    # RAS weights of either sign (a negative one adds |v_i|), scaled to sum |v_i| = 1 as a level takes them.
    scale = sum(abs(x) for x in v)
    assume(scale > 1e-3)
    v = tuple(x / scale for x in v)
    net = ARTgrid(ARTgridConfig(shape=SHAPE).with_overrides({"ga1.vigilance": 0.85, "ga2.vigilance": 0.97}))
    stream = _family_stream(seed, 30)
    for grid, objs in stream:
        net.learn(grid, objs)
    cfg = net.config
    for grid, objs in stream[::7]:
        prep = _Prepared(net, grid, objs if with_objects else [])
        for number, level, lc in ((1, net._ga1, cfg.ga1), (2, net._ga2, cfg.ga2)):
            lc = replace(lc, ras_weights=v, ras_limit=limit)
            f = prep.frame(number, (1, -2))
            rows = np.arange(level.size, dtype=np.intp)[::-1].copy()
            top, norms, m_top, share, gain, bound = search_bounds_reference(level, rows, f.grid, f.box, f.norm,
                                                                            f.objects, lc)
            got = _Bounded(level, rows, f.grid, f.box, f.norm, f.objects, lc, cfg.choice, cfg.choice_alpha)
            for mine, want in ((got.top, top), (got.norms, norms), (got.m_top, m_top), (got.share, share),
                               (np.array(got.gain_top), gain), (got.bound, bound)):
                assert mine.tobytes() == want.tobytes()


@settings(max_examples=200, deadline=None)
@given(arrays(np.float32, st.tuples(st.integers(1, 30), st.integers(1, 30)),
              elements=st.one_of(st.just(0.0), st.integers(0, 2**24).map(lambda k: k * 2.0**-24))),
       st.data())
def test_block_sums_are_the_numpy_block_sums(grid: np.ndarray, data: st.DataObject) -> None:
    rows, cols = grid.shape
    r0 = data.draw(st.integers(0, rows - 1))
    r1 = data.draw(st.integers(r0 + 1, rows))
    c0 = data.draw(st.integers(0, cols - 1))
    c1 = data.draw(st.integers(c0 + 1, cols))
    inside = np.zeros_like(grid)
    inside[r0:r1, c0:c1] = grid[r0:r1, c0:c1]
    # The numpy form: pad to whole blocks, then sum each block in float64.
    br, bc = kernels.block_shape(grid.shape)
    padded = np.zeros((br * kernels.BLOCK, bc * kernels.BLOCK), np.float64)
    padded[:rows, :cols] = inside
    want = padded.reshape(br, kernels.BLOCK, bc, kernels.BLOCK).sum(axis=(1, 3))
    assert kernels.block_sums(grid, (r0, r1, c0, c1)).tobytes() == want.tobytes()
