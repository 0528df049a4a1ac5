"""Validation of the shared models: good input passes, bad input is a ValidationError (never a crash)."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import BaseModel, ValidationError

import schemas
from schemas import (
    ArmReply,
    ArmRequest,
    BuildOrder,
    CellConfig,
    Demonstration,
    ObjectPose,
    Observation,
    ObserveReply,
)

ALL_MODELS = [getattr(schemas, name) for name in schemas.__all__ if isinstance(getattr(schemas, name), type)]
ALL_MODELS = [m for m in ALL_MODELS if issubclass(m, BaseModel)]


def test_every_model_has_an_example_that_validates() -> None:
    assert len(ALL_MODELS) >= 20
    for model in ALL_MODELS:
        examples = model.model_json_schema().get("examples")
        assert examples, f"{model.__name__} has no example"
        for example in examples:
            model.model_validate(example)


def _obs(**kw: Any) -> dict[str, Any]:
    base: dict[str, Any] = {"cell": "c1", "objects": [{"type": "cube", "x": 10, "y": 20}]}
    base.update(kw)
    return base


def test_object_pose_accepts_id_or_name() -> None:
    assert ObjectPose(type=100, x=1, y=2).type == 100
    assert ObjectPose(type="beam", x=1, y=2).type == "beam"
    assert ObjectPose(type="cube", x=0, y=0).rotation == 0.0


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 1e9, -1e5])
def test_non_finite_or_huge_coordinates_rejected(value: float) -> None:
    with pytest.raises(ValidationError):
        ObjectPose(type=100, x=value, y=0)
    with pytest.raises(ValidationError):
        ObjectPose(type=100, x=0, y=0, rotation=value)


@pytest.mark.parametrize("name", ["", "a/b", "*", "x" * 65, "-lead", "sp ace", "ä", "a$b", "a?b", "a#b", "../x"])
def test_bad_cell_names_rejected(name: str) -> None:
    with pytest.raises(ValidationError):
        Observation.model_validate(_obs(cell=name))


@pytest.mark.parametrize("name", ["c", "cell-1", "Line1_cell07", "9" * 64])
def test_good_cell_names_accepted(name: str) -> None:
    assert Observation.model_validate(_obs(cell=name)).cell == name


def test_oversized_object_list_rejected() -> None:
    objs = [{"type": 100, "x": 1.0, "y": 1.0}] * (schemas.MAX_OBJECTS + 1)
    with pytest.raises(ValidationError, match="at most"):
        Observation.model_validate(_obs(objects=objs))


def test_observation_needs_exactly_one_source() -> None:
    with pytest.raises(ValidationError, match="exactly one"):
        Observation.model_validate({"cell": "c"})
    with pytest.raises(ValidationError, match="exactly one"):
        Observation.model_validate(_obs(image={"data": "iVBORw0KGgo="}))


def test_sequence_must_refer_to_existing_objects() -> None:
    with pytest.raises(ValidationError, match="missing objects"):
        Observation.model_validate(_obs(sequence=[0, 1]))
    with pytest.raises(ValidationError, match="more than once"):
        Observation.model_validate(_obs(objects=[{"type": 100, "x": 1, "y": 1}] * 2, sequence=[0, 0]))
    with pytest.raises(ValidationError, match="cannot go with an image"):
        Observation.model_validate({"cell": "c", "image": {"data": "iVBORw0KGgo="}, "sequence": [0]})


def test_unknown_fields_and_wrong_types_rejected() -> None:
    with pytest.raises(ValidationError):
        Observation.model_validate(_obs(colour="red"))
    with pytest.raises(ValidationError):
        Observation.model_validate(_obs(mode="forget"))
    with pytest.raises(ValidationError):
        ObjectPose.model_validate({"type": [1], "x": 1, "y": 1})
    with pytest.raises(ValidationError):
        ObjectPose.model_validate({"type": "Not A Name!", "x": 1, "y": 1})


def test_image_is_base64_decoded_and_bad_base64_rejected() -> None:
    obs = Observation.model_validate({"cell": "c", "image": {"data": "iVBORw0KGgo="}})
    assert obs.image is not None and obs.image.data == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValidationError):
        Observation.model_validate({"cell": "c", "image": {"data": "not base64!"}})


def test_demonstration_bounds() -> None:
    with pytest.raises(ValidationError):
        Demonstration.model_validate({"cell": "c", "frames": []})
    frames = [{"objects": [{"type": 100, "x": 1, "y": 1}]}] * (schemas.MAX_FRAMES + 1)
    with pytest.raises(ValidationError):
        Demonstration.model_validate({"cell": "c", "frames": frames})


def test_build_order_steps_must_be_numbered() -> None:
    example = BuildOrder.model_json_schema()["examples"][0]
    step = dict(example["assembly_sequence"][0], step=2)
    with pytest.raises(ValidationError, match="numbered"):
        BuildOrder.model_validate(dict(example, assembly_sequence=[step]))


def test_cell_config_rejects_out_of_range_parameters() -> None:
    assert CellConfig.model_validate({"ga2": {"vigilance": 0.9}}).ga2 is not None
    for bad in ({"ga1": {"vigilance": 1.5}}, {"ga2": {"beta": math.nan}}, {"ga1": {"shadow_lmax": 0}}, {"x": 1}):
        with pytest.raises(ValidationError):
            CellConfig.model_validate(bad)


def test_arm_messages_validate_tokens() -> None:
    assert ArmRequest(seq=1, verb="MOVEL", params={"x": "1.5"}).verb == "MOVEL"  # type: ignore[arg-type]
    with pytest.raises(ValidationError):
        ArmRequest.model_validate({"seq": 1, "verb": "FLY"})
    with pytest.raises(ValidationError):
        ArmRequest.model_validate({"seq": 1, "verb": "MOVEL", "params": {"x": "1 2"}})
    with pytest.raises(ValidationError):
        ArmReply.model_validate({"seq": -1, "kind": "ACK"})


def test_observe_reply_round_trips_through_json() -> None:
    example = ObserveReply.model_json_schema()["examples"][0]
    reply = ObserveReply.model_validate(example)
    assert ObserveReply.model_validate_json(reply.model_dump_json()) == reply


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True))
def test_object_pose_never_accepts_non_finite(x: float, y: float) -> None:
    try:
        pose = ObjectPose(type=100, x=x, y=y)
    except ValidationError:
        return
    assert math.isfinite(pose.x) and math.isfinite(pose.y)
    assert abs(pose.x) <= schemas.MAX_COORD and abs(pose.y) <= schemas.MAX_COORD
