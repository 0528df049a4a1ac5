import numpy as np
import pytest

from service.perception import Calibration, CalibrationError


def test_identity_spans_the_workspace() -> None:
    cal = Calibration.identity(640, 480)
    pts = cal.to_workspace([[0, 0], [640, 480], [320, 240], [0.5, 0.5]])
    assert pts == pytest.approx(np.array([[0, 0], [200, 200], [100, 100], [0.5 * 200 / 640, 0.5 * 200 / 480]]))
    assert cal.to_image([[100, 100]]) == pytest.approx(np.array([[320, 240]]))
    assert cal.is_affine
    assert cal.pixel_area(np.array([[10.0, 10.0]]))[0] == pytest.approx((200 / 640) * (200 / 480))


def test_from_points_maps_the_pairs_and_inverts() -> None:
    img = [[100, 50], [540, 80], [600, 430], [40, 400]]
    ws = [[0, 0], [200, 0], [200, 200], [0, 200]]
    cal = Calibration.from_points(img, ws)
    assert cal.to_workspace(img) == pytest.approx(np.array(ws, dtype=float), abs=1e-6)
    assert cal.to_image(ws) == pytest.approx(np.array(img, dtype=float), abs=1e-6)
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 200, size=(20, 2))
    assert cal.to_workspace(cal.to_image(p)) == pytest.approx(p, abs=1e-6)
    assert not cal.is_affine


@pytest.mark.parametrize(
    ("img", "fragment"),
    [
        ([[0, 0], [1, 1], [2, 2], [0, 5]], "collinear"),
        ([[0, 0], [0, 0], [5, 5], [0, 5]], "collinear"),
        ([[0, 0], [5, 0], [5, 5]], "exactly 4"),
        ([[0, 0, 1], [5, 0, 1], [5, 5, 1], [0, 5, 1]], "(N, 2)"),
        ([[0, 0], [5, 0], [5, np.inf], [0, 5]], "non-finite"),
        ("abcd", "numbers"),
    ],
)
def test_bad_points_are_named(img: object, fragment: str) -> None:
    with pytest.raises(CalibrationError) as exc:
        Calibration.from_points(img, [[0, 0], [200, 0], [200, 200], [0, 200]])  # type: ignore[arg-type]
    assert fragment in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_bad_identity_and_matrix() -> None:
    with pytest.raises(CalibrationError, match="positive"):
        Calibration.identity(0, 480)
    with pytest.raises(CalibrationError, match="singular"):
        Calibration(np.zeros((3, 3)))
    with pytest.raises(CalibrationError, match="3 x 3"):
        Calibration(np.eye(2))
