"""Kept assignments: an event pairs an input with an MTO once, and keeping the answer changes nothing.

The reference is :func:`pairing` (always computed afresh) and a network run with ``CACHE_PAIRS`` off.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment
from states import assert_same_state

from service.artgrid import ARTgrid, ARTgridConfig
from service.artgrid import mto as mto_module
from service.artgrid.mto import MTO, Objects, assign, learn_mto, learn_mto_reference, pairing
from service.artgrid.ras import mtoc, mtoc_compiled
from service.perception.grid import render
from service.simulation.generator import GeneratorConfig, generate_set

objects_lists = st.lists(st.tuples(st.integers(100, 102), st.floats(-50, 250), st.floats(-50, 250)), max_size=7)


def _objects(items: list[tuple[int, float, float]]) -> Objects:
    return Objects(np.array([t for t, _, _ in items], np.int64),
                   np.array([(x, y, 0.0) for _, x, y in items], np.float64).reshape(-1, 3))


@settings(max_examples=60, deadline=None)
@given(objects_lists, objects_lists, objects_lists)
def test_a_kept_assignment_is_the_fresh_one_and_belongs_to_its_own_mto(
    seen: list[tuple[int, float, float]], first: list[tuple[int, float, float]], second: list[tuple[int, float, float]]
) -> None:
    objects = _objects(seen)
    a = MTO.from_objects(_objects(first))
    b = MTO.from_objects(_objects(second))
    for mto in (a, b, a, b):
        got, fresh = assign(objects, mto), pairing(objects, mto)
        for x, y in zip(got, fresh, strict=True):
            assert x.dtype == y.dtype and np.array_equal(x, y)
            assert not x.flags.writeable
    # An MTO with the same content is another object: it gets its own (equal) answer, never a stale one.
    twin = MTO(a.types.copy(), a.poses.copy(), a.activity.copy())
    assert assign(objects, twin) is not assign(objects, a)


def _numpy_pairing(objects: Objects, mto: MTO) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The assignment over numpy's broadcast matrices (the form the compiled cost pass replaced)."""
    n, e = len(objects), len(mto)
    if n == 0 or e == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0, np.float64)
    with np.errstate(over="ignore"):
        dx = objects.poses[:, 0, None] - mto.poses[None, :, 0]
        dy = objects.poses[:, 1, None] - mto.poses[None, :, 1]
        dist = np.sqrt(dx * dx + dy * dy)
    np.minimum(dist, 1e150, out=dist)
    same = objects.types[:, None] == mto.types[None, :]
    big = (float(dist.max()) + 1.0) * (min(n, e) + 1)
    r, c = linear_sum_assignment(np.where(same, dist, big))
    keep = same[r, c]
    return r[keep].astype(np.intp), c[keep].astype(np.intp), dist[r[keep], c[keep]]


coords = st.one_of(st.floats(-1e3, 1e3), st.floats(-1e300, 1e300), st.floats(-1.0, 1.0))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(100, 102), coords, coords), max_size=8),
       st.lists(st.tuples(st.integers(100, 102), coords, coords), max_size=8))
def test_compiled_costs_pair_exactly_as_the_numpy_matrices(seen: list[tuple[int, float, float]],
                                                           stored: list[tuple[int, float, float]]) -> None:
    objects, mto = _objects(seen), MTO.from_objects(_objects(stored))
    for x, y in zip(pairing(objects, mto), _numpy_pairing(objects, mto), strict=True):
        assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y)
        assert x.tobytes() == y.tobytes()  # bit for bit, not only equal values


def _run(stream: list[tuple[np.ndarray, list[tuple[int, float, float, float]]]], cfg: ARTgridConfig
         ) -> tuple[list[Any], dict[str, Any]]:
    net = ARTgrid(cfg)
    out: list[Any] = []
    for grid, objs in stream:
        out.append(net.recognize(grid, objs))
        out.append(net.learn(grid, objs))
    return out, net.state_dict()


@pytest.mark.parametrize("registration", ["align", "centroid"])
@pytest.mark.parametrize("seed", [0, 1])
def test_perturbed_sets_learn_alike_with_and_without_kept_assignments(
    registration: str, seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    perturbed = generate_set(45, n_families=5, seed=seed, config=GeneratorConfig(p_drop=0.3, p_add=0.3))
    rng = np.random.default_rng(seed)
    stream = []
    for s in perturbed.structures:
        dx, dy = rng.uniform(-8, 8, 2)
        moved = [replace(o, x=o.x + dx, y=o.y + dy) for o in s.objects]
        stream.append((render(moved, size=200), [(o.type, o.x, o.y, o.rotation) for o in moved]))
    cfg = ARTgridConfig().with_overrides({"registration": registration})
    kept_results, kept_state = _run(stream, cfg)
    monkeypatch.setattr(mto_module, "CACHE_PAIRS", False)
    fresh_results, fresh_state = _run(stream, cfg)
    assert kept_results == fresh_results
    assert_same_state(kept_state, fresh_state)
    assert any(r.ga2.resonance < 1.0 for r in kept_results[::2])  # not only exact repeats


def _general(objects: Objects, mto: MTO) -> tuple[np.ndarray, ...]:
    mto_module.PAIR_BY_TYPE = False
    try:
        return pairing(objects, mto)
    finally:
        mto_module.PAIR_BY_TYPE = True


# Whole-cell and repeated coordinates make ties (equal pairings) common; the per-type enumeration must then
# leave the answer to the general solver.
tied = st.one_of(st.integers(0, 4).map(float), st.floats(-1e3, 1e3), st.sampled_from([1e300, -1e300]))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(100, 102), tied, tied), max_size=9),
       st.lists(st.tuples(st.integers(100, 102), tied, tied), max_size=9))
