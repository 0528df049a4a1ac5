"""The grid renderer gives every cell exactly the value of the earlier whole-canvas rendering.

The observation log stores object lists and replay renders them again, so a rendering that moved a
single cell by one step would change replayed memories. The reference is the earlier renderer, kept frozen
in :mod:`service.bench.render_reference` (the bench times it beside the current one).
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from service.bench.render_reference import reference_patch, render_reference
from service.perception import Catalog, render
from service.perception.objects import MAX_SCALE, MIN_SCALE
from service.perception.raster import coverage, coverage_patch

_TYPES = [t.id for t in Catalog.default()]

# Positions anywhere on and around a 200-cell grid, integers and halves as well as arbitrary floats,
# with extra weight on the edges where footprints are clipped.
_coord = st.one_of(
    st.floats(-40.0, 240.0, allow_nan=False),
    st.integers(-20, 220).map(float),
    st.integers(-40, 480).map(lambda k: k / 2.0),
    st.sampled_from([0.0, 200.0, 199.0, 1.0]).flatmap(lambda e: st.floats(e - 15.0, e + 15.0)),
)
_rotation = st.one_of(
    st.floats(-720.0, 720.0, allow_nan=False),
    st.sampled_from([0.0, 45.0, 90.0, 120.0, 180.0, -90.0, 359.999]),
)
_scale = st.one_of(st.floats(MIN_SCALE, MAX_SCALE), st.floats(0.5, 2.0), st.just(1.0))
_object = st.tuples(st.sampled_from(_TYPES), _coord, _coord, _rotation, _scale)


@st.composite
def _scenes(draw: st.DrawFn) -> list[tuple[int, float, float, float, float]]:
    objects = draw(st.lists(_object, max_size=8))
    # Overlap: copies of drawn objects nudged by less than a cell, or turned.
    for o in draw(st.lists(st.sampled_from(objects), max_size=3)) if objects else []:
        dx = draw(st.floats(-3.0, 3.0))
        objects.append((o[0], o[1] + dx, o[2] - dx / 2, o[3] + draw(st.floats(-30.0, 30.0)), o[4]))
    return objects


_shapes = st.one_of(st.just((200, 200)), st.tuples(st.integers(1, 240), st.integers(1, 240)))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(objects=_scenes(), shape=_shapes)
def test_render_equals_the_whole_canvas_rendering(
    objects: list[tuple[int, float, float, float, float]], shape: tuple[int, int]
) -> None:
    got = render(objects, size=shape)
    want = render_reference(objects, shape)
    assert got.dtype == want.dtype == np.float32
    assert got.shape == want.shape
    assert np.array_equal(got, want)


@settings(max_examples=150, deadline=None)
@given(objects=_scenes(), factor=st.sampled_from([2, 3, 4, 6, 8]), shape=_shapes)
def test_coverage_patch_equals_the_whole_canvas_patch(
    objects: list[tuple[int, float, float, float, float]], factor: int, shape: tuple[int, int]
) -> None:
    cat = Catalog.default()
    polys = [cat[t].footprint(x, y, r, s) for (t, x, y, r, s) in objects]
    got, origin = coverage_patch(polys, shape, factor)
    want, want_origin = reference_patch(polys, shape, factor)
    assert origin == want_origin
    assert got.dtype == want.dtype and np.array_equal(got, want)
    assert np.array_equal(coverage(polys, shape, factor)[origin[0] :, origin[1] :][: got.shape[0], : got.shape[1]], got)


def test_reference_is_not_trivially_empty() -> None:
    # The property above compares real drawings: a scene of the bench's kind covers cells with edge values.
    g = render_reference([(100, 100.3, 100.7, 17.0, 1.0), (101, 110.0, 95.0, 33.0, 1.0)], (200, 200))
    assert g.sum() > 400.0 and np.any((g > 0.0) & (g < 1.0))
