"""The compiled input checks equal the numpy reference bit for bit: quantising a grid (also straight into its
registered place), its support box, its runs of nonzero cells, the plain-float centroid, the plain-tuple path of the
object parser and the objects moved by a shift."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from service.artgrid import kernels
from service.artgrid.inputs import as_grid, as_objects
from service.artgrid.mto import Objects
from service.artgrid.quantize import quantize
from service.artgrid.registration import centroid, centroid_reference, shift_grid

# Values that exercise the rounding: ties at half a quantum, subnormals, both zeros, the ends of [0, 1], and
# values just outside it or not finite (the compiled pass must hand those to the checks that name them).
_EDGES = [0.0, -0.0, 1.0, 2.0**-25, 3 * 2.0**-25, 2.0**-24, 1e-45, 1e-300, 0.5, 1.0 - 2.0**-25,
          np.nextafter(1.0, 2.0), -1e-30, np.nan, np.inf, -np.inf]

# The same for float32 arrays, each exactly a float32 (and none subnormal: hypothesis refuses those).
_EDGES32 = [0.0, -0.0, 1.0, 2.0**-25, 3 * 2.0**-25, 2.0**-24, 0.5, 1.0 - 2.0**-24,
            float(np.nextafter(np.float32(1.0), np.float32(2.0))), -2.0**-40, np.nan, np.inf, -np.inf]


def _reference_grid(arr: np.ndarray) -> np.ndarray:
    """What ``as_grid`` returned before its compiled pass: the numpy conversion and ``quantize``."""
    return quantize(np.array(arr, dtype=np.float64, copy=True).astype(np.float32))


def _grids(dtype: type) -> st.SearchStrategy[np.ndarray]:
    edges = _EDGES32 if dtype is np.float32 else _EDGES
    width = 32 if dtype is np.float32 else 64
    values = st.one_of(st.sampled_from(edges), st.floats(0.0, 1.0, width=width, allow_subnormal=False))
    return hnp.arrays(dtype, st.tuples(st.integers(1, 9), st.integers(1, 9)), elements=values)


def _valid(arr: np.ndarray) -> bool:
    a = arr.astype(np.float64)
    return bool(np.isfinite(a).all() and a.min() >= 0.0 and a.max() <= 1.0
                and quantize(a.astype(np.float32)).any())


@settings(max_examples=300, deadline=None)
@given(hnp.arrays(np.float32, st.tuples(st.integers(0, 4), st.integers(1, 6), st.integers(1, 9)),
                  elements=st.one_of(st.sampled_from(_EDGES32), st.floats(0.0, 1.0, width=32, allow_subnormal=False))),
       st.booleans())
def test_quantize_into_is_quantize_bit_for_bit_and_says_whether_the_range_holds(arr: np.ndarray, strided: bool
                                                                                ) -> None:
    # The loader's pass over a level's prototypes (any stack of rows, all zero included), into spare rows.
    src = arr[:, :, ::2] if strided else arr
    out = np.full(src.shape, 7.0, np.float32)
    ok = kernels.quantize_into(src, out)
    a = src.astype(np.float64)
    assert ok == bool(not a.size or (a.min() >= 0.0 and a.max() <= 1.0))  # a NaN fails both comparisons
    assert out.tobytes() == quantize(src).tobytes()  # written whatever the range, sign of zero included


@settings(max_examples=400, deadline=None)
@given(st.one_of(_grids(np.float32), _grids(np.float64)), st.booleans())
def test_checked_quantize_is_quantize_bit_for_bit_or_declines(arr: np.ndarray, strided: bool) -> None:
    src = arr[:, ::2] if strided else arr
    got = kernels.checked_quantize(src)
    if _valid(src):
        assert got is not None
        want = _reference_grid(src)
        assert got.dtype == np.float32 and got.shape == want.shape
        assert got.tobytes() == want.tobytes()  # sign of zero included
        assert as_grid(src, src.shape).tobytes() == want.tobytes()
    else:
        assert got is None
        with pytest.raises(ValueError):
            as_grid(src, src.shape)


def test_as_grid_names_the_problem_after_the_compiled_pass_declines() -> None:
    g = np.zeros((3, 3), np.float32)
    with pytest.raises(ValueError, match="no activity"):
        as_grid(g, (3, 3))
    g[1, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        as_grid(g, (3, 3))
    g[1, 1] = 1.5
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        as_grid(g, (3, 3))


def _reference_box(grid: np.ndarray) -> tuple[int, int, int, int] | None:
    rows = np.flatnonzero(grid.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(grid.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


@settings(max_examples=400, deadline=None)
@given(hnp.arrays(np.float32, st.tuples(st.integers(1, 40), st.integers(1, 40)),
                  elements=st.sampled_from([0.0, 0.0, 0.0, -0.0, 2.0**-40, 0.25, 1.0, np.nan])),
       st.integers(0, 3), st.integers(0, 3))
def test_nonzero_box_is_the_numpy_support_box(grid: np.ndarray, r: int, c: int) -> None:
    for g in (grid, grid[r:, c:], grid[::2, 1::3]):
        assert kernels.nonzero_box(g) == _reference_box(g)


def _runs_reference(grid: np.ndarray, box: tuple[int, int, int, int]) -> list[list[int]]:
    """The maximal runs of nonzero cells of each row of ``box``, from numpy's flags: (row, first, end)."""
    r0, r1, c0, c1 = box
    out: list[list[int]] = []
    for r in range(r0, r1):
        flags = np.concatenate(([False], grid[r, c0:c1] != 0, [False]))
        edges = np.flatnonzero(flags[1:] != flags[:-1]).reshape(-1, 2)
        out += [[r, c0 + int(a), c0 + int(b)] for a, b in edges]
    return out


