"""The bounded search's compiled score-mode loop (``_Bounded.run_compiled``) against its Python form.

Both take the candidates in the order of their m' bounds (rows in any order; the Python loop breaks ties by row,
the compiled one takes them in candidate order), read and score them exactly until no further one can enter the
reported places, and must report the same candidates with the same floats. Where a candidate's per-type pairing
is ambiguous the compiled loop hands it back to the general assignment and goes on; the pairs it keeps on the input
must be the assignment's own.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from states import assert_same_state

from service.artgrid import ARTgrid, ARTgridConfig, level
from service.artgrid.alignment import window_around
from service.artgrid.config import LevelConfig
from service.artgrid.level import Level, _Bounded
from service.artgrid.mto import MTO, Objects, kept_pairs, pairing
from service.artgrid.quantize import quantize
from service.artgrid.resonance import support_box

SHAPE = (30, 26)


@contextmanager
def counted_fallbacks() -> Iterator[list[int]]:
    """Counts the compiled loop's hand-backs to the general assignment (its calls of ``mtoc_compiled``)."""
    calls = [0]
    names = vars(level)
    original = names["mtoc_compiled"]

    def spy(*args: Any, **kwargs: Any) -> Any:
        calls[0] += 1
        return original(*args, **kwargs)

    names["mtoc_compiled"] = spy
    try:
        yield calls
    finally:
        names["mtoc_compiled"] = original


# Few distinct prototypes and MTOs, so that bounds and scores tie (broken by row); twin objects (one type, one
# place) make the per-type pairing ambiguous.
def _prototype(seed: int, dx: int = 0, dy: int = 0) -> np.ndarray:
    """Blocks of a layout ``seed``, moved by ``(dx, dy)`` (clipped to the grid)."""
    rng = np.random.default_rng(seed)
    grid = np.zeros(SHAPE, np.float32)
    for _ in range(int(rng.integers(1, 4))):
        r = min(max(int(rng.integers(3, SHAPE[0] - 11)) + dy, 0), SHAPE[0] - 8)
        c = min(max(int(rng.integers(3, SHAPE[1] - 11)) + dx, 0), SHAPE[1] - 8)
        grid[r:r + 8, c:c + 8] = np.maximum(grid[r:r + 8, c:c + 8], float(rng.choice([1.0, 0.5, 0.3])))
    return quantize(grid)


entry = st.tuples(st.integers(100, 102), st.sampled_from([4.0, 9.0, 9.5, 15.0]), st.sampled_from([5.0, 10.0, 20.0]))
entries = st.lists(entry, min_size=0, max_size=4).map(lambda e: e + e[:1] if len(e) % 2 else e)


def _mto(items: list[tuple[int, float, float]], activity: float) -> MTO:
    return MTO(np.array([t for t, _, _ in items], np.int64),
               np.array([[x, y, 0.0] for _, x, y in items], np.float64).reshape(-1, 3),
               np.full(len(items), activity))


def _compare(stored: list[tuple[int, list[tuple[int, float, float]], float]], rows: list[int], grid: np.ndarray,
             seen: list[tuple[int, float, float]], ras_weights: tuple[float, float, float, float],
             ras_limit: float, vigilance: float, radius: int) -> level.Search:
    """One level searched for ``grid`` and ``seen`` with either loop: the same search, and the pairs kept on the
    input are the assignment's own. Returns the search."""
    lv = Level(SHAPE)
    for cid, (proto, items, activity) in enumerate(stored, start=1):
        lv.add(cid, _prototype(proto), _mto(items, activity), -1, None)
    box = support_box(grid)
    assert box is not None
    norm = float(grid.astype(np.float64).sum())
    cfg = LevelConfig(vigilance=vigilance, beta=0.1, ras_weights=ras_weights, ras_limit=ras_limit, d_min=2.0,
                      d_max=8.0)
    window = window_around(radius, candidates=2) if radius else None
    idx = np.array(rows, np.intp)

    def search() -> tuple[level.Search, Objects]:
        objects = Objects(np.array([t for t, _, _ in seen], np.int64),
                          np.array([[x, y, 0.0] for _, x, y in seen], np.float64).reshape(-1, 3))
        return _Bounded(lv, idx, grid, box, norm, objects, cfg, "score", 0.001).run(window), objects

    got, objects = search()
    with level.python_loop():
        expect, _ = search()
    assert got == expect
    for s in got.ranked:
        moved = objects if s.shift == (0, 0) else objects.kept_shift(*s.shift)
        kept = None if moved is None else kept_pairs(moved, lv.mtos[s.row])
        if moved is not None and kept is not None:
            assert [a.tolist() for a in kept] == [a.tolist() for a in pairing(moved, lv.mtos[s.row])]
    return got


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, 3), entries, st.sampled_from([1.0, 0.6])), min_size=1, max_size=9),
       st.integers(0, 3), st.tuples(st.integers(-3, 3), st.integers(-3, 3)), entries,
       st.sampled_from([(0.4, 0.2, 0.2, 0.2), (0.25, 0.25, -0.25, 0.25)]), st.sampled_from([0.0, 0.3, 1.0]),
       st.sampled_from([0.3, 0.8, 0.95]), st.integers(0, 3), st.data())
