"""A structure with one block hidden or one extra block: Ga2's partial match, and where its stored steps land.

Positions are checked against the generator's ground truth (which template part each block re-places), not
against anything the network computes.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs

from service.artgrid import ARTgrid, ARTgridConfig, kernels
from service.artgrid.mto import MTO, Objects
from service.artgrid.partial import cut_reference, partial_match
from service.artgrid.quantize import quantize
from service.artgrid.resonance import support_box
from service.core.convert import reply_from_result
from service.perception.grid import render
from service.perception.objects import SceneObject
from service.simulation.generator import GeneratorConfig, generate_set

SET = generate_set(45, n_families=5, seed=0, config=GeneratorConfig(p_drop=0.2, p_add=0.2))


def as_input(objects: list[SceneObject]) -> tuple[np.ndarray, list[tuple[int, float, float, float]]]:
    return render(objects, size=200), [(o.type, o.x, o.y, o.rotation) for o in objects]


def clean_member(blocks: int) -> tuple[int, tuple[SceneObject, ...]]:
    """The first member that re-places every part of its family's template, with at least ``blocks`` blocks."""
    for i, st in enumerate(SET.structures):
        parts = SET.families[st.family].parts
        if st.parts == tuple(range(len(parts))) and len(parts) >= blocks:
            return i, st.objects
    raise AssertionError("no clean member that large")


def leaves(i: int) -> list[int]:
    parents = set(SET.structures[i].parents)
    return [k for k in range(1, len(SET.structures[i].objects)) if k not in parents]


def test_the_generator_records_which_template_part_each_block_replaces() -> None:
    kinds = {"clean": 0, "dropped": 0, "added": 0}
    for st in SET.structures:
        template = SET.families[st.family].parts
        assert len(st.parts) == len(st.objects)
        real = [p for p in st.parts if p >= 0]
        assert real == sorted(set(real)) and all(0 <= p < len(template) for p in real)
        for block, part in zip(st.objects, st.parts, strict=True):
            if part >= 0:
                assert block.type == template[part].type
        kinds["added"] += st.parts.count(-1)
        kinds["dropped"] += len(template) - len(real)
        kinds["clean"] += st.parts == tuple(range(len(template)))
    assert min(kinds.values()) > 0, kinds


@pytest.mark.parametrize("change", ["hidden", "extra"])
@pytest.mark.parametrize("shift", [(13.3, -7.6), (-9.2, 3.7)])
def test_a_perturbed_member_is_recognized_and_its_steps_land_on_its_blocks(shift: tuple[float, float],
                                                                          change: str) -> None:
    i, blocks = clean_member(5)
    net = ARTgrid()
    first = net.learn(*as_input(list(blocks)), sequence=list(range(len(blocks))))
    moved = [SceneObject(o.type, o.x + shift[0], o.y + shift[1], o.rotation, o.scale) for o in blocks]
    if change == "hidden":
        hidden = leaves(i)[-1]
        seen = [o for k, o in enumerate(moved) if k != hidden]
    else:  # a cube left on the table beside the structure, touching nothing
        xs, ys = [o.x for o in moved], [o.y for o in moved]
        seen = [*moved, SceneObject(100, max(xs) + 24.0, float(np.mean(ys)), 0.0, 1.0)]
    got = net.recognize(*as_input(seen))
    assert got.recognized and got.ga2.category == first.ga2.category
    # Step k is block k of the learned member; each lands on its moved block (whole-cell shifts: within half a
    # cell per axis), also as the reply's x_obs / y_obs.
    assert got.sequence == tuple(range(len(blocks)))
    reply = reply_from_result(got, cell="c", mode="recognize", observation_id=None, cell_created=False,
                              objects=[], served_by=None)
    assert len(reply.assembly_sequence) == len(blocks)
    for k, (step, obs) in enumerate(zip(got.assembly, reply.assembly_sequence, strict=True)):
        assert abs(step.x - got.offset[0] - moved[k].x) <= 0.5 and abs(step.y - got.offset[1] - moved[k].y) <= 0.5
        assert np.hypot(obs.x_obs - moved[k].x, obs.y_obs - moved[k].y) <= 2.0
    if change == "hidden":
        # Centroid registration does not recognize it (its centroid moved with the hidden block).
        centred = ARTgrid(ARTgridConfig(registration="centroid"))
        centred.learn(*as_input(list(blocks)), sequence=list(range(len(blocks))))
        assert not centred.recognize(*as_input(seen)).recognized


def test_an_extra_block_is_recognized_and_not_learned() -> None:
    _, blocks = clean_member(4)
    net = ARTgrid()
    first = net.learn(*as_input(list(blocks)))
    cat = first.ga2.category
    assert cat is not None
    before = net.category(cat)
    # A cube left on the table beside the structure, touching nothing.
    xs, ys = [o.x for o in blocks], [o.y for o in blocks]
    extra = SceneObject(100, max(xs) + 24.0, float(np.mean(ys)), 0.0, 1.0)
    got = net.learn(*as_input([*blocks, extra]))
    assert got.ga2.category == cat and not got.ga2.created and got.ga2.passed
    after = net.category(cat)
    assert after.count == before.count + 1
    # The MTO learned nothing about the extra cube: same entries, the same types.
    assert sorted(e.type for e in after.mto) == sorted(e.type for e in before.mto)
    # And the prototype did not grow where the cube lies (its cells, in the category's frame).
    ex, ey = extra.x + got.offset[0], extra.y + got.offset[1]
    r, c = int(ey), int(ex)
    assert after.prototype[r - 5:r + 5, c - 5:c + 5].max() == before.prototype[r - 5:r + 5, c - 5:c + 5].max()


