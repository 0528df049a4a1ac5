import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.perception import Catalog, CatalogError, UnknownObjectType
from service.perception.catalog import placed_footprints


def test_default_catalog_has_the_four_blocks_of_the_design() -> None:
    cat = Catalog.default()
    assert cat.ids == (100, 101, 102, 103)
    assert [(t.name, t.shape) for t in cat] == [
        ("cube", "square"),
        ("beam", "rectangle"),
        ("cylinder", "disc"),
        ("prism", "triangle"),
    ]
    assert cat[100].size == (20.0, 20.0)
    assert cat[101].size == (40.0, 20.0)
    assert cat[102].area == pytest.approx(math.pi * 100.0)
    assert cat[103].area == pytest.approx(math.sqrt(3) / 4 * 24.0**2)
    assert [cat[i].symmetry_deg for i in cat.ids] == [90.0, 180.0, 0.0, 120.0]


def test_colours_match_the_type_names() -> None:
    cat = Catalog.default()
    r, g, b = cat["cube"].colour
    assert r > 150 and g < 100 and b < 100
    r, g, b = cat["beam"].colour
    assert b > 150 and r < 100
    r, g, b = cat["cylinder"].colour
    assert g > 120 and r < 100 and b < 100
    r, g, b = cat["prism"].colour
    assert r > 150 and g > 150 and b < 100
    assert cat["cube"].colour_bgr == (cat["cube"].colour[2], cat["cube"].colour[1], cat["cube"].colour[0])


@pytest.mark.parametrize(
    ("key", "expected"), [(100, 100), ("beam", 101), ("Cylinder", 102), (" prism ", 103), ("103", 103)]
)
def test_resolve_by_id_or_name(key: int | str, expected: int) -> None:
    assert Catalog.default().resolve(key) == expected


@pytest.mark.parametrize("key", [7, "pyramid", "", 100.0, None, True])
def test_unknown_type_is_named(key: object) -> None:
    with pytest.raises(UnknownObjectType) as exc:
        Catalog.default().resolve(key)  # type: ignore[arg-type]
    assert isinstance(exc.value, ValueError)
    assert repr(key) in str(exc.value) or type(key).__name__ in str(exc.value)
    assert key not in Catalog.default()


def test_symmetry_normalisation_and_error() -> None:
    cat = Catalog.default()
    assert cat["cube"].normalise_rotation(95.0) == pytest.approx(5.0)
    assert cat["cube"].normalise_rotation(-5.0) == pytest.approx(85.0)
    assert cat["beam"].normalise_rotation(190.0) == pytest.approx(10.0)
    assert cat["prism"].normalise_rotation(250.0) == pytest.approx(10.0)
    assert cat["cylinder"].normalise_rotation(33.0) == 0.0
    assert cat["cube"].rotation_error(1.0, 89.0) == pytest.approx(2.0)
    assert cat["beam"].rotation_error(1.0, 89.0) == pytest.approx(88.0)
    assert cat["prism"].rotation_error(119.0, 1.0) == pytest.approx(2.0)