@settings(max_examples=400, deadline=None)
@given(hnp.arrays(np.float32, st.tuples(st.integers(1, 12), st.integers(1, 40)),
                  elements=st.sampled_from([0.0, -0.0, 2.0**-24, 0.5, 1.0, np.nan])), st.data())
def test_spans_are_the_maximal_nonzero_runs_of_the_box(grid: np.ndarray, data: st.DataObject) -> None:
    # Rows up to 40 wide, any box in the grid: runs that cross or end on the 8-cell words the kernel reads, -0.0
    # taken as zero, NaN as nonzero.
    rows, cols = grid.shape
    r0 = data.draw(st.integers(0, rows))
    r1 = data.draw(st.integers(r0, rows))
    c0 = data.draw(st.integers(0, cols))
    c1 = data.draw(st.integers(c0, cols))
    box = (r0, r1, c0, c1)
    got = kernels.spans(np.ascontiguousarray(grid), box)
    assert got.dtype == np.int64 and got.shape[1:] == (3,)
    assert got.tolist() == _runs_reference(grid, box)


@given(st.lists(st.tuples(st.integers(-5, 500), st.floats(allow_nan=True, allow_infinity=True),
                          st.floats(-1e3, 1e3), st.floats(-720, 720)), max_size=8))
def test_plain_tuples_parse_as_the_general_path_parses_them(objects: list[tuple[int, float, float, float]]) -> None:
    class Posed:
        def __init__(self, t: int, x: float, y: float, r: float) -> None:
            self.type, self.x, self.y, self.rotation = t, x, y, r

    finite = all(math.isfinite(v) for o in objects for v in o[1:])
    posed = [Posed(*o) for o in objects]
    if not finite:
        with pytest.raises(ValueError, match="finite"):
            as_objects(objects)
        with pytest.raises(ValueError, match="finite"):
            as_objects(posed)
        return
    got, want = as_objects(objects), as_objects(posed)
    assert got.types.dtype == want.types.dtype and got.types.tolist() == want.types.tolist()
    assert got.poses.tobytes() == want.poses.tobytes()


