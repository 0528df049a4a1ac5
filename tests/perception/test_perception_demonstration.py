import numpy as np
import pytest

from service.perception import (
    Catalog,
    EmptySceneError,
    ImageDecodeError,
    InvalidObjectError,
    SceneObject,
    UnknownObjectType,
    encode_image,
    random_scene,
    render_image,
    sequence_from_frames,
)

CAT = Catalog.default()


def _order(truth: list[SceneObject], objects: tuple[object, ...], sequence: tuple[int, ...]) -> list[int]:
    """Ground-truth index of each sequence step, matched by type and nearest centre."""
    out = []
    for i in sequence:
        o = objects[i]
        k = min(
            (j for j, t in enumerate(truth) if t.type == o.type),  # type: ignore[attr-defined]
            key=lambda j: (truth[j].x - o.x) ** 2 + (truth[j].y - o.y) ** 2,  # type: ignore[attr-defined]
        )
        out.append(k)
    return out


@pytest.mark.parametrize("steps", range(1, 9))
def test_image_demonstrations_recover_the_order(steps: int) -> None:
    truth = random_scene(300 + steps, steps, touching=0.5)
    # The teacher starts from an empty table, then adds one block per frame.
    frames = [
        encode_image(render_image(truth[:k], seed=10 * steps + k, jpeg_quality=85), "jpeg", 90)
        for k in range(steps + 1)
    ]
    demo = sequence_from_frames(frames)
    assert len(demo.objects) == steps
    assert _order(truth, demo.objects, demo.sequence) == list(range(steps))
    assert demo.frames == tuple(range(1, steps + 1))
    assert demo.ignored_frames == (0,)
    assert demo.disappeared == ()


def test_object_list_frames_with_repeats_and_several_per_frame() -> None:
    a = SceneObject(100, 50.0, 50.0, 0.0)
    b = SceneObject(101, 150.0, 40.0, 10.0)
    c = SceneObject(102, 20.0, 40.0, 0.0)  # same frame as b, same y, smaller x: comes first
    d = SceneObject(103, 100.0, 150.0, 0.0)
    nudged = SceneObject(100, 51.5, 49.0, 2.0)
    frames = [[a], [a], [nudged, b, c], [nudged, b, c], [nudged, b, c, d]]
    demo = sequence_from_frames(frames)
    assert [(o.type, o.x) for o in demo.objects] == [(100, 51.5), (102, 20.0), (101, 150.0), (103, 100.0)]
    assert demo.sequence == (0, 1, 2, 3)
    assert demo.frames == (0, 2, 2, 4)
    assert demo.ignored_frames == (1, 3)


def test_same_frame_additions_ordered_by_y_then_x() -> None:
    objs = [SceneObject(100, 150.0, 100.0), SceneObject(100, 50.0, 100.0), SceneObject(101, 100.0, 30.0)]
    demo = sequence_from_frames([objs])
    assert [(o.x, o.y) for o in demo.objects] == [(100.0, 30.0), (50.0, 100.0), (150.0, 100.0)]


def test_disappearance_is_reported_not_raised() -> None:
    a = SceneObject(100, 50.0, 50.0)
    b = SceneObject(101, 150.0, 150.0)
    c = SceneObject(102, 100.0, 100.0)
    demo = sequence_from_frames([[a], [a, b], [b], [b, c]])
    assert [o.type for o in demo.objects] == [101, 102]
    assert len(demo.disappeared) == 1
    assert demo.disappeared[0].frame == 2 and demo.disappeared[0].object.type == 100
    assert demo.ignored_frames == ()


def test_a_block_moved_beyond_the_gate_counts_as_removed_and_added() -> None:
    a = SceneObject(100, 50.0, 50.0)
    far = SceneObject(100, 90.0, 50.0)
    demo = sequence_from_frames([[a], [far]])
    assert [o.x for o in demo.objects] == [90.0] and demo.frames == (1,)
    assert [d.object.x for d in demo.disappeared] == [50.0]
    kept = sequence_from_frames([[a], [far]], gate=50.0)
    assert kept.frames == (0,) and kept.disappeared == ()


def test_types_do_not_track_into_each_other() -> None:
    demo = sequence_from_frames([[("cube", 50, 50, 0)], [("beam", 50, 50, 0)]])
    assert [o.type for o in demo.objects] == [101]
    assert [d.object.type for d in demo.disappeared] == [100]


def test_mixed_image_and_list_frames() -> None:
    truth = random_scene(5, 3)
    frames: list[object] = [truth[:1], render_image(truth[:2], seed=1), truth]
    demo = sequence_from_frames(frames)  # type: ignore[arg-type]
    assert _order(truth, demo.objects, demo.sequence) == [0, 1, 2]
    assert demo.disappeared == ()


def test_errors() -> None:
    with pytest.raises(EmptySceneError, match="at least one frame"):
        sequence_from_frames([])
    with pytest.raises(EmptySceneError, match="no objects"):
        sequence_from_frames([[], []])
    with pytest.raises(EmptySceneError):
        sequence_from_frames([render_image([], seed=1)])
    with pytest.raises(UnknownObjectType, match="frame 1"):
        sequence_from_frames([[("cube", 1, 1, 0)], [("gear", 1, 1, 0)]])
    with pytest.raises(InvalidObjectError, match="frame 0"):
        sequence_from_frames([[(100, 1, 1)]])
    with pytest.raises(InvalidObjectError, match="expected image bytes"):
        sequence_from_frames([42])  # type: ignore[list-item]
    with pytest.raises(InvalidObjectError, match="frames must be a list"):
        sequence_from_frames(b"\x89PNG")  # type: ignore[arg-type]
    with pytest.raises(ImageDecodeError, match="neither PNG nor JPEG"):
        sequence_from_frames([b"not an image"])
    with pytest.raises(InvalidObjectError, match="gate"):
        sequence_from_frames([[("cube", 1, 1, 0)]], gate=0.0)


def test_empty_array_frame_is_an_image_error() -> None:
    with pytest.raises(ImageDecodeError, match="zero-size"):
        sequence_from_frames([np.zeros((0, 0, 3), np.uint8)])
