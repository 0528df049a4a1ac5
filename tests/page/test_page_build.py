"""The page's build action and live arm events, in headless chromium against ``artgrid serve`` with Zenoh.

A raw Zenoh session plays the bridge: it receives the order the page sent and publishes the bridge's events,
which the page must show as they arrive (server-sent ``event: build``).
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import pytest
import zenoh
from servers import ServiceProcess, free_port

from service.perception.camera import render_image
from service.perception.imageio import encode_image

if TYPE_CHECKING:
    from tests.page.conftest import PageUnderTest

pytestmark = pytest.mark.browser

CELL = "page-build"
ARCH = [
    {"type": "beam", "x": 100, "y": 110, "rotation": 0},
    {"type": "cube", "x": 90, "y": 90, "rotation": 0},
    {"type": "cube", "x": 110, "y": 90, "rotation": 0},
]
LOOSE = [
    {"type": "beam", "x": 30, "y": 170, "rotation": 20},
    {"type": "cube", "x": 170, "y": 30, "rotation": 0},
    {"type": "cube", "x": 170, "y": 170, "rotation": 0},
]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServiceProcess]:
    """A service with its Zenoh endpoint (this module's own; the other page tests run without Zenoh)."""
    root = tmp_path_factory.mktemp("page-build")
    with ServiceProcess(data_dir=root / "data", log=root / "serve.log", zenoh_port=free_port()).running() as srv:
        yield srv


@pytest.fixture
def bridge(server: ServiceProcess) -> Iterator[tuple[zenoh.Session, list[dict[str, Any]], threading.Event]]:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([server.zenoh_endpoint]))
    orders: list[dict[str, Any]] = []
    got = threading.Event()

    def on_order(sample: zenoh.Sample) -> None:
        orders.append(json.loads(sample.payload.to_bytes()))
        got.set()

    with zenoh.open(config) as session:
        session.declare_subscriber(f"artgrid/{CELL}/build", on_order)
        token = session.liveliness().declare_token(f"artgrid/@bridges/{CELL}/page-test")
        yield session, orders, got
        token.undeclare()


def test_build_from_the_page_and_follow_the_arm(
    server: ServiceProcess, page: PageUnderTest, bridge: tuple[zenoh.Session, list[dict[str, Any]], threading.Event],
    tmp_path: Path,
) -> None:  # fmt: skip
    session, orders, got = bridge
    with httpx.Client(base_url=server.url, timeout=60) as api:
        taught = api.post("/observe", json={"cell": CELL, "mode": "learn", "objects": ARCH, "sequence": [0, 1, 2]})
        ga2 = taught.json()["ga2"]["category"]
        api.post("/observe", json={"cell": CELL, "mode": "learn", "objects": [{"type": "prism", "x": 50, "y": 50}]})
        api.post("/observe", json={"cell": CELL, "mode": "recognize", "objects": LOOSE})
    p = page.page
    p.goto(f"{server.url}/#cell={CELL}")
    p.wait_for_selector('#live[data-state="live"]')
    button = p.locator(f'.card.level-2[data-id="{ga2}"] .build-btn')
    button.wait_for()
    assert p.locator(".card.level-2 .build-btn").count() == 1  # the prism was learned without a sequence

    # From the latest observation's objects (the loose parts shown last).
    p.locator("#recent li.obs").first.wait_for()
    button.click()
    assert f"Ga2 #{ga2}" in p.locator("#b-target").inner_text()
    p.check('input[name="b-source"][value="latest"]')
    p.click("#b-send")
    p.wait_for_selector("#builds li.build")
    assert got.wait(30), "the order never reached the bridge's key"
    order = orders[0]
    assert order["category"] == ga2 and len(order["plan"]) == 3
    row = p.locator(f'#builds li[data-order="{order["order_id"]}"]')
    assert row.get_attribute("data-state") == "sent"

    for kind, step in (("accepted", None), ("step_done", 1), ("step_done", 2)):
        event = {"order_id": order["order_id"], "cell": CELL, "kind": kind, "step": step, "of": 3}
        session.put(f"artgrid/{CELL}/arm/events", json.dumps(event))
    p.wait_for_selector(f'#builds li[data-order="{order["order_id"]}"][data-state="running"]')
    p.wait_for_function(
        'id => document.querySelector(`#builds li[data-order="${id}"] progress`).value === 2', arg=order["order_id"]
    )
    session.put(f"artgrid/{CELL}/arm/events", json.dumps({"order_id": order["order_id"], "cell": CELL, "kind": "done"}))
    p.wait_for_selector(f'#builds li[data-order="{order["order_id"]}"][data-state="done"]')

    # From an uploaded image of the supply area; a short one is refused with the types named.
    supply = tmp_path / "supply.png"
    supply.write_bytes(encode_image(render_image([(o["type"], o["x"], o["y"], o["rotation"]) for o in LOOSE[:2]])))
    p.check('input[name="b-source"][value="image"]')
    p.set_input_files("#b-image", str(supply))
    p.click("#b-send")
    p.wait_for_selector("#build-reply.error")
    assert "parts_missing" in p.locator("#build-reply").inner_text()
    assert "cube (100): 2 needed, 1 given" in p.locator("#build-reply").inner_text()
    assert len(orders) == 1
    assert page.errors == [] or all("422" in e for e in page.errors), page.errors
