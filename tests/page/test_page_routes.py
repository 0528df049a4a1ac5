"""The page's routes over HTTP, and the event stream's life cycle.

The HTTP tests talk to a real ``artgrid serve``. The life-cycle tests drive ``EventStream`` as an ASGI app
over a real, started ``CellHub``: the ASGI ``receive``/``send`` pair is the only thing played by the test,
so the client's disconnect can be given at a chosen moment and the hub checked afterwards.
"""

from __future__ import annotations

import asyncio
import json
import re
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import pytest

import schemas
from service.api.page import EventStream
from service.core import CellHub
from service.perception.catalog import Catalog
from service.settings import Settings

if TYPE_CHECKING:  # test modules cannot import conftest at run time
    from tests.page.conftest import Server

STATIC = Path(__file__).resolve().parents[2] / "service" / "api" / "static"
SCENE: list[dict[str, Any]] = [
    {"type": "beam", "x": 60, "y": 150, "rotation": 0},
    {"type": "cube", "x": 50, "y": 130, "rotation": 0},
]


def test_page_is_served_with_a_strict_content_security_policy(api: httpx.Client) -> None:
    r = api.get("/")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    csp = r.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "unsafe-inline" not in csp
    # No inline script or style: everything the page runs comes from its own files.
    assert re.search(r"<script(?![^>]*\bsrc=)", r.text) is None
    assert "style=" not in r.text and "<style" not in r.text
    for asset, kind in (("/page/page.js", "javascript"), ("/page/page.css", "css")):
        a = api.get(asset)
        assert a.status_code == 200 and kind in a.headers["content-type"]
    assert api.get("/page/missing.js").status_code == 404


def test_page_script_builds_the_page_from_text_nodes_only() -> None:
    # Data from the service must never be parsed as markup.
    script = (STATIC / "page.js").read_text(encoding="utf-8")
    for sink in ("innerHTML", "outerHTML", "insertAdjacentHTML", "document.write", "eval(", "new Function"):
        assert sink not in script


def test_catalog_route_gives_the_service_catalog(api: httpx.Client) -> None:
    payload = api.get("/page/catalog.json").json()
    catalog = Catalog.default()
    assert [t["id"] for t in payload["types"]] == [t.id for t in catalog]
    colours = {t["name"]: t["colour"] for t in payload["types"]}
    assert colours == {"cube": "#dc2828", "beam": "#2850dc", "cylinder": "#28aa3c", "prism": "#ebc828"}
    beam = next(t for t in payload["types"] if t["name"] == "beam")
    xs = [p[0] for p in beam["polygon"]]
    ys = [p[1] for p in beam["polygon"]]
    assert (max(xs) - min(xs), max(ys) - min(ys)) == pytest.approx((40.0, 20.0))
    prism = next(t for t in payload["types"] if t["name"] == "prism")
    assert len(prism["polygon"]) == 3 and min(p[1] for p in prism["polygon"]) < 0  # apex toward -y


def test_recent_gives_the_latest_replies_newest_first(api: httpx.Client) -> None:
    cell = "page-recent"
    ids = []
    for dx in (0, 40, 80):
        scene = [{**o, "x": o["x"] + dx} for o in SCENE]
        r = api.post("/observe", json={"cell": cell, "objects": scene})
        assert r.status_code == 200, r.text
        ids.append(r.json()["observation_id"])
    got = api.get(f"/page/cells/{cell}/recent", params={"limit": 2})
    assert got.status_code == 200
    assert [x["observation_id"] for x in got.json()] == ids[::-1][:2]
    assert api.get("/page/cells/no-such-cell/recent").status_code == 404
    assert api.get("/page/cells/bad%20name/recent").status_code == 422


