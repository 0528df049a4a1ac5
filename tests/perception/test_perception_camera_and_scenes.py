import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import service.perception as perception
from service.perception import Catalog, InvalidObjectError, random_scene, render_image
from service.perception.camera import TABLE_BGR
from service.perception.scenes import TOUCH_GAP, overlaps

CAT = Catalog.default()


def test_camera_draws_type_colours_on_a_table() -> None:
    img = render_image(
        [("cube", 50, 50, 0), ("beam", 150, 50, 0), ("cylinder", 50, 150, 0), ("prism", 150, 150, 0)],
        seed=3,
        noise=0.0,
        lighting=0.0,
        colour_jitter=0.0,
    )
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    for name, (x, y) in [("cube", (50, 50)), ("beam", (150, 50)), ("cylinder", (50, 150)), ("prism", (150, 155))]:
        u, v = int(x * 640 / 200), int(y * 480 / 200)
        assert np.abs(img[v, u].astype(int) - np.array(CAT[name].colour_bgr)).max() <= 3, name
    corner = img[5, 5].astype(int)
    assert np.abs(corner - np.array(TABLE_BGR)).max() < 20
    # A dark outline lies just inside the cube's edge (x = 40 .. 60 units -> 128 .. 192 px).
    row = img[int(50 * 2.4), 120:140].astype(int).sum(axis=1)
    assert row.min() < 200 < row.max()


def test_camera_is_seeded_and_options_matter() -> None:
    scene = random_scene(1, 4)
    a = render_image(scene, seed=5)
    assert np.array_equal(a, render_image(scene, seed=5))
    assert not np.array_equal(a, render_image(scene, seed=6))
    lit = render_image(scene, seed=5, lighting=0.5, noise=0.0)
    flat = render_image(scene, seed=5, lighting=0.0, noise=0.0)
    assert float(np.abs(lit.astype(int) - flat.astype(int)).mean()) > 5.0
    small = render_image(scene, 100, 80, seed=5, jpeg_quality=50)
    assert small.shape == (80, 100, 3)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"noise": -1.0}, "noise"),
        ({"blur": float("nan")}, "blur"),
        ({"jpeg_quality": 0}, "jpeg_quality"),
        ({"lighting": 2.0}, "lighting"),
        ({"width": 0}, "image size"),
        ({"height": 5000}, "image size"),
        ({"outline": -1.0}, "outline"),
    ],
)
def test_camera_rejects_bad_options(kwargs: dict[str, object], fragment: str) -> None:
    with pytest.raises(InvalidObjectError, match=fragment):
        render_image([("cube", 50, 50, 0)], **kwargs)  # type: ignore[arg-type]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), count=st.integers(1, 8))
def test_random_scenes_do_not_overlap_and_stay_inside(seed: int, count: int) -> None:
    scene = random_scene(seed, count, touching=0.5)
    assert len(scene) == count
    polys = [CAT[o.type].footprint(o.x, o.y, o.rotation, o.scale) for o in scene]
    for i, p in enumerate(polys):
        assert p.min() >= 8.0 - 1e-9 and p.max() <= 192.0 + 1e-9
        assert 0.85 <= scene[i].scale <= 1.15
        for q in polys[i + 1 :]:
            assert not overlaps(p, q)
    assert random_scene(seed, count, touching=0.5) == scene


def test_some_pairs_touch() -> None:
    touching = 0
    for seed in range(5):
        scene = random_scene(seed, 6, touching=0.6)
        polys = [CAT[o.type].footprint(o.x, o.y, o.rotation, o.scale) for o in scene]
        touching += sum(overlaps(p, q, clearance=2 * TOUCH_GAP) for i, p in enumerate(polys) for q in polys[i + 1 :])
    assert touching >= 5


def test_overlap_test() -> None:
    a = CAT["cube"].footprint(50, 50)
    assert overlaps(a, CAT["cube"].footprint(60, 50))
    assert not overlaps(a, CAT["cube"].footprint(70, 50))  # shared edge only
    assert overlaps(a, CAT["cube"].footprint(70.5, 50), clearance=1.0)
    assert not overlaps(a, CAT["cube"].footprint(80, 80, 45))


def test_public_names() -> None:
    assert sorted(perception.__all__) == sorted(
        [
            "DEFAULT_WORKSPACE",
            "GRID_SIZE",
            "Calibration",
            "CalibrationError",
            "Catalog",
            "CatalogError",
            "Demonstration",
            "DetectedObject",
            "Disappearance",
            "EmptySceneError",
            "ImageDecodeError",
            "ImageLimits",
            "ImageTooLargeError",
            "InvalidObjectError",
            "ObjectType",
            "PerceptionError",
            "SceneObject",
            "UnknownObjectType",
            "detect",
            "encode_image",
            "load_image",
            "random_scene",
            "render",
            "render_image",
            "sequence_from_frames",
        ]
    )
    for name in perception.__all__:
        assert hasattr(perception, name)
    for err in (
        "CalibrationError",
        "CatalogError",
        "EmptySceneError",
        "ImageDecodeError",
        "ImageTooLargeError",
        "InvalidObjectError",
        "UnknownObjectType",
    ):
        assert issubclass(getattr(perception, err), perception.PerceptionError)
    assert issubclass(perception.PerceptionError, ValueError)