def test_footprint_conventions() -> None:
    cat = Catalog.default()
    beam = cat["beam"].footprint(50.0, 60.0, 0.0)
    assert np.ptp(beam[:, 0]) == pytest.approx(40.0) and np.ptp(beam[:, 1]) == pytest.approx(20.0)
    assert beam.mean(axis=0) == pytest.approx([50.0, 60.0])
    upright = cat["beam"].footprint(50.0, 60.0, 90.0)
    assert np.ptp(upright[:, 0]) == pytest.approx(20.0) and np.ptp(upright[:, 1]) == pytest.approx(40.0)
    # Apex toward -y at rotation 0, base parallel to x, centroid at the pose.
    tri = cat["prism"].footprint(0.0, 0.0, 0.0)
    apex = tri[np.argmin(tri[:, 1])]
    base = tri[tri[:, 1] > 0]
    assert apex[0] == pytest.approx(0.0) and apex[1] < 0
    assert base[0, 1] == pytest.approx(base[1, 1])
    assert tri.mean(axis=0) == pytest.approx([0.0, 0.0], abs=1e-9)
    # +90 degrees turns the local x axis to point up (-y).
    tip = cat["beam"].footprint(0.0, 0.0, 90.0, 1.0)
    local = cat["beam"].footprint(0.0, 0.0, 0.0, 1.0)
    i = int(np.argmax(local[:, 0] + 1e-3 * local[:, 1]))
    assert tip[i, 1] < 0 and abs(tip[i, 0]) <= 10.0 + 1e-9
    assert np.ptp(cat["cube"].footprint(0, 0, 0, 1.15)[:, 0]) == pytest.approx(23.0)


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_from_yaml_and_json_files(tmp_path: Path) -> None:
    yaml_text = """
types:
  - {id: 1, name: plate, shape: rectangle, size: [30, 10], colour: "#ff8000"}
  - {id: 2, name: peg, shape: disc, size: 8, color: [10, 20, 30], symmetry_deg: 0}
"""
    cat = Catalog.from_file(_write(tmp_path, "c.yaml", yaml_text))
    assert cat.ids == (1, 2)
    assert cat["plate"].size == (30.0, 10.0) and cat["plate"].colour == (255, 128, 0)
    assert cat["plate"].symmetry_deg == 180.0
    assert cat[2].colour == (10, 20, 30) and cat[2].shape == "disc"
    again = Catalog.from_file(_write(tmp_path, "c.json", json.dumps(cat.to_mapping())))
    assert again == cat
    default_again = Catalog.from_mapping(Catalog.default().to_mapping())
    assert default_again == Catalog.default()


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("types: []", "non-empty"),
        ("types: [{id: 1, name: a, shape: star, size: 3, colour: '#000000'}]", "shape 'star'"),
        ("types: [{id: 1, name: a, shape: square, colour: '#000000'}]", "missing field 'size'"),
        ("types: [{id: 1, name: a, shape: square, size: -2, colour: '#000000'}]", "positive"),
        ("types: [{id: 1, name: a, shape: rectangle, size: 4, colour: '#000000'}]", "[length, width]"),
        ("types: [{id: 1, name: a, shape: square, size: 4, colour: 'red'}]", "colour"),
        ("types: [{id: 1, name: a, shape: square, size: 4}]", "missing field 'colour'"),
        (
            "types: [{id: 1, name: a, shape: square, size: 4, colour: '#000000'},"
            " {id: 1, name: b, shape: square, size: 4, colour: '#000000'}]",
            "duplicate object type id 1",
        ),
        (
            "types: [{id: 1, name: a, shape: square, size: 4, colour: '#000000'},"
            " {id: 2, name: A, shape: square, size: 4, colour: '#000000'}]",
            "duplicate object type name",
        ),
        ("types: [{id: x, name: a, shape: square, size: 4, colour: '#000000'}]", "id must be an integer"),
        ("types: [[1, 2]", "not valid"),
    ],
)
def test_bad_catalog_files_are_named(tmp_path: Path, text: str, fragment: str) -> None:
    with pytest.raises(CatalogError) as exc:
        Catalog.from_file(_write(tmp_path, "bad.yaml", text))
    assert fragment in str(exc.value)


def test_missing_catalog_file(tmp_path: Path) -> None:
    with pytest.raises(CatalogError, match="cannot read catalog file"):
        Catalog.from_file(tmp_path / "nope.yaml")


_pose = st.tuples(
    st.sampled_from(list(Catalog.default().ids)),
    st.floats(-1e4, 1e4, allow_nan=False), st.floats(-1e4, 1e4, allow_nan=False),
    st.floats(-1e5, 1e5, allow_nan=False), st.floats(0.05, 20.0),
)


@settings(max_examples=300, deadline=None)
@given(poses=st.lists(_pose, max_size=12))
def test_placed_footprints_are_each_types_footprint_bit_for_bit(
    poses: list[tuple[int, float, float, float, float]],
) -> None:
    cat = Catalog.default()
    verts, starts = placed_footprints([(cat[t], x, y, r, s) for t, x, y, r, s in poses])
    assert starts.tolist()[0] == 0 and len(starts) == len(poses) + 1 and verts.shape == (int(starts[-1]), 2)
    for k, (t, x, y, r, s) in enumerate(poses):
        want = cat[t].footprint(x, y, r, s)
        got = verts[starts[k] : starts[k + 1]]
        assert got.dtype == want.dtype and np.array_equal(got, want)
