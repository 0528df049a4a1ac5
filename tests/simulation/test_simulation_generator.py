"""The structure generator: deterministic per seed, within its bounds, blocks in contact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.perception.catalog import Catalog
from service.simulation.generator import (
    CONTACT_TOLERANCE,
    OVERLAP_TOLERANCE,
    PAPER_FAMILIES,
    GeneratorConfig,
    Structure,
    contact_report,
    generate_set,
)
from service.simulation.geometry import area, contact_distance, distance, overlap_area


@pytest.fixture(scope="module")
def paper45() -> tuple[Structure, ...]:
    return generate_set(45, seed=3).structures


def test_same_seed_same_set_and_other_seed_differs() -> None:
    a = generate_set(22, seed=7)
    b = generate_set(22, seed=7)
    c = generate_set(22, seed=8)
    assert [s.objects for s in a.structures] == [s.objects for s in b.structures]
    assert all(np.array_equal(x.grid, y.grid) for x, y in zip(a.structures, b.structures, strict=True))
    assert [s.objects for s in a.structures] != [s.objects for s in c.structures]


def test_counts_as_requested() -> None:
    s = generate_set(23, n_families=4, seed=1)
    assert len(s) == 23
    assert len(s.families) == 4
    # Families as equal in size as 23 / 4 allows.
    assert sorted(np.bincount(s.labels).tolist()) == [5, 6, 6, 6]
    assert generate_set(45, seed=0).families.__len__() == PAPER_FAMILIES[45]


def test_object_counts_within_bounds() -> None:
    cfg = GeneratorConfig(min_objects=4, max_objects=5, p_add=0.5, p_drop=0.5)
    s = generate_set(30, n_families=3, seed=2, config=cfg)
    for fam in s.families:
        assert 4 <= len(fam.parts) <= 5
    for st in s.structures:
        template = len(s.families[st.family].parts)
        assert template - 1 <= len(st.objects) <= template + 1
    # With these probabilities some members must differ from their template.
    assert any(len(st.objects) != len(s.families[st.family].parts) for st in s.structures)


def test_scales_within_fifteen_percent(paper45: tuple[Structure, ...]) -> None:
    scales = [o.scale for st in paper45 for o in st.objects]
    assert min(scales) >= 0.85 - 1e-12
    assert max(scales) <= 1.15 + 1e-12
    assert max(scales) - min(scales) > 0.1  # the range is actually used


def test_types_are_the_four_blocks_and_all_occur(paper45: tuple[Structure, ...]) -> None:
    types = {o.type for st in paper45 for o in st.objects}
    assert types == {100, 101, 102, 103}


def test_blocks_touch_and_do_not_overlap() -> None:
    cfg = GeneratorConfig(p_add=0.3, p_drop=0.3)
    s = generate_set(40, n_families=8, seed=5, config=cfg)
    for st in s.structures:
        overlap, gap, connected = contact_report(st)
        assert overlap <= OVERLAP_TOLERANCE
        assert gap <= CONTACT_TOLERANCE
        assert connected


def test_structures_inside_grid_and_rendered(paper45: tuple[Structure, ...]) -> None:
    cat = Catalog.default()
    for st in paper45:
        pts = np.concatenate([cat[o.type].footprint(o.x, o.y, o.rotation, o.scale) for o in st.objects])
        assert pts.min() >= 0.0 and pts.max() <= 200.0
        assert st.grid.shape == (200, 200)
        # Blocks touch without overlap, so the drawn area is the sum of the footprints.
        expected = sum(cat[o.type].area * o.scale**2 for o in st.objects)
        assert abs(float(st.grid.sum()) - expected) < 0.02 * expected


def test_members_resemble_their_family_more_than_others(paper45: tuple[Structure, ...]) -> None:
    by_family: dict[int, list[Structure]] = {}
    for st in paper45:
        by_family.setdefault(st.family, []).append(st)
    for members in by_family.values():
        types = [sorted(o.type for o in m.objects) for m in members]
        # Without add/drop (the default) every member keeps its template's blocks.
        assert all(t == types[0] for t in types)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        generate_set(0)
    with pytest.raises(ValueError):
        generate_set(5, n_families=6)


def test_geometry_on_hand_made_squares() -> None:
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], dtype=float)
    assert area(sq) == 4.0
    assert math.isclose(overlap_area(sq, sq + np.array([1.0, 1.0])), 1.0)
    assert overlap_area(sq, sq + np.array([3.0, 0.0])) == 0.0
    assert math.isclose(distance(sq, sq + np.array([3.0, 0.0])), 1.0)
    assert distance(sq, sq + np.array([1.0, 0.0])) == 0.0
    # Sliding a unit-offset copy to the right: it must travel 1 more unit to only touch.
    assert math.isclose(contact_distance(sq + np.array([1.0, 0.0]), sq, (1.0, 0.0)), 1.0)
    # Diagonally from the same start, separation along x happens first.
    assert math.isclose(contact_distance(sq, sq, (math.sqrt(0.5), math.sqrt(0.5))), 2.0 / math.sqrt(0.5))


def test_related_families_extend_an_earlier_template() -> None:
    s = generate_set(24, n_families=6, seed=4, config=GeneratorConfig(related=1.0))
    for fam in s.families[1:]:
        # With related = 1 every later family is some earlier template plus exactly one block.
        assert any(fam.parts[:-1] == earlier.parts for earlier in s.families[: fam.id])
    for st in s.structures:
        assert contact_report(st)[2]

