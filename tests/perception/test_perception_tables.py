"""Detection on ordinary tables: the acceptance figures over 200 shots of the harder camera."""

from functools import cache

import pytest

from service.perception import Catalog, detect
from service.perception.evaluation import Figures, score_scene
from service.perception.tablecam import table_shot

CAT = Catalog.default()
SHOTS = 200


@cache
def _figures() -> dict[str, float]:
    fig = Figures()
    for seed in range(SHOTS):
        shot = table_shot(seed)
        fig.add(score_scene(shot.objects, detect(shot.image, shot.calibration), CAT))
    return fig.as_dict()


def test_two_hundred_shots_meet_the_figures() -> None:
    d = _figures()
    assert d["scenes"] == SHOTS and d["objects"] > 3 * SHOTS
    assert d["scenes_exact"] >= 0.99, d
    assert d["phantom_rate"] <= 0.005, d
    assert d["type_accuracy"] >= 0.995, d
    assert d["median_centre_error"] <= 0.5, d
    assert d["median_rotation_error"] <= 1.0, d


@pytest.mark.parametrize("table", ["pink", "mat", "wood"])
def test_tinted_and_textured_tables_give_no_phantoms(table: str) -> None:
    for seed in range(6):
        shot = table_shot(seed, table=table, count=3)
        s = score_scene(shot.objects, detect(shot.image, shot.calibration), CAT)
        assert s.phantoms == 0 and s.missed == 0, (table, seed, s)


def test_an_empty_table_is_empty_on_every_kind() -> None:
    for seed in range(10):
        shot = table_shot(seed, empty=True)
        assert detect(shot.image, shot.calibration) == [], (seed, shot.table)


def test_the_empty_table_image_is_used_as_the_table() -> None:
    for seed in range(6):
        shot = table_shot(seed, table="wood", count=4)
        empty = table_shot(seed, table="wood", count=4, empty=True)
        s = score_scene(shot.objects, detect(shot.image, shot.calibration, background=empty.image), CAT)
        assert s.exact, (seed, s)


def test_an_empty_table_image_of_another_size_is_refused() -> None:
    shot = table_shot(1, count=2)
    other = table_shot(1, count=2, width=320, height=240, empty=True)
    with pytest.raises(ValueError, match="same camera"):
        detect(shot.image, shot.calibration, background=other.image)


def test_the_jpeg_a_camera_sends_is_detected_as_its_picture() -> None:
    # Detection decodes JPEG bytes whole and then reduces them as it reduces an array (no
    # reduced-size decoding, which moves block edges), so both give the same objects.
    for seed in range(4):
        shot = table_shot(seed, count=4)
        assert shot.jpeg.startswith(b"\xff\xd8") and len(shot.jpeg) < shot.image.nbytes
        assert detect(shot.jpeg, shot.calibration) == detect(shot.image, shot.calibration), seed
