"""Calibration from four ArUco markers: a tilted view's workspace recovered, and detection through it."""

import numpy as np
import pytest

from service.perception import CalibrationError, Catalog, detect
from service.perception.evaluation import Figures, score_scene
from service.perception.markers import DEFAULT_MARKERS, calibrate_from_markers, format_layout, parse_layout
from service.perception.tablecam import table_shot

CAT = Catalog.default()
CORNERS = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 200.0], [0.0, 200.0]])


def test_tilted_views_are_recovered_at_the_corners_and_detected_through() -> None:
    worst = 0.0
    fig = Figures()
    for seed in range(30):
        shot = table_shot(seed, tilted=True)
        assert shot.params["tilted"] and shot.markers
        fit = calibrate_from_markers(shot.image)
        assert sorted(fit.found) == [0, 1, 2, 3]
        # Where the workspace corners appear in the (distorted) image, mapped back through the fit.
        err = np.hypot(*(fit.calibration.to_workspace(shot.to_image(CORNERS)) - CORNERS).T)
        worst = max(worst, float(err.max()))
        fig.add(score_scene(shot.objects, detect(shot.image, fit.calibration), CAT))
    assert worst <= 1.0
    d = fig.as_dict()
    assert d["scenes_exact"] >= 0.99 and d["phantom_rate"] <= 0.005, d
    assert d["median_centre_error"] <= 0.5 and d["median_rotation_error"] <= 1.0, d


def test_missing_markers_are_named() -> None:
    shot = table_shot(3, tilted=True, markers=False)
    with pytest.raises(CalibrationError, match=r"found 0 of the 4 .*missing ids: 0, 1, 2, 3"):
        calibrate_from_markers(shot.image)
    marked = table_shot(3, tilted=True)
    # Four of five markers are enough; three of four are not.
    assert len(calibrate_from_markers(marked.image, {**DEFAULT_MARKERS, 7: (100.0, -30.0)}).found) == 4
    layout = {1: DEFAULT_MARKERS[1], 2: DEFAULT_MARKERS[2], 3: DEFAULT_MARKERS[3], 9: (0.0, 0.0)}
    with pytest.raises(CalibrationError, match=r"found 3 of the 4 .*missing ids: 9"):
        calibrate_from_markers(marked.image, layout)


def test_layouts_read_and_write() -> None:
    text = format_layout(DEFAULT_MARKERS)
    assert text == "0:-18,-18 1:218,-18 2:218,218 3:-18,218"
    assert parse_layout(text) == DEFAULT_MARKERS
    assert parse_layout("4:0,0; 5:10,0; 6:10,10; 7:0,10")[6] == (10.0, 10.0)
    for bad, message in (
        ("0:1,1 1:2,2 2:3,3", "4 to"),
        ("0:1,1 1:2,2 2:3,3 3:x,4", "ID:X,Y"),
        ("0:1,1 0:2,2 2:3,3 3:4,4", "twice"),
        ("0:1,1 1:2,2 2:3,3 3:1e9,4", "finite"),
    ):
        with pytest.raises(CalibrationError, match=message):
            parse_layout(bad)
