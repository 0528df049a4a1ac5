"""``artgrid/<cell>/rest`` cannot be steered to another cell by dot-segments, written out or percent-encoded."""

from __future__ import annotations

import json
from typing import Any

import httpx
import zenoh


def _rest(session: zenoh.Session, cell: str, method: str, path: str) -> tuple[bool, str]:
    """(was an error, payload) of one rest query, as a third-party tool on the network would send it."""
    meta = {"method": method, "path": path, "query": "", "headers": {}}
    replies = list(session.get(f"artgrid/{cell}/rest", attachment=json.dumps(meta).encode(), timeout=30))
    assert replies, "no reply"
    reply = replies[0]
    if reply.ok is not None:
        return False, reply.ok.payload.to_string()
    assert reply.err is not None
    return True, reply.err.payload.to_string()


def test_dot_segments_cannot_leave_the_keys_cell(service: Any, raw: zenoh.Session, kit: Any) -> None:
    with httpx.Client(base_url=service.url, timeout=30) as http:
        for cell in ("pa", "pb"):
            assert http.post("/observe", json={"cell": cell, "objects": kit.SCENE}).status_code == 200
        before = http.get("/cells/pb").json()
        cells_before = [c["name"] for c in http.get("/cells").json()]
        for path in (
            "/cells/pa/../pb/reset",
            "/cells/pa/%2e%2e/pb/reset",
            "/cells/pa/%2E%2E/pb/reset",
            "/cells/pa/%252e%252e/pb/reset",
            "/cells/pa/..%2fpb/reset",
            "/cells/pa/./../pb/reset",
            "/cells/pa/../../observe",
        ):
            error, payload = _rest(raw, "pa", "POST", path)
            assert error and json.loads(payload)["error"] == "bad_input", (path, payload)
            assert "dot-segment" in json.loads(payload)["message"], (path, payload)
        assert http.get("/cells/pb").json() == before
        assert [c["name"] for c in http.get("/cells").json()] == cells_before
        # The same paths straight over REST: refused before routing or forwarding.
        for raw_path in ("/cells/pa/%2e%2e/pb", "/cells/pa/..%2Fpb"):
            r = http.get(raw_path)
            assert r.status_code == 422 and "dot-segment" in r.json()["message"], (raw_path, r.text)
        # A canonical path about the key's cell still works.
        error, payload = _rest(raw, "pa", "GET", "/cells/pa")
        assert not error and json.loads(payload)["name"] == "pa"
