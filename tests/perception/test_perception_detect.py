"""Detection against ground truth drawn by the synthetic camera from seeded random layouts."""

from collections.abc import Callable, Sequence

import numpy as np
import pytest

from service.perception import (
    Calibration,
    Catalog,
    DetectedObject,
    SceneObject,
    detect,
    encode_image,
    random_scene,
    render,
    render_image,
)

CAT = Catalog.default()
Match = Callable[[Sequence[object], Sequence[object]], list[tuple[int, int, float]]]


def _conditions(i: int) -> dict[str, object]:
    """Varied camera conditions: noise 1-4, blur 0.3-0.9, JPEG or not, some lighting."""
    rng = np.random.default_rng(1000 + i)
    quality = [None, 75, 90][i % 3]
    return {
        "noise": float(rng.uniform(1.0, 4.0)),
        "blur": float(rng.uniform(0.3, 0.9)),
        "lighting": float(rng.uniform(0.0, 0.3)),
        "jpeg_quality": quality,
    }


def test_random_scenes_types_centres_rotations(match: Match) -> None:
    total = correct = 0
    centre: list[float] = []
    rot: list[float] = []
    for i in range(40):
        truth = random_scene(i, 6, touching=0.4)
        found = detect(render_image(truth, seed=i, **_conditions(i)))  # type: ignore[arg-type]
        assert len(found) == len(truth), f"scene {i}: {len(found)} objects for {len(truth)}"
        for a, b, d in match(truth, found):
            total += 1
            t, f = truth[a], found[b]
            correct += int(t.type == f.type)
            centre.append(d)
            if t.type == f.type:
                rot.append(CAT[t.type].rotation_error(t.rotation, f.rotation))
            assert 0.0 <= f.confidence <= 1.0
    assert total == 240
    assert correct / total >= 0.99
    assert float(np.median(centre)) <= 1.0
    assert float(np.median(rot)) <= 2.0
    assert max(centre) < 3.0


@pytest.mark.parametrize("name", ["cube", "beam", "cylinder", "prism"])
def test_touching_blocks_of_one_colour_are_separated(name: str, match: Match) -> None:
    for i in range(4):
        truth = random_scene(50 + i, 7, types=[name], touching=0.9)
        found = detect(render_image(truth, seed=i, jpeg_quality=85, noise=3.0))
        assert len(found) == 7, f"scene {i}: {len(found)} of 7 {name}s"
        pairs = match(truth, found)
        assert all(found[b].type == CAT.resolve(name) for _, b, _ in pairs)
        assert max(d for _, _, d in pairs) < 1.5


@pytest.mark.parametrize("name", ["cube", "beam", "prism"])
def test_all_rotations(name: str) -> None:
    t = CAT[name]
    errors = []
    for start in (0, 120, 240):
        rotations = [start + 15 * k + 3.7 for k in range(8)]
        truth = [SceneObject(t.id, 30.0 + 45.0 * (k % 4), 55.0 + 90.0 * (k // 4), r) for k, r in enumerate(rotations)]
        found = detect(render_image(truth, seed=start, jpeg_quality=90))
        assert len(found) == 8
        for f in found:
            k = min(range(8), key=lambda j: (truth[j].x - f.x) ** 2 + (truth[j].y - f.y) ** 2)
            errors.append(t.rotation_error(truth[k].rotation, f.rotation))
            assert 0.0 <= f.rotation < t.symmetry_deg
    assert float(np.median(errors)) <= 2.0
    assert max(errors) <= 5.0


@pytest.mark.parametrize("scale", [0.85, 1.0, 1.15])
def test_scale_is_estimated_from_size(scale: float) -> None:
    truth = [SceneObject(CAT.resolve(n), 40.0 + 40.0 * k, 100.0, 20.0 * k, scale) for k, n in enumerate(CAT.ids)]
    found = detect(render_image(truth, seed=3, jpeg_quality=85))
    assert [f.type for f in sorted(found, key=lambda o: o.x)] == list(CAT.ids)
    for f in found:
        assert f.scale == pytest.approx(scale, rel=0.03)


def test_disc_rotation_is_zero() -> None:
    found = detect(render_image([("cylinder", 100, 100, 77)], seed=2))
    assert [(f.type, f.rotation) for f in found] == [(102, 0.0)]


def test_round_trip_resonance(resonance: Callable[[np.ndarray, np.ndarray], float]) -> None:
    for i in range(10):
        truth = random_scene(200 + i, 6, touching=0.4)
        original = render(truth)
        image = encode_image(render_image(truth, seed=i, noise=2.0, jpeg_quality=85), "jpeg", 90)
        again = render(detect(image))
        assert resonance(original, again) >= 0.95, f"scene {i}"
    # The resonance is not trivially high: a one-unit shift of the same scene already costs.
    shifted = [SceneObject(o.type, o.x + 3.0, o.y, o.rotation, o.scale) for o in truth]
    assert resonance(original, render(shifted)) < 0.9


def test_bytes_and_array_agree() -> None:
    truth = random_scene(7, 5)
    img = render_image(truth, seed=7)
    assert detect(encode_image(img, "png")) == detect(img)


@pytest.mark.parametrize(("width", "height"), [(320, 240), (641, 481), (800, 800), (1024, 576)])
def test_other_image_sizes(width: int, height: int, match: Match) -> None:
    truth = random_scene(11, 6)
    found = detect(render_image(truth, width, height, seed=1, jpeg_quality=90))
    assert sorted(f.type for f in found) == sorted(t.type for t in truth)
    assert float(np.median([d for _, _, d in match(truth, found)])) < 0.5


def test_homography_calibration(match: Match) -> None:
    cal = Calibration.from_points(
        [[90, 40], [560, 70], [620, 450], [30, 420]], [[0, 0], [200, 0], [200, 200], [0, 200]]
    )
    truth = random_scene(21, 6, touching=0.3)
    image = render_image(truth, seed=5, calibration=cal, jpeg_quality=90)
    found = detect(image, calibration=cal)
    pairs = match(truth, found)
    assert len(found) == 6 and all(truth[a].type == found[b].type for a, b, _ in pairs)
    assert float(np.median([d for _, _, d in pairs])) < 0.5
    # Without the calibration the same image gives different (wrong) positions.
    plain = detect(image)
    assert float(np.median([d for _, _, d in match(truth, plain)])) > 5.0


def test_empty_table_gives_no_objects() -> None:
    assert detect(render_image([], seed=4, lighting=0.3, noise=4.0, jpeg_quality=75)) == []


def test_results_are_ordered_and_typed() -> None:
    found = detect(render_image(random_scene(9, 6), seed=9))
    assert all(isinstance(f, DetectedObject) for f in found)
    keys = [(f.y, f.x) for f in found]
    assert keys == sorted(keys)
    assert all(isinstance(v, float) for f in found for v in (f.x, f.y, f.rotation, f.scale, f.confidence))


def test_custom_catalog_colour_and_shape() -> None:
    cat = Catalog.from_mapping(
        {"types": [{"id": 7, "name": "tile", "shape": "square", "size": 30, "colour": "#ff00ff"}]}
    )
    img = render_image([("tile", 100, 100, 30)], catalog=cat, seed=1)
    found = detect(img, catalog=cat)
    assert len(found) == 1 and found[0].type == 7
    assert found[0].x == pytest.approx(100, abs=0.5) and found[0].rotation == pytest.approx(30, abs=2)