def test_pairing_by_type_is_the_general_assignment(seen: list[tuple[int, float, float]],
                                                   stored: list[tuple[int, float, float]]) -> None:
    objects, mto = _objects(seen), MTO.from_objects(_objects(stored))
    for x, y in zip(pairing(objects, mto), _general(objects, mto), strict=True):
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()


def test_pairing_by_type_leaves_ties_and_large_types_to_the_general_solver() -> None:
    from service.artgrid import kernels

    def poses(*xs: float) -> np.ndarray:
        return np.array([(x, 0.0, 0.0) for x in xs], np.float64)

    # Two inputs of one type at equal distance from two entries (x = 0 and 2 against 1 and 1): a tie.
    assert kernels.typed_pairs(np.array([100, 100]), poses(0, 2), np.array([100, 100]), poses(1, 1)) is None
    # A clear optimum (input 0 -> entry 1, input 1 -> entry 0); an input without a same-type entry stays unpaired.
    got = kernels.typed_pairs(np.array([100, 100, 101]), poses(0, 10, 50), np.array([100, 100, 102]),
                              poses(9, 1, 50))
    assert got is not None
    assert [a.tolist() for a in got] == [[0, 1], [1, 0], [1.0, 1.0]]
    # 8 objects of one type against 8 entries: 40320 pairings, beyond the enumeration's limit.
    rng = np.random.default_rng(0)
    spread = poses(*rng.uniform(0, 100, 8))
    assert kernels.typed_pairs(np.full(8, 100), spread, np.full(8, 100), spread[::-1].copy()) is None


activities = st.one_of(st.floats(0.0, 1.0), st.sampled_from([0.0, 1.0, 0.01, 0.1]))
ramps = st.sampled_from([(8.0, 15.0), (0.0, 1.0), (5.0, 5.5), (2.0, 400.0)])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(100, 102), tied, tied), max_size=9),
       st.lists(st.tuples(st.integers(100, 102), tied, tied, activities), max_size=9), ramps, st.booleans())
def test_compiled_checks_are_the_reference_checks_bit_for_bit(
    seen: list[tuple[int, float, float]], stored: list[tuple[int, float, float, float]],
    ramp: tuple[float, float], by_type: bool
) -> None:
    # Ties (left to the general solver), distances capped at FAR, activities of zero: mtoc_compiled must give
    # mtoc's four floats exactly, keep the pairs assign keeps, and give the same again from the kept pairs.
    mto = MTO(np.array([s[0] for s in stored], np.int64),
              np.array([(x, y, 0.0) for _, x, y, _ in stored], np.float64).reshape(-1, 3),
              np.array([s[3] for s in stored], np.float64))
    reference = mtoc(_objects(seen), mto, *ramp)
    objects = _objects(seen)
    mto_module.PAIR_BY_TYPE = by_type
    try:
        got = mtoc_compiled(objects, mto, *ramp, None, float(mto.activity.sum()))
        again = mtoc_compiled(objects, mto, *ramp, reference[0])
    finally:
        mto_module.PAIR_BY_TYPE = True
    assert np.array(got).tobytes() == np.array(reference).tobytes()
    assert np.array(again).tobytes() == np.array(reference).tobytes()
    for x, y in zip(assign(objects, mto), pairing(objects, mto), strict=True):
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes()


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(-3, 3), max_size=80))
def test_type_counts_are_numpys_unique(types: list[int]) -> None:
    objects = Objects(np.array(types, np.int64), np.zeros((len(types), 3), np.float64))
    kinds, counts = objects.type_counts()
    want_kinds, want_counts = np.unique(np.array(types, np.int64), return_counts=True)
    assert kinds.dtype == want_kinds.dtype and kinds.tobytes() == want_kinds.tobytes()
    assert counts.dtype == want_counts.dtype and counts.tobytes() == want_counts.tobytes()
    assert not kinds.flags.writeable and not counts.flags.writeable


rotations = st.one_of(st.floats(-720.0, 720.0), st.sampled_from([0.0, -0.0, 180.0, -180.0, 359.5]))
# Coordinates with full mantissas too (integer multiples of 2**-30 around 0): products and differences round.
coords = st.one_of(tied, st.integers(0, 2**40).map(lambda k: k * 2.0**-30 - 512.0))
poses = st.tuples(st.integers(100, 102), coords, coords, rotations)


@settings(max_examples=300, deadline=None)
@given(st.lists(poses, max_size=8), st.lists(st.tuples(poses, activities), max_size=8),
       st.sampled_from([0.0, 0.3, 0.5, 1.0]), st.sampled_from([0.0, 1.0, 15.0, 1e300]))
def test_learning_an_mto_on_floats_is_the_numpy_update_bit_for_bit(
    seen: list[tuple[int, float, float, float]], stored: list[tuple[tuple[int, float, float, float], float]],
    beta: float, d_max: float
) -> None:
    # Ties, unmatched and appended objects, rotations across the fold and signed zeros: every array of the new
    # MTO and the index of each input object's entry, byte for byte the numpy form's.
    objects = Objects(np.array([s[0] for s in seen], np.int64),
                      np.array([s[1:] for s in seen], np.float64).reshape(-1, 3))
    mto = MTO(np.array([s[0][0] for s in stored], np.int64),
              np.array([s[0][1:] for s in stored], np.float64).reshape(-1, 3),
              np.array([s[1] for s in stored], np.float64))
    got, where = learn_mto(mto, objects, beta, d_max)
    want, want_where = learn_mto_reference(mto, objects, beta, d_max)
    for a, b in ((got.types, want.types), (got.poses, want.poses), (got.activity, want.activity), (where, want_where)):
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
