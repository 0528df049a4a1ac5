"""The harder synthetic camera keeps its ground truth; the evaluation counts what it should."""

import cv2
import numpy as np
import pytest

from service.perception import Catalog, SceneObject
from service.perception.evaluation import Figures, score_scene
from service.perception.tablecam import DEFAULT_MARKERS, TABLES, table_shot

CAT = Catalog.default()


def test_same_seed_same_shot_and_tables_vary() -> None:
    a, b = table_shot(3), table_shot(3)
    assert np.array_equal(a.image, b.image) and a.objects == b.objects
    assert {table_shot(i, count=1).table for i in range(25)} == set(TABLES)
    assert all(60 <= table_shot(i, count=1).params["jpeg_quality"] <= 95 for i in range(8))


def test_blocks_are_drawn_where_the_truth_says() -> None:
    for i in range(6):
        shot = table_shot(i, tilted=i % 2 == 0)
        hsv = cv2.cvtColor(shot.image, cv2.COLOR_BGR2HSV)
        for o in shot.objects:
            u, v = shot.calibration.to_image([[o.x, o.y]])[0]
            px = hsv[int(v), int(u)]
            want = cv2.cvtColor(np.array([[CAT[o.type].colour_bgr]], np.uint8), cv2.COLOR_BGR2HSV)[0, 0]
            d = abs(int(px[0]) - int(want[0]))
            assert min(d, 180 - d) <= 8 and px[1] > 120, (i, o, px, want)


def test_empty_table_matches_the_scene_away_from_blocks() -> None:
    shot = table_shot(5, table="wood", count=4)
    empty = table_shot(5, table="wood", count=4, empty=True)
    assert empty.objects == []
    diff = np.abs(shot.image.astype(np.int16) - empty.image.astype(np.int16)).max(axis=2)
    o = shot.objects[0]
    u, v = shot.calibration.to_image([[o.x, o.y]])[0]
    assert diff[int(v), int(u)] > 60
    assert float(np.median(diff)) < 12  # noise and JPEG only: a different photograph of the same table


def test_tilted_view_has_markers_outside_the_workspace() -> None:
    shot = table_shot(2, tilted=True)
    assert shot.markers == DEFAULT_MARKERS
    h, w = shot.image.shape[:2]
    corners = shot.calibration.to_image([[0, 0], [200, 0], [200, 200], [0, 200]])
    assert np.all((corners >= 0) & (corners <= [w, h]))
    # Not the identity: the workspace fills only part of the image.
    assert float(np.ptp(corners[:, 0])) < 0.95 * w


def test_scene_scores() -> None:
    truth = [SceneObject(100, 50, 50, 10), SceneObject(101, 120, 80, 30), SceneObject(102, 150, 150, 0)]
    found = [SceneObject(100, 50.5, 50, 100.5), SceneObject(103, 120, 81, 30), SceneObject(101, 10, 10, 0)]
    s = score_scene(truth, found, CAT)
    assert (s.phantoms, s.missed, s.wrong_type, s.exact) == (1, 1, 1, False)
    assert s.centre_errors == pytest.approx((0.5, 1.0))
    assert s.rotation_errors == pytest.approx((0.5,))  # the cube's 90-degree symmetry
    fig = Figures()
    fig.add(s)
    fig.add(score_scene(truth[:1], found[:1], CAT))
    d = fig.as_dict()
    assert d["scenes_exact"] == 0.5 and d["phantom_rate"] == pytest.approx(1 / 4)
    assert d["type_accuracy"] == pytest.approx(2 / 3)