def _reference_learned(w: np.ndarray, i: np.ndarray, beta: float, fuzzy: bool) -> np.ndarray:
    """``Level.learn``'s law as numpy computed it before the compiled pass."""
    w64, i64 = w.astype(np.float64), i.astype(np.float64)
    new = beta * np.minimum(i64, w64) + (1.0 - beta) * w64 if fuzzy else beta * i64 + (1.0 - beta) * w64
    return np.clip(quantize(new), 0.0, 1.0)


_QUANTA = st.one_of(st.sampled_from([0.0, -0.0, 1.0, 2.0**-24, 0.5, 1.0 - 2.0**-24]),
                    st.integers(0, 2**24).map(lambda k: k * 2.0**-24))


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 7), st.integers(1, 7), st.data(),
       st.one_of(st.sampled_from([0.0, 1.0, 0.08, 0.5, 1e-9]), st.floats(0.0, 1.0)), st.booleans())
def test_learned_weights_are_the_numpy_law_bit_for_bit(rows: int, cols: int, data: st.DataObject, beta: float,
                                                       fuzzy: bool) -> None:
    shape = (rows, cols)
    w = data.draw(hnp.arrays(np.float32, shape, elements=_QUANTA))
    i = data.draw(hnp.arrays(np.float32, shape, elements=_QUANTA))
    got = kernels.learned_weights(w, i, beta, fuzzy)
    assert got.tobytes() == _reference_learned(w, i, beta, fuzzy).tobytes()


@settings(max_examples=400, deadline=None)
@given(st.one_of(_grids(np.float32), _grids(np.float64)), st.booleans(), st.integers(-10, 10), st.integers(-10, 10))
def test_quantising_into_the_registered_place_is_quantise_then_shift_bit_for_bit(arr: np.ndarray, strided: bool,
                                                                                  dx: int, dy: int) -> None:
    src = arr[:, ::2] if strided else arr
    got = kernels.checked_quantize_shifted(src, dx, dy)
    if not _valid(src):
        assert got is None
        return
    assert got is not None
    want = shift_grid(_reference_grid(src), dx, dy)
    assert got[0].dtype == np.float32 and got[0].tobytes() == want.tobytes()  # sign of zero included
    assert got[1] == _reference_box(want)


# Centroids of many magnitudes (cancellations, sums beyond float64 range) and counts on both sides of numpy's
# blocks of 8 and of the plain-float limit of 128.
_coord = st.one_of(st.floats(-1e3, 1e3), st.floats(-1e308, 1e308), st.sampled_from([1e16, 1.0, -1e16, 0.5, -0.0]))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(_coord, _coord), min_size=1, max_size=140))
def test_plain_float_centroid_is_numpys_mean_bit_for_bit(points: list[tuple[float, float]]) -> None:
    objs = Objects(np.zeros(len(points), np.int64), np.array([(x, y, 0.0) for x, y in points], np.float64))
    got, want = centroid(objs), centroid_reference(objs)
    assert np.array(got).tobytes() == np.array(want).tobytes()  # NaN and inf included


_pose_values = st.one_of(st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 5e-324]), st.floats(-1e6, 1e6))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(_pose_values, _pose_values, _pose_values), min_size=1, max_size=9),
       st.one_of(st.integers(-200, 200), _pose_values), st.one_of(st.integers(-200, 200), _pose_values))
def test_shifted_objects_move_x_and_y_and_keep_each_rotation_bit_for_bit(poses: list[tuple[float, float, float]],
                                                                         dx: float, dy: float) -> None:
    # Rotations of -0.0 and +0.0 among them: one addition over whole rows must leave every rotation's bits alone.
    objs = Objects(np.arange(len(poses), dtype=np.int64), np.array(poses, np.float64))
    moved = objs.shifted(dx, dy)
    expected = np.array([(x + dx, y + dy, r) for x, y, r in poses], np.float64)
    assert moved.poses.tobytes() == expected.tobytes()
    assert objs.poses.tobytes() == np.array(poses, np.float64).tobytes()  # the input is not written
    assert objs.shifted(dx, dy) is moved
