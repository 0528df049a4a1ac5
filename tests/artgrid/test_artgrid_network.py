"""Behaviour of the two-level network, its validation, inspection and flat mode."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from service.artgrid import ARTgrid, ARTgridConfig, LevelConfig, mtoc
from service.artgrid.inputs import as_objects
from service.artgrid.mto import MTO

SHAPE = (60, 60)
CFG = ARTgridConfig(shape=SHAPE)


def render(objects: list[tuple[int, float, float, float]]) -> np.ndarray:
    """Blocks of 8 x 8 (type 100) or 16 x 8 (type 101) centred on their poses."""
    g = np.zeros(SHAPE)
    for t, x, y, _ in objects:
        w, h = (8, 8) if t == 100 else (16, 8)
        g[round(y - h / 2): round(y + h / 2), round(x - w / 2): round(x + w / 2)] = 1.0
    return g


ROW = [(100, 14.0, 30.0, 0.0), (101, 30.0, 30.0, 0.0), (100, 46.0, 30.0, 0.0)]
COLUMN = [(100, 30.0, 14.0, 0.0), (100, 30.0, 30.0, 0.0), (100, 30.0, 46.0, 0.0)]


def test_two_different_structures_make_two_ga1_categories() -> None:
    net = ARTgrid(CFG)
    a = net.learn(render(ROW), ROW)
    b = net.learn(render(COLUMN), COLUMN)
    assert a.ga1.created and b.ga1.created
    assert (net.n_ga1, net.n_ga2) == (2, 2)
    assert a.ga1.category != b.ga1.category
    # ids: one counter across levels, in creation order
    assert [c.id for c in net.categories()] == [0, 1, 2, 3]
    assert [c.level for c in net.categories()] == [1, 2, 1, 2]
    assert net.category(0).children == (1,)
    assert net.category(3).parent == 2


def test_jittered_copy_joins_its_original() -> None:
    net = ARTgrid(CFG)
    net.learn(render(ROW), ROW)
    net.learn(render(COLUMN), COLUMN)
    moved = [(t, x + 1.0, y - 1.0, r) for t, x, y, r in ROW]
    res = net.learn(render(moved), moved)
    assert res.recognized
    assert (res.ga1.category, res.ga2.category) == (0, 1)
    assert not res.ga1.created and not res.ga2.created
    assert res.ga2.score >= res.ga2.vigilance
    assert net.category(1).count == 2 and net.n_ga2 == 2


def test_translated_copy_is_recognized_through_registration() -> None:
    net = ARTgrid(CFG)
    net.learn(render(ROW), ROW)
    shifted = [(t, x, y + 17.0, r) for t, x, y, r in ROW]
    res = net.recognize(render(shifted), shifted)
    assert res.recognized and res.ga2.resonance == 1.0
    assert res.offset == (0.0, -17.0)
    unreg = ARTgrid(CFG.with_overrides({"registration": False}))
    unreg.learn(render(ROW), ROW)
    assert not unreg.recognize(render(shifted), shifted).recognized


def test_extra_object_lowers_score_through_ras() -> None:
    # Without registration, so the extra object does not move the structure's centroid.
    net = ARTgrid(CFG.with_overrides({"registration": False}))
    net.learn(render(ROW), ROW)
    grid = render(ROW)
    same = net.recognize(grid, ROW)
    extra = net.recognize(grid, [*ROW, (101, 30.0, 45.0, 0.0)])
    assert same.ga2.resonance == extra.ga2.resonance == 1.0
    # With a perfect match the gap is 0, so compare through a slightly different grid.
    moved = [(t, x + 1.0, y, r) for t, x, y, r in ROW]
    g2 = render(moved)
    plain = net.recognize(g2, moved)
    more = net.recognize(g2, [*moved, (101, 30.0, 45.0, 0.0)])
    assert plain.ga2.resonance == more.ga2.resonance < 1.0
    assert plain.ga2.gain > 0.0
    assert more.ga2.score < plain.ga2.score
    assert more.ga2.gain < plain.ga2.gain


def test_recognize_of_unlike_input_passes_nothing_and_changes_nothing() -> None:
    net = ARTgrid(CFG)
    net.learn(render(ROW), ROW)
    before = net.state_dict()
    blob = np.zeros(SHAPE)
    blob[0:60, 28:32] = 1.0
    res = net.recognize(blob, [(102, 30.0, 30.0, 0.0)])
    assert res.ga1.category is None and not res.ga1.passed and not res.recognized
    assert 0.0 < res.ga1.resonance < res.ga1.vigilance
    assert res.ga2.category is None and res.mto == () and res.sequence is None
    assert res.ga1_candidates[0].category == 0 and not res.ga1_candidates[0].passed
    after = net.state_dict()
    assert before.keys() == after.keys()
    for key, value in before.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, after[key])
        else:
            assert value == after[key]


def test_empty_network_recognize() -> None:
    res = ARTgrid(CFG).recognize(render(ROW), ROW)
    assert res.ga1.category is None and res.ga2.category is None and not res.recognized
    assert res.ga1_candidates == () and res.ga2_candidates == ()


def test_new_ga2_child_when_ga1_resonates_but_no_child_passes() -> None:
    strict = LevelConfig(vigilance=0.995, beta=0.08)
    net = ARTgrid(ARTgridConfig(ga2=strict, shape=SHAPE))
    net.learn(render(ROW), ROW)
    moved = [(t, x + 2.0, y, r) for t, x, y, r in ROW]
    moved[0] = (100, 12.0, 34.0, 0.0)
    res = net.learn(render(moved), moved)
    assert not res.ga1.created and res.ga1.passed
    assert res.ga2.created and res.ga2.category == 2
    assert net.category(0).children == (1, 2)
    assert res.ga2_candidates[0].category == 1 and not res.ga2_candidates[0].passed


def test_sequence_kept_by_creator_and_adopted_by_category_without_one() -> None:
    net = ARTgrid(CFG.with_overrides({"registration": False}))
    first = net.learn(render(ROW), ROW)
    assert first.sequence is None
    moved = [(t, x + 1.0, y, r) for t, x, y, r in ROW]
    res = net.learn(render(moved), moved, sequence=[2, 0, 1])
    assert res.sequence == (2, 0, 1)
    assert [e.x for e in res.assembly] == [pytest.approx(46.0 + 0.08), pytest.approx(14.0 + 0.08),
                                           pytest.approx(30.0 + 0.08)]
    # A later offer does not replace it.
    again = net.learn(render(ROW), ROW, sequence=[0, 1, 2])
    assert again.sequence == (2, 0, 1)
    assert net.category(1).sequence == (2, 0, 1)


def test_new_ga2_category_stores_offered_sequence_and_mto() -> None:
    net = ARTgrid(CFG)
    res = net.learn(render(ROW), ROW, sequence=(1, 0))
    assert res.sequence == (1, 0)
    assert [(e.type, e.x, e.activity) for e in res.mto] == [(100, 14.0, 1.0), (101, 30.0, 1.0),
                                                             (100, 46.0, 1.0)]
    assert res.assembly == (res.mto[1], res.mto[0])


def test_mto_poses_are_in_registered_frame() -> None:
    net = ARTgrid(CFG)
    shifted = [(t, x + 5.0, y + 3.0, r) for t, x, y, r in ROW]
    res = net.learn(render(shifted), shifted)
    assert res.offset == (-5.0, -3.0)
    assert [e.x for e in res.mto] == [14.0, 30.0, 46.0]


@dataclass
class Pose:
    type: int
    x: float
    y: float
    rotation: float


def test_objects_as_attribute_objects() -> None:
    net = ARTgrid(CFG)
    res = net.learn(render(ROW), [Pose(*o) for o in ROW])
    assert len(res.mto) == 3 and res.mto[1].type == 101


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        (np.zeros((5, 5)), "shape"),
        (np.zeros(3600), "2-D"),
        (np.full(SHAPE, np.nan), "NaN"),
        (np.full(SHAPE, 1.5), r"\[0, 1\]"),
        (np.full(SHAPE, -0.1), r"\[0, 1\]"),
        (np.zeros(SHAPE), "no activity"),
        ("grid", "string"),
    ],
)
def test_bad_grids_are_rejected(grid: object, message: str) -> None:
    net = ARTgrid(CFG)
    with pytest.raises(ValueError, match=message):
        net.learn(grid)
    with pytest.raises(ValueError, match=message):
        net.recognize(grid)
    assert net.n_events == 0 and net.n_ga2 == 0


@pytest.mark.parametrize(
    ("objects", "message"),
    [
        ([(100, float("nan"), 1.0, 0.0)], r"objects\[0\]\.x must be finite"),
        ([(100, 1.0, 1.0, float("inf"))], r"objects\[0\]\.rotation must be finite"),
        ([(100, 1.0, 1.0)], "got 3 values"),
        ([("cube", 1.0, 1.0, 0.0)], "integer type id"),
        ([(100.5, 1.0, 1.0, 0.0)], "integer type id"),
        ([(True, 1.0, 1.0, 0.0)], "integer type id"),
        ([(100, "1", 1.0, 0.0)], "real number"),
        ("abc", "sequence"),
        ([42], "tuple"),
    ],
)
def test_bad_objects_are_rejected(objects: object, message: str) -> None:
    net = ARTgrid(CFG)
    with pytest.raises(ValueError, match=message):
        net.learn(render(ROW), objects)
    assert net.n_ga2 == 0


@pytest.mark.parametrize(
    ("sequence", "message"),
    [([0, 3], "out of range"), ([0, 0], "duplicate"), ([0.0], "integer index"), ([True], "integer index"),
     ([-1], "out of range"), (5, "sequence")],
)
def test_bad_sequences_are_rejected(sequence: object, message: str) -> None:
    net = ARTgrid(CFG)
    with pytest.raises(ValueError, match=message):
        net.learn(render(ROW), ROW, sequence=sequence)
    assert net.n_events == 0


def test_objects_far_from_grid_activity_are_rejected() -> None:
    net = ARTgrid(CFG)
    with pytest.raises(ValueError, match="registration"):
        net.learn(render(ROW), [(100, 500.0, 500.0, 0.0)])


def test_objects_whose_centroid_overflows_are_rejected() -> None:
    # Finite poses whose mean is beyond float64: a ValueError like any other far-off structure.
    net = ARTgrid(CFG)
    with pytest.raises(ValueError, match="registration"):
        net.learn(render(ROW), [(100, 1e308, 30.0, 0.0), (100, 1e308, 30.0, 0.0)])
    assert net.n_events == 0


def test_object_at_an_enormous_distance_is_simply_unmatched() -> None:
    # Squared distances beyond float64 must not break the assignment: the far cube pairs with the
    # stored one (same type) but is too far to match, so mtoc = (1, 0, 0, 0).
    net = ARTgrid(ARTgridConfig(shape=SHAPE, registration=False))
    grid = render([(100, 30.0, 30.0, 0.0)])
    net.learn(grid, [(100, 30.0, 30.0, 0.0)])
    seen = net.recognize(grid, [(100, 1e200, 30.0, 0.0)])
    # m = 1 (same grid); Ga1 r = 0.4 - 0.2 - 0.2 - 0.2 = -0.2, Ga2 r = 0.3 - 0.4 - 0.15 - 0.15 = -0.4,
    # both scaled by (1 - m) = 0.
    assert (seen.ga1.resonance, seen.ga1.score, seen.ga2.score) == (1.0, 1.0, 1.0)
    assert mtoc(as_objects([(100, 1e200, 30.0, 0.0)]), net_mto(net, 1), 8.0, 15.0) == (1.0, 0.0, 0.0, 0.0)
    learned = net.learn(grid, [(100, 1e200, 30.0, 0.0)])
    assert learned.ga2.category == 1
    # The stored cube decays (1 - 0.08), the far one joins with activity beta = 0.08.
    assert [round(e.activity, 6) for e in learned.mto] == [0.92, 0.08]


def net_mto(net: ARTgrid, category: int) -> MTO:
    entries = net.category(category).mto
    return MTO(np.array([e.type for e in entries]), np.array([[e.x, e.y, e.rotation] for e in entries]),
               np.array([e.activity for e in entries]))


def test_caller_arrays_are_not_kept() -> None:
    net = ARTgrid(CFG)
    g = render(ROW)
    net.learn(g, ROW)
    g[:] = 0.0
    assert net.category(1).prototype.sum() > 0
    proto = net.category(1).prototype
    proto[:] = 0.0
    assert net.category(1).prototype.sum() > 0


def test_category_lookup_errors() -> None:
    net = ARTgrid(CFG)
    with pytest.raises(KeyError):
        net.category(0)
    with pytest.raises(ValueError, match="level"):
        net.categories(3)


def test_flat_mode_searches_all_ga2_categories() -> None:
    net = ARTgrid(CFG.with_overrides({"flat": True}))
    a = net.learn(render(ROW), ROW)
    b = net.learn(render(COLUMN), COLUMN)
    assert net.n_ga1 == 0 and net.n_ga2 == 2
    assert a.ga1.category is None and not a.ga1.passed and a.ga1_candidates == ()
    assert net.category(b.ga2.category or 0).parent is None
    res = net.recognize(render(COLUMN), COLUMN)
    assert res.recognized and res.ga2.category == 1
    assert {c.category for c in res.ga2_candidates} == {0, 1}


def test_fuzzy_choice_ranks_by_choice_function() -> None:
    net = ARTgrid(CFG.with_overrides({"choice": "fuzzy"}))
    net.learn(render(ROW), ROW)
    net.learn(render(COLUMN), COLUMN)
    res = net.recognize(render(ROW), ROW)
    assert res.recognized and res.ga1.category == 0
    assert res.ga1_candidates[0].category == 0


def test_failure_in_ga2_search_leaves_memory_unchanged(monkeypatch: pytest.MonkeyPatch) -> None:
    # A learn event is all or nothing: when the Ga2 search fails, the Ga1 category that
    # resonated must not have learned (count, weights, MTO) either.
    net = ARTgrid(CFG)
    net.learn(render(ROW), ROW)
    before = net.state_dict()

    def broken(*args: object, **kwargs: object) -> object:
        raise RuntimeError("search failed")

    monkeypatch.setattr(net._ga2, "search", broken)
    moved = [(t, x, y + 1.0, r) for t, x, y, r in ROW]
    with pytest.raises(RuntimeError, match="search failed"):
        net.learn(render(moved), moved)
    after = net.state_dict()
    assert after.keys() == before.keys()
    for key, value in before.items():
        if isinstance(value, np.ndarray):
            assert np.array_equal(after[key], value), key
        else:
            assert after[key] == value, key
    assert net.category(0).count == 1
