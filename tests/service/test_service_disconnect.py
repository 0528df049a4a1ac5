"""A client that goes away in the middle of its request body is one quiet log line and a 499 in /metrics.

It is the client's doing, not the server's: no traceback, no 500 counted, and memory unchanged.
"""

from __future__ import annotations

import socket
import time

from prometheus_client.parser import text_string_to_metric_families

from .conftest import Server, memory_of

CUBE = {"type": "cube", "x": 100.0, "y": 100.0}

#: (method, path, content type, the part of the body sent before the client disconnects)
CUT_SHORT = [
    ("POST", "/observe", "application/json", b'{"cell": "k", "objects": ['),
    ("POST", "/observe", "multipart/form-data; boundary=xx", b'--xx\r\nContent-Disposition: form-data; name="cell"'),
    ("POST", "/demonstrations", "application/json", b'{"cell": "k", "frames": ['),
    ("POST", "/cells/new-cell", "application/json", b'{"ga2": {"vigil'),
    ("POST", "/cells/k/import?replace=true", "application/octet-stream", b"PK\x03\x04"),
    ("POST", "/cells/k/background", "image/png", b"\x89PNG\r\n\x1a\n"),
]


def _send_part_and_leave(server: Server, method: str, path: str, ctype: str, part: bytes) -> None:
    with socket.create_connection(("127.0.0.1", server.port), timeout=30) as s:
        head = (f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: {ctype}\r\n"
                f"Content-Length: {len(part) + 10_000}\r\n\r\n").encode()
        s.sendall(head + part)
        time.sleep(0.3)  # the server is reading the body when the client goes


def _requests_by_status(text: str) -> dict[str, float]:
    counts: dict[str, float] = {}
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            if sample.name == "artgrid_http_requests_total":
                status = sample.labels["status"]
                counts[status] = counts.get(status, 0.0) + sample.value
    return counts


def test_a_client_leaving_mid_body_is_not_a_server_error(spawn) -> None:  # type: ignore[no-untyped-def]
    server = spawn("--log-level", "info")
    with server.client() as c:
        assert c.post("/observe", json={"cell": "k", "objects": [CUBE]}).status_code == 200
        before = memory_of(c, "k")
        for method, path, ctype, part in CUT_SHORT:
            _send_part_and_leave(server, method, path, ctype, part)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            counts = _requests_by_status(c.get("/metrics").text)
            if counts.get("499", 0) >= len(CUT_SHORT):
                break
            time.sleep(0.2)
        assert counts.get("499") == len(CUT_SHORT), counts
        assert not any(status.startswith("5") for status in counts), counts
        assert memory_of(c, "k") == before
        assert c.get("/cells/new-cell").status_code == 404
        assert c.post("/observe", json={"cell": "k", "mode": "recognize", "objects": [CUBE]}).status_code == 200
    log = server.log()
    assert "Traceback" not in log and "Exception in ASGI application" not in log, log[-3000:]
    gone = [line for line in log.splitlines() if "went away" in line]
    assert len(gone) == len(CUT_SHORT), log[-3000:]