def test_compiled_score_loop_equals_its_python_form(stored: list[tuple[int, list[tuple[int, float, float]], float]],
                                                    probe: int, move: tuple[int, int],
                                                    seen: list[tuple[int, float, float]],
                                                    ras_weights: tuple[float, float, float, float],
                                                    ras_limit: float,
                                                    vigilance: float, radius: int, data: Any) -> None:
    rows = data.draw(st.permutations(range(len(stored))))
    _compare(stored, rows, _prototype(probe, *move), seen, ras_weights, ras_limit, vigilance, radius)


def test_compiled_score_loop_equals_its_python_form_on_moved_inputs() -> None:
    # Inputs moved from their prototypes, searched with a window: candidates are scored with their objects moved,
    # by shifts that tell x from y.
    rng = np.random.default_rng(7)
    uneven = 0
    for _ in range(60):
        stored = [(int(rng.integers(0, 4)), [(int(rng.integers(100, 102)), float(rng.uniform(3, 20)),
                                              float(rng.uniform(3, 25))) for _ in range(int(rng.integers(1, 4)))],
                   1.0) for _ in range(int(rng.integers(2, 7)))]
        rows = [int(r) for r in rng.permutation(len(stored))]
        move = (int(rng.integers(-3, 4)), int(rng.integers(-3, 4)))
        seen = [(t, x + float(rng.normal(0, 2)), y + float(rng.normal(0, 2))) for t, x, y in stored[0][1]]
        got = _compare(stored, rows, _prototype(stored[0][0], *move), seen, (0.4, 0.2, 0.2, 0.2), 0.3, 0.8, 3)
        uneven += any(s.shift[0] != s.shift[1] for s in got.ranked)
    assert uneven > 0


def _twins_stream(seed: int, count: int) -> list[tuple[np.ndarray, list[tuple[int, float, float, float]]]]:
    """Scenes of blocks, some of them twins (two objects of one type in one place): ambiguous pairings."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        grid = np.zeros(SHAPE, np.float32)
        objs: list[tuple[int, float, float, float]] = []
        for _ in range(int(rng.integers(1, 4))):
            r, c = int(rng.integers(0, SHAPE[0] - 8)), int(rng.integers(0, SHAPE[1] - 8))
            grid[r:r + 8, c:c + 8] = 1.0
            kind = int(rng.integers(100, 102))
            objs.append((kind, c + 4.0, r + 4.0, 0.0))
            if rng.random() < 0.5:
                objs.append((kind, c + 4.0, r + 4.0, 0.0))
        out.append((grid, objs))
    return out


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["none", "centroid", "align"]), st.booleans())
def test_networks_with_either_loop_learn_and_recognize_alike(seed: int, registration: str, flat: bool) -> None:
    cfg = ARTgridConfig(shape=SHAPE).with_overrides({"registration": registration, "flat": flat,
                                                     "align_window": 3, "ga1.vigilance": 0.6,
                                                     "ga2.vigilance": 0.9})
    fast, reference = ARTgrid(cfg), ARTgrid(cfg)
    stream = _twins_stream(seed, 30)
    with counted_fallbacks() as fallbacks:
        fast_results = [(fast.learn(g, o), fast.recognize(g, o)) for g, o in stream]
    with level.python_loop():
        reference_results = [(reference.learn(g, o), reference.recognize(g, o)) for g, o in stream]
    assert fast_results == reference_results
    assert_same_state(fast.state_dict(), reference.state_dict())
    # Twin objects make some pairings ambiguous: the hand-back to the general assignment was taken.
    assert fallbacks[0] > 0

