import math
from dataclasses import dataclass

import numpy as np
import pytest

from service.perception import (
    Catalog,
    DetectedObject,
    InvalidObjectError,
    SceneObject,
    UnknownObjectType,
    render,
)


def test_cube_fills_its_cells_exactly() -> None:
    g = render([SceneObject(100, 100.0, 100.0)])
    assert g.dtype == np.float32 and g.shape == (200, 200)
    assert float(g.sum()) == pytest.approx(400.0, abs=0.5)
    # Cells 90..109 on both axes are covered; 89 and 110 are not.
    assert np.all(g[90:110, 90:110] == 1.0)
    assert g[89, 100] == 0.0 and g[110, 100] == 0.0 and g[100, 89] == 0.0 and g[100, 110] == 0.0


def test_cell_coordinates_and_antialiased_edges() -> None:
    g = render([("cube", 100.5, 100.25, 0.0)])
    # x spans [90.5, 110.5): column 90 half covered; y spans [90.25, 110.25): row 90 three quarters.
    assert g[100, 90] == pytest.approx(0.5, abs=0.02)
    assert g[90, 100] == pytest.approx(0.75, abs=0.02)
    assert g[90, 90] == pytest.approx(0.375, abs=0.02)
    assert g[100, 110] == pytest.approx(0.5, abs=0.02)
    assert float(g.sum()) == pytest.approx(400.0, abs=0.5)


@pytest.mark.parametrize("rotation", [0.0, 17.0, 45.0, 90.0, 133.0, 301.0])
@pytest.mark.parametrize("name", ["cube", "beam", "cylinder", "prism"])
def test_area_is_preserved_under_rotation_and_scale(name: str, rotation: float) -> None:
    t = Catalog.default()[name]
    g = render([(name, 97.3, 103.6, rotation, 1.1)])
    assert float(g.sum()) == pytest.approx(t.area * 1.21, rel=0.01)
    assert float(g.min()) >= 0.0 and float(g.max()) <= 1.0
    ys, xs = np.mgrid[0:200, 0:200]
    cx = float((g * (xs + 0.5)).sum() / g.sum())
    cy = float((g * (ys + 0.5)).sum() / g.sum())
    assert cx == pytest.approx(97.3, abs=0.1) and cy == pytest.approx(103.6, abs=0.1)


def test_orientation_conventions() -> None:
    flat = render([("beam", 100, 100, 0)])
    upright = render([("beam", 100, 100, 90)])
    assert np.count_nonzero(flat.sum(axis=0)) > np.count_nonzero(flat.sum(axis=1))
    assert np.count_nonzero(upright.sum(axis=1)) > np.count_nonzero(upright.sum(axis=0))
    tri = render([("prism", 100, 100, 0)])
    rows = tri.sum(axis=1)
    filled = np.nonzero(rows)[0]
    # Apex up (small row index is narrow), base down (wide).
    assert rows[filled[0] + 1] < rows[filled[-1] - 1]
    # Rotated by 180 degrees the apex points down.
    rows_down = render([("prism", 100, 100, 180)]).sum(axis=1)
    filled = np.nonzero(rows_down)[0]
    assert rows_down[filled[0] + 1] > rows_down[filled[-1] - 1]
    # Counter-clockwise as seen in the image: a beam at +30 rises to the right.
    g = render([("beam", 100, 100, 30)])
    right = g[:, 115:125]
    left = g[:, 75:85]
    ys = np.arange(200)[:, None]
    assert (right * ys).sum() / right.sum() < (left * ys).sum() / left.sum()


def test_overlap_is_a_union_and_grid_is_clipped() -> None:
    g = render([("cube", 100, 100, 0), ("cube", 105, 100, 0)])
    assert float(g.max()) == 1.0
    assert float(g.sum()) == pytest.approx(25 * 20, abs=0.5)
    edge = render([("cube", 0.0, 0.0, 0.0)])
    assert float(edge.sum()) == pytest.approx(100.0, abs=0.5)
    assert float(render([("cube", -50, -50, 0)]).sum()) == 0.0


def test_size_sets_the_extent_not_the_scale() -> None:
    g = render([("cube", 30, 40, 0)], size=(60, 80))
    assert g.shape == (60, 80)
    assert float(g.sum()) == pytest.approx(400.0, abs=0.5)
    assert render([], size=50).shape == (50, 50)
    assert float(render([]).sum()) == 0.0


@dataclass
class _Pose:
    type: str
    x: float
    y: float
    rotation: float


def test_accepts_all_object_forms() -> None:
    ref = render([SceneObject(101, 80.0, 90.0, 30.0, 1.0)])
    forms: list[object] = [
        DetectedObject(101, 80.0, 90.0, 30.0, 1.0, 0.9),
        _Pose("beam", 80.0, 90.0, 30.0),
        (101, 80.0, 90.0, 30.0),
        ("beam", 80.0, 90.0, 30.0, 1.0),
        [101, 80, 90, 30],
    ]
    for f in forms:
        assert np.array_equal(render([f]), ref)


@pytest.mark.parametrize(
    ("obj", "error", "fragment"),
    [
        (("wheel", 1, 2, 0), UnknownObjectType, "wheel"),
        ((100, 1, 2), InvalidObjectError, "(type, x, y, rotation[, scale])"),
        ((100, math.nan, 2, 0), InvalidObjectError, "x must be finite"),
        ((100, 1, "y", 0), InvalidObjectError, "y must be a number"),
        ((100, 1, 2, 0, 0.0), InvalidObjectError, "scale must be in"),
        ("cube", InvalidObjectError, "got str"),
        (42, InvalidObjectError, "got int"),
    ],
)
def test_bad_objects_are_named(obj: object, error: type[Exception], fragment: str) -> None:
    with pytest.raises(error) as exc:
        render([("cube", 50, 50, 0), obj])
    assert fragment in str(exc.value)
    assert "object #1" in str(exc.value)


@pytest.mark.parametrize("size", [0, -3, (10,), (10, 0), 5000, 2.5])
def test_bad_grid_size(size: object) -> None:
    with pytest.raises(InvalidObjectError, match="grid size"):
        render([], size=size)  # type: ignore[arg-type]


def test_objects_must_be_a_list() -> None:
    with pytest.raises(InvalidObjectError, match="objects must be a list"):
        render("cube")