def test_events_stream_carries_every_observe_reply(server: Server, api: httpx.Client) -> None:
    cell = "page-events"
    with httpx.Client(base_url=server.url, timeout=60.0) as sse, sse.stream("GET", "/events") as stream:
        assert stream.status_code == 200
        assert stream.headers["content-type"].startswith("text/event-stream")
        assert "content-length" not in stream.headers
        lines = stream.iter_lines()
        assert next(lines).startswith("retry:")
        assert next(lines) == ": connected"
        reply = api.post("/observe", json={"cell": cell, "mode": "learn", "objects": SCENE}).json()
        event, data = None, None
        for line in lines:
            if line.startswith("event: "):
                event = line.removeprefix("event: ")
            elif line.startswith("data: "):
                data = json.loads(line.removeprefix("data: "))
            elif line == "" and event is not None:
                if data is not None and data.get("cell") == cell:
                    break
                event, data = None, None
        assert event == "observe"
        assert data is not None
        assert data["observation_id"] == reply["observation_id"]
        assert data["ga2"]["category"] == reply["ga2"]["category"]


class _Client:
    """The ASGI side of one browser connection: what was sent to it, and a disconnect to give."""

    def __init__(self) -> None:
        self.bodies: list[bytes] = []
        self.started: dict[str, Any] = {}
        self.arrived = asyncio.Event()
        self.leave = asyncio.Event()

    async def receive(self) -> dict[str, Any]:
        await self.leave.wait()
        return {"type": "http.disconnect"}

    async def send(self, message: dict[str, Any]) -> None:
        if message["type"] == "http.response.start":
            self.started = message
        else:
            self.bodies.append(message["body"])
        self.arrived.set()

    async def until(self, text: bytes) -> None:
        while not any(text in b for b in self.bodies):
            self.arrived.clear()
            await asyncio.wait_for(self.arrived.wait(), timeout=60)

    def text(self) -> bytes:
        return b"".join(self.bodies)


def _with_hub(tmp_path: Path, body: Any) -> None:
    async def main() -> None:
        hub = CellHub(Settings(data_dir=tmp_path / "data", zenoh_enabled=False))
        await hub.start()
        try:
            await body(hub)
        finally:
            await hub.close()

    # Playwright's sync API keeps an event loop running in this thread once a browser test has run.
    with ThreadPoolExecutor(max_workers=1) as pool:
        pool.submit(asyncio.run, main()).result()


def _observation(cell: str) -> schemas.Observation:
    return schemas.Observation.model_validate({"cell": cell, "objects": SCENE})


def test_event_stream_sends_heartbeats_and_unsubscribes_on_disconnect(tmp_path: Path) -> None:
    async def body(hub: CellHub) -> None:
        client = _Client()
        task = asyncio.ensure_future(
            EventStream(hub, heartbeat=0.05)({"type": "http"}, client.receive, client.send)  # type: ignore[arg-type]
        )
        await client.until(b": connected")
        assert client.started["status"] == 200
        assert len(hub._listeners) == 1  # the hub has no public count of its listeners
        await hub.observe(_observation("stream-life"))
        await client.until(b"event: observe")
        await client.until(b": heartbeat")
        client.leave.set()
        await asyncio.wait_for(task, timeout=60)
        assert hub._listeners == []
        sent = len(client.bodies)
        await hub.observe(_observation("stream-life"))
        assert len(client.bodies) == sent

    _with_hub(tmp_path, body)


def test_event_stream_tells_a_client_that_fell_behind_to_resync(tmp_path: Path) -> None:
    async def body(hub: CellHub) -> None:
        reply = await hub.observe(_observation("stream-slow"))
        client = _Client()
        task = asyncio.ensure_future(
            EventStream(hub, buffer=2)({"type": "http"}, client.receive, client.send)  # type: ignore[arg-type]
        )
        await client.until(b": connected")
        # Five replies before the stream runs again: more than it holds for one client.
        listener = hub._listeners[0]
        for _ in range(5):
            listener(reply)
        await client.until(b"event: resync")
        assert client.text().count(b"event: observe") <= 2
        client.leave.set()
        await asyncio.wait_for(task, timeout=60)

    _with_hub(tmp_path, body)