def test_a_hidden_block_is_not_forgotten_while_the_rest_is_learned() -> None:
    i, blocks = clean_member(5)
    net = ARTgrid()
    first = net.learn(*as_input(list(blocks)))
    cat = first.ga2.category
    assert cat is not None
    hidden = leaves(i)[-1]
    before = net.category(cat).prototype.copy()
    got = net.learn(*as_input([o for k, o in enumerate(blocks) if k != hidden]))
    assert got.ga2.category == cat and got.ga2.passed
    after = net.category(cat).prototype
    b = blocks[hidden]
    r, c = int(b.y + got.offset[1]), int(b.x + got.offset[0])
    assert before[r, c] == 1.0 and after[r, c] == 1.0  # the hidden block's centre keeps its weight
    assert not np.array_equal(after, before)  # elsewhere the prototype moved toward the input
    mto = net.category(cat).mto
    assert min(e.activity for e in mto) == 1.0  # no entry faded: the hidden one kept its activity


def test_partial_match_needs_exactly_the_blocks_without_a_partner_to_be_few() -> None:
    # Four 10 x 10 blocks in a row, 20 apart; the MTO knows all four.
    w = np.zeros((40, 100), np.float32)
    centres = [10.0, 30.0, 50.0, 70.0]
    for x in centres:
        w[10:20, int(x) - 5:int(x) + 5] = 1.0
    mto = MTO(np.ones(4, np.int64), np.array([[x, 15.0, 0.0] for x in centres]), np.ones(4))

    def match(shown: list[float], extra: list[float] = ()) -> float | None:  # type: ignore[assignment]
        g = np.zeros_like(w)
        for x in [*shown, *extra]:
            g[10:20, int(x) - 5:int(x) + 5] = 1.0
        objs = Objects(np.ones(len(shown) + len(extra), np.int64),
                       np.array([[x, 15.0, 0.0] for x in [*shown, *extra]]))
        box = support_box(g)
        assert box is not None
        got = partial_match(w, float(w.sum(dtype=np.float64)), g, box, float(g.sum(dtype=np.float64)), objs, mto, 15.0)
        return None if got is None else got.resonance

    assert match(centres) is None  # every block paired: not a partial match
    assert match(centres[:3]) == 1.0  # one hidden: the rest matches exactly
    assert match(centres[:3], [92.0]) is not None  # one hidden and one extra
    assert match(centres[:2]) is None  # two hidden
    assert match(centres, [92.0]) == 1.0  # one extra, far from the others
    assert match(centres[:1]) is None  # too few pairs left


def test_centroid_cells_never_match_partially() -> None:
    i, blocks = clean_member(5)
    hidden = leaves(i)[-1]
    for config in (ARTgridConfig(registration="centroid"), ARTgridConfig(align_window=0)):
        net = ARTgrid(config)
        net.learn(*as_input(list(blocks)))
        got = net.learn(*as_input([o for k, o in enumerate(blocks) if k != hidden]))
        assert got.ga2.created


# Centres on and off the half-cell lattice, so that ties between a lone and a kept centre occur.
centres = hs.lists(hs.tuples(hs.integers(-20, 80).map(lambda v: v / 2), hs.integers(-20, 80).map(lambda v: v / 2)),
                   min_size=1, max_size=6)


@settings(max_examples=150, deadline=None)
@given(centres, centres, hs.integers(0, 2**32 - 1), hs.sampled_from([2.0, 7.5, 15.0]))
def test_the_compiled_cut_is_numpys_bit_for_bit(lone: list[tuple[float, float]], kept: list[tuple[float, float]],
                                                seed: int, d_max: float) -> None:
    rng = np.random.default_rng(seed)
    weight = quantize(rng.random((40, 40)) * (rng.random((40, 40)) < 0.6))
    grid = quantize(rng.random((40, 40)) * (rng.random((40, 40)) < 0.6))
    r0, c0 = (int(v) for v in rng.integers(0, 20, 2))
    region = (r0, r0 + int(rng.integers(1, 21)), c0, c0 + int(rng.integers(1, 21)))
    box = (int(rng.integers(0, 10)), int(rng.integers(30, 41)), int(rng.integers(0, 10)), int(rng.integers(30, 41)))
    args = (weight, grid, box, region, np.array(lone), np.array(kept), 2.0 * d_max)
    mask, *sums = kernels.partial_cut(*args)
    ref_mask, *ref_sums = cut_reference(*args)
    assert mask.dtype == ref_mask.dtype and np.array_equal(mask, ref_mask)
    assert sums == ref_sums
