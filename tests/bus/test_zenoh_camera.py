"""The empty-table image over Zenoh: ``artgrid/<cell>/background`` stores it, and later images use it."""

from __future__ import annotations

from typing import Any

import zenoh

from schemas import CameraInfo, ErrorReply, ObserveReply
from service.perception import encode_image
from service.perception.tablecam import table_shot

Service = Any  # conftest.Service


def _get(session: zenoh.Session, key: str, payload: bytes) -> zenoh.Reply:
    replies = list(session.get(key, payload=payload, encoding=zenoh.Encoding("image/jpeg"), timeout=20))
    assert len(replies) == 1
    return replies[0]


def test_background_over_zenoh(service: Service, raw: zenoh.Session) -> None:
    shot = table_shot(11, table="wood", count=3, width=320, height=240, tilted=False)
    empty = table_shot(11, table="wood", count=3, width=320, height=240, tilted=False, empty=True)
    refused = _get(raw, "artgrid/zcam/background", encode_image(shot.image, "jpeg", 90))
    assert refused.err is not None
    err = ErrorReply.model_validate_json(refused.err.payload.to_bytes())
    assert err.error == "bad_input" and "shows 3 object(s)" in err.message
    reply = _get(raw, "artgrid/zcam/background", encode_image(empty.image, "jpeg", 90))
    assert reply.ok is not None, reply.err and reply.err.payload.to_bytes()
    info = CameraInfo.model_validate_json(reply.ok.payload.to_bytes())
    assert info.cell == "zcam" and info.background and info.background_size == [320, 240]
    # A learn of an image of another size now names the mismatch: the stored image is in use.
    other = table_shot(11, table="wood", count=3, width=400, height=300, tilted=False)
    learn = _get(raw, "artgrid/zcam/learn", encode_image(other.image, "jpeg", 90))
    assert learn.err is not None and "same camera" in learn.err.payload.to_bytes().decode()
    ok = _get(raw, "artgrid/zcam/learn", encode_image(shot.image, "jpeg", 90))
    assert ok.ok is not None
    assert len(ObserveReply.model_validate_json(ok.ok.payload.to_bytes()).objects) == 3
