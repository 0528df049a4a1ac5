"""A hub call (``artgrid/<cell>/call``) is about the key's cell only: it names an operation, never a path, and a
body naming another cell is refused; REST paths with dot-segments are refused before routing or forwarding."""

from __future__ import annotations

import json
from typing import Any

import httpx
import zenoh


def _call(session: zenoh.Session, cell: str, op: str, body: bytes | None = None, **args: Any) -> tuple[bool, str]:
    """(was an error, payload) of one hub call, as a third-party tool on the network would send it."""
    meta = {"op": op, "args": args, "token": None, "from": "tool"}
    kwargs: dict[str, Any] = {"attachment": json.dumps(meta).encode(), "timeout": 30}
    if body is not None:
        kwargs["payload"] = body
    replies = list(session.get(f"artgrid/{cell}/call", **kwargs))
    assert replies, "no reply"
    reply = replies[0]
    if reply.ok is not None:
        return False, reply.ok.payload.to_string()
    assert reply.err is not None
    return True, reply.err.payload.to_string()


def test_a_call_cannot_leave_the_keys_cell(service: Any, raw: zenoh.Session, kit: Any) -> None:
    with httpx.Client(base_url=service.url, timeout=30) as http:
        for cell in ("pa", "pb"):
            assert http.post("/observe", json={"cell": cell, "objects": kit.SCENE}).status_code == 200
        before = http.get("/cells/pb").json()
        cells_before = [c["name"] for c in http.get("/cells").json()]
        steering = json.dumps({"cell": "pb", "mode": "learn", "objects": kit.SCENE}).encode()
        for op, body, args, words in (
            ("observe", steering, {}, "names cell 'pb'"),
            ("demonstrate", json.dumps({"cell": "pb", "frames": [{"objects": kit.SCENE}]}).encode(), {}, "'pb'"),
            ("../pb/reset", None, {}, "unknown operation"),
            ("category", None, {"id": "../pb"}, "argument 'id'"),
        ):
            error, payload = _call(raw, "pa", op, body, **args)
            assert error and json.loads(payload)["error"] == "bad_input", (op, payload)
            assert words in json.loads(payload)["message"], (op, payload)
        assert http.get("/cells/pb").json() == before
        assert [c["name"] for c in http.get("/cells").json()] == cells_before
        # Dot-segments straight over REST: refused before routing or forwarding.
        for raw_path in ("/cells/pa/%2e%2e/pb", "/cells/pa/..%2Fpb"):
            r = http.get(raw_path)
            assert r.status_code == 422 and "dot-segment" in r.json()["message"], (raw_path, r.text)
        # A call about the key's cell works.
        error, payload = _call(raw, "pa", "cell")
        assert not error and json.loads(payload)["name"] == "pa"


def test_category_ids_are_ascii_digits(service: Any, raw: zenoh.Session, kit: Any) -> None:
    with httpx.Client(base_url=service.url, timeout=30) as http:
        assert http.post("/observe", json={"cell": "ids", "objects": kit.SCENE}).status_code == 200
    for bad in ("²", "٣", "1²"):
        replies = list(raw.get(f"artgrid/ids/categories?id={bad}", timeout=30))
        assert replies and replies[0].err is not None, bad
        error = json.loads(replies[0].err.payload.to_string())
        assert error["error"] == "bad_input" and "category id" in error["message"], (bad, error)
