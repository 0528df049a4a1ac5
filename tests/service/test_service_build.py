"""``POST /cells/{cell}/build`` on a service without Zenoh: planning works, sending is refused clearly, a supply
image is detected, and the token guards what moves a robot. The memory is compared whole (export) around
refusals."""

from __future__ import annotations

import base64
from typing import TYPE_CHECKING, Any

import httpx

from service.perception.camera import render_image
from service.perception.imageio import encode_image

if TYPE_CHECKING:
    from tests.service.conftest import Server



def memory_of(c: httpx.Client, cell: str) -> tuple[Any, Any]:
    return c.get(f"/cells/{cell}/categories").json(), c.get(f"/cells/{cell}").json()

GATE = [
    {"type": "beam", "x": 100.0, "y": 110.0},
    {"type": "cube", "x": 90.0, "y": 90.0},
    {"type": "cube", "x": 110.0, "y": 90.0},
]
SUPPLY = [("cube", 30, 30, 20), ("beam", 40, 170, 60), ("cube", 170, 40, 0), ("cylinder", 170, 170, 0)]


def _png(objects: list[tuple[str, float, float, float]]) -> str:
    return base64.b64encode(encode_image(render_image(objects, 400, 400, seed=3))).decode()


def _teach(c: httpx.Client, cell: str) -> int:
    r = c.post("/observe", json={"cell": cell, "mode": "learn", "objects": GATE, "sequence": [0, 1, 2]})
    assert r.status_code == 200, r.text
    return int(r.json()["ga2"]["category"])


def test_without_zenoh_an_order_is_planned_but_not_sent(module_server: Server) -> None:
    with module_server.client() as c:
        ga2 = _teach(c, "nz-build")
        before = memory_of(c, "nz-build")
        r = c.post("/cells/nz-build/build", json={"category": ga2, "parts_image": {"data": _png(SUPPLY)}})
        assert r.status_code == 503 and r.json()["error"] == "no_bridge_link", r.text
        assert "--no-zenoh" in r.json()["message"]
        body: dict[str, Any] = {"category": ga2, "parts_image": {"data": _png(SUPPLY)}, "publish": False}
        r = c.post("/cells/nz-build/build", json=body)
        assert r.status_code == 200, r.text
        order = r.json()
        # the 400 px image spans the 200-unit workspace: the detected parts come back in workspace units
        assert sorted((p["type"], round(p["x"]), round(p["y"])) for p in order["parts"]) == [
            (100, 30, 30), (100, 170, 40), (101, 40, 170)
        ]  # fmt: skip
        assert [p["type"] for p in order["parts"]] == [101, 100, 100]  # in step order: the beam first
        short = c.post("/cells/nz-build/build", json={**body, "parts_image": {"data": _png(SUPPLY[:2])}})
        assert short.status_code == 422 and short.json()["error"] == "parts_missing"
        junk = c.post("/cells/nz-build/build", json={**body, "parts_image": {"data": "aGVsbG8="}})
        assert junk.status_code == 422 and junk.json()["message"].startswith("parts_image: ")
        assert memory_of(c, "nz-build") == before


def test_sending_needs_the_token_planning_does_not(spawn: Any) -> None:
    server = spawn(env={"ARTGRID_API_TOKEN": "s3cret"})
    with server.client(token="s3cret") as owner, server.client() as anyone:
            ga2 = _teach(owner, "tok-build")
            parts = [{"type": t, "x": x, "y": y} for t, x, y, _ in SUPPLY]
            sent = anyone.post("/cells/tok-build/build", json={"category": ga2, "parts": parts})
            assert sent.status_code == 401 and sent.json()["error"] == "unauthorized"
            plan = anyone.post("/cells/tok-build/build", json={"category": ga2, "parts": parts, "publish": False})
            assert plan.status_code == 200, plan.text
