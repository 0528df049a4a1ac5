"""The bare-socket client of ``artgrid bench service`` reads the same replies as httpx from a real server."""

from __future__ import annotations

import asyncio
import json

import pytest

from service.bench.service import _raw_clients, _raw_run, _RawClient

ARCH = [{"type": "beam", "x": 100, "y": 110}, {"type": "cube", "x": 90, "y": 90}, {"type": "cube", "x": 110, "y": 90}]


def test_raw_client_reads_what_httpx_reads(server) -> None:  # type: ignore[no-untyped-def]
    with server.client() as c:
        assert c.post("/observe", json={"cell": "raw", "mode": "learn", "objects": ARCH}).status_code == 200
        body = {"cell": "raw", "mode": "recognize", "objects": [{**o, "x": o["x"] - 40} for o in ARCH]}
        expected = c.post("/observe", json=body).json()
        missing = {"cell": "nowhere", "mode": "recognize", "objects": ARCH}
        refused = c.post("/observe", json=missing)
    raw = _RawClient(server.url)
    try:
        # Several requests on one connection: each reply is read whole, none bleeds into the next.
        for _ in range(3):
            status, text = raw.request("POST", "/observe", body)
            assert status == 200
            assert json.loads(text) == expected
            assert expected["recognized"] is True
        status, text = raw.request("POST", "/observe", missing)
        assert (status, json.loads(text)) == (refused.status_code, refused.json())
        assert status == 404
        status, text = raw.request("GET", "/healthz")
        assert status == 200 and json.loads(text)
    finally:
        raw.close()
    stats = _raw_run(server.url, [body] * 4)
    assert stats["requests"] == 4 and stats["median_ms"] > 0
    # Several connections at once, each reading whole replies; a refused request is an error, not a figure.
    many = asyncio.run(_raw_clients(server.url, [body] * 12, 3))
    assert many["requests"] == 12 and many["median_ms"] > 0
    with pytest.raises(RuntimeError, match="404"):
        asyncio.run(_raw_clients(server.url, [missing] * 2, 2))
