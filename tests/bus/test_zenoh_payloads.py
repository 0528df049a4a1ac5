"""How the Zenoh endpoint reads keys, attachments and payloads (no sessions needed)."""

from __future__ import annotations

import json

import pytest

from schemas import ErrorReply
from service.bus.zenoh_bus import (
    decode_observation,
    error_reply,
    key_chunks_for,
    parse_attachment,
)
from service.core.errors import BadInput, PayloadTooLarge

SCENE = [{"type": "cube", "x": 90, "y": 100, "rotation": 0}]
PNG = b"\x89PNG\r\n\x1a\n" + b"\x00" * 32
LIMIT = 65536


def body(**fields: object) -> bytes:
    return json.dumps({"objects": SCENE, **fields}).encode()


def test_cell_comes_from_the_key_when_the_payload_has_none() -> None:
    obs = decode_observation("artgrid/line-3/observe", body(), "application/json", {}, max_bytes=LIMIT)
    assert obs.cell == "line-3"
    assert obs.mode == "learn"
    assert obs.objects is not None and obs.objects[0].x == 90


def test_a_payload_naming_another_cell_is_refused() -> None:
    with pytest.raises(BadInput, match=r"names cell 'b'.*names cell 'a'"):
        decode_observation("artgrid/a/observe", body(cell="b"), "application/json", {}, max_bytes=LIMIT)


def test_queryable_fixes_the_mode_and_a_contradicting_payload_is_refused() -> None:
    obs = decode_observation("artgrid/a/recognize", body(), None, {}, mode="recognize", max_bytes=LIMIT)
    assert obs.mode == "recognize"
    with pytest.raises(BadInput, match="contradicts"):
        decode_observation("artgrid/a/recognize", body(mode="learn"), None, {}, mode="recognize", max_bytes=LIMIT)
    with pytest.raises(BadInput, match="contradicts"):
        decode_observation("artgrid/a/learn", body(), None, {"mode": "recognize"}, mode="learn", max_bytes=LIMIT)


def test_attachment_sets_the_mode_of_a_put() -> None:
    obs = decode_observation("artgrid/a/observe", body(), None, {"mode": "recognize"}, max_bytes=LIMIT)
    assert obs.mode == "recognize"
    with pytest.raises(BadInput, match="mode='fast'"):
        decode_observation("artgrid/a/observe", body(), None, {"mode": "fast"}, max_bytes=LIMIT)


def test_image_bytes_travel_raw_with_their_encoding() -> None:
    obs = decode_observation("artgrid/a/observe", PNG, "image/png", {"mode": "recognize"}, max_bytes=LIMIT)
    assert obs.image is not None
    assert obs.image.encoding == "image/png"
    assert bytes(obs.image.data) == PNG
    assert obs.mode == "recognize" and obs.cell == "a"


@pytest.mark.parametrize(
    ("payload", "encoding", "pattern"),
    [
        (b"not json", "zenoh/bytes", "payload is not JSON"),
        (b"", "application/json", "empty payload"),
        (json.dumps({"objects": [{"type": "cube", "x": "far"}]}).encode(), None, r"objects\.0\.x"),
        (json.dumps({"objects": SCENE, "image": {"data": ""}}).encode(), None, "exactly one"),
        (json.dumps({"objects": SCENE, "colour": 1}).encode(), None, "colour"),
    ],
)
def test_bad_payloads_name_the_problem(payload: bytes, encoding: str | None, pattern: str) -> None:
    with pytest.raises(BadInput, match=pattern):
        decode_observation("artgrid/a/observe", payload, encoding, {}, max_bytes=LIMIT)


def test_schema_errors_carry_per_field_detail() -> None:
    payload = json.dumps({"objects": [{"type": "cube", "x": "far", "y": 1}]}).encode()
    with pytest.raises(BadInput) as info:
        decode_observation("artgrid/a/observe", payload, None, {}, max_bytes=LIMIT)
    reply = error_reply(info.value)
    assert reply.error == "bad_input"
    assert reply.detail is not None
    assert reply.detail[0]["loc"] == "objects.0.x"


def test_huge_payload_is_refused_before_parsing() -> None:
    with pytest.raises(PayloadTooLarge, match="70000 bytes"):
        decode_observation("artgrid/a/observe", b"{" * 70000, None, {}, max_bytes=LIMIT)


@pytest.mark.parametrize("key", ["artgrid/*/learn", "artgrid/-bad/learn", "artgrid/a/b/learn", "other/a/learn"])
def test_keys_that_do_not_name_one_cell_are_refused(key: str) -> None:
    with pytest.raises(BadInput, match="does not name a cell"):
        decode_observation(key, body(), None, {}, max_bytes=LIMIT)


def test_attachments_are_selector_parameters() -> None:
    assert parse_attachment(b"mode=recognize;id=7") == {"mode": "recognize", "id": "7"}
    assert parse_attachment(None) == {}
    with pytest.raises(BadInput, match="UTF-8"):
        parse_attachment(b"\xff\xfe")


def test_cell_patterns_become_key_chunks() -> None:
    assert key_chunks_for(["*"]) == ["*"]
    assert key_chunks_for(["line-*", "cell-7", "line-**"]) == ["line-$*", "cell-7"]
    assert key_chunks_for(["cell-[12]"]) == ["*"]


def test_unexpected_errors_do_not_leak_their_text() -> None:
    reply = error_reply(RuntimeError("secret path /etc/x"))
    assert isinstance(reply, ErrorReply)
    assert reply.error == "internal"
    assert "secret" not in reply.message
