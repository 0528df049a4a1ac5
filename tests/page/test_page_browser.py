"""The memory page in a real headless chromium against a real ``artgrid serve``.

Observations go in through the REST API (httpx); the page must show the categories they made, pick up new ones
without a reload, and answer through its own form. A screenshot goes to ``artifacts/page.png``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import pytest

from service.perception.camera import render_image
from service.perception.imageio import encode_image

if TYPE_CHECKING:  # test modules cannot import conftest at run time
    from tests.page.conftest import PageUnderTest, Server

pytestmark = pytest.mark.browser

TOWER = [
    {"type": "beam", "x": 100, "y": 110, "rotation": 0},
    {"type": "cube", "x": 90, "y": 90, "rotation": 0},
    {"type": "cube", "x": 110, "y": 90, "rotation": 0},
]
TOWER_SHIFTED = [
    {"type": "beam", "x": 103, "y": 112, "rotation": 4},
    {"type": "cube", "x": 92, "y": 91, "rotation": 10},
    {"type": "cube", "x": 113, "y": 92, "rotation": 0},
]
TOWER_TALL = [*TOWER, {"type": "cube", "x": 100, "y": 70, "rotation": 45}]
GATE = [
    {"type": "cylinder", "x": 70, "y": 100, "rotation": 0},
    {"type": "cylinder", "x": 130, "y": 100, "rotation": 0},
    {"type": "beam", "x": 100, "y": 75, "rotation": 0},
    {"type": "prism", "x": 100, "y": 125, "rotation": 30},
    {"type": "beam", "x": 100, "y": 150, "rotation": 90},
]


def observe(api: httpx.Client, cell: str, objects: list[dict[str, Any]], **extra: Any) -> dict[str, Any]:
    r = api.post("/observe", json={"cell": cell, "mode": "learn", "objects": objects, **extra})
    assert r.status_code == 200, r.text
    reply: dict[str, Any] = r.json()
    return reply


def open_cell(put: PageUnderTest, server: Server, cell: str) -> Any:
    page = put.page
    page.goto(f"{server.url}/#cell={cell}")
    page.wait_for_selector('#live[data-state="live"]')
    page.wait_for_selector(f'.cell[data-cell="{cell}"][aria-pressed="true"]')
    return page


def test_page_shows_the_categories_of_a_cell(
    api: httpx.Client, server: Server, page: PageUnderTest, artifacts: Path
) -> None:
    cell = "page-shows"
    observe(api, cell, TOWER, sequence=[0, 1, 2])
    observe(api, cell, TOWER_SHIFTED)
    observe(api, cell, GATE, sequence=[0, 1, 2, 3, 4])
    observe(api, cell, TOWER_TALL, sequence=[0, 1, 2, 3])
    tree = api.get(f"/cells/{cell}/categories").json()
    assert tree["ga1_count"] >= 1 and tree["ga2_count"] >= 2

    p = open_cell(page, server, cell)
    rows = p.locator(".ga1-row")
    rows.first.wait_for()
    assert rows.count() == tree["ga1_count"]
    assert p.locator(".card.level-2").count() == tree["ga2_count"]

    for node in tree["tree"]:
        ga1 = node["category"]
        card = p.locator(f'.card[data-level="1"][data-id="{ga1["id"]}"]')
        assert card.locator("figcaption").inner_text().split() == ["Ga1", f"#{ga1['id']}", "n", "=", str(ga1["count"])]
        for child in node["children"]:
            c = p.locator(f'.ga1-row[data-ga1="{ga1["id"]}"] .card[data-level="2"][data-id="{child["id"]}"]')
            assert f"n = {child['count']}" in c.inner_text()
            # The prototype image really loaded (a broken image has no natural width).
            img = c.locator("img")
            img.wait_for()
            assert p.wait_for_function("(img) => img.complete && img.naturalWidth > 0", arg=img.element_handle())
            objs = c.locator(".overlay g.obj")
            assert objs.count() == len(child["mto"])
            for i, mto in enumerate(child["mto"]):
                g = objs.nth(i)
                assert float(g.get_attribute("opacity")) == pytest.approx(mto["activity"], abs=1e-3)
                transform = g.get_attribute("transform")
                angle = float(re.search(r"rotate\((-?[\d.e+-]+)\)", transform).group(1))  # type: ignore[union-attr]
                assert angle == pytest.approx(-mto["rotation"], abs=1e-6)
            steps = c.locator(".overlay g.step text")
            assert steps.evaluate_all("els => els.map(e => e.textContent)") == [
                str(s["step"]) for s in child["assembly_sequence"]
            ]

    # Type colours follow the catalog: cube red, beam blue, cylinder green, prism yellow.
    legend = p.locator("#legend").inner_text()
    for name in ("cube", "beam", "cylinder", "prism"):
        assert name in legend
    fills = set(p.locator(".overlay g.obj > *:not(title)").evaluate_all("els => els.map(e => e.getAttribute('fill'))"))
    assert {"#dc2828", "#2850dc", "#28aa3c", "#ebc828"} <= fills

    recent = p.locator("#recent li.obs")
    assert recent.count() == 4
    newest = api.get(f"/page/cells/{cell}/recent").json()[0]
    assert f"Ga2 #{newest['ga2']['category']}" in recent.first.inner_text()

    assert page.errors == []
    p.screenshot(path=str(artifacts / "page.png"), full_page=True)


def test_page_updates_without_reload(api: httpx.Client, server: Server, page: PageUnderTest) -> None:
    cell = "page-live"
    observe(api, cell, TOWER)
    p = open_cell(page, server, cell)
    p.locator(".card.level-2").first.wait_for()
    assert p.locator(".card.level-2").count() == 1
    p.evaluate("window.__sameDocument = true")

    reply = observe(api, cell, GATE)
    assert reply["ga2"]["created"]
    new_card = p.locator(f'.card[data-level="2"][data-id="{reply["ga2"]["category"]}"]')
    new_card.wait_for()
    p.wait_for_function("document.querySelectorAll('#recent li.obs').length === 2")
    assert p.evaluate("window.__sameDocument") is True
    counts = p.locator(f'.cell[data-cell="{cell}"] .cell-counts')
    p.wait_for_function("(el) => el.textContent.includes('2 obs')", arg=counts.element_handle())
    assert page.errors == []


def test_page_form_sends_objects_and_images(
    server: Server, page: PageUnderTest, tmp_path: Path, artifacts: Path
) -> None:
    cell = "page-form"
    p = page.page
    p.goto(server.url + "/")
    p.wait_for_selector('#live[data-state="live"]')

    p.fill("#f-cell", cell)
    p.fill("#f-objects", "[{not json")
    p.click("#f-send")
    p.wait_for_selector('#reply[data-state="error"]')
    assert "not valid JSON" in p.inner_text("#reply")

    p.fill("#f-objects", json.dumps({"objects": TOWER, "sequence": [0, 1, 2]}))
    p.click("#f-send")
    p.wait_for_selector('#reply[data-state="done"]')
    text = p.inner_text("#reply")
    assert "Ga1 → category 0 (new)" in text and "observation #" in text
    # The new cell appears in the cell list and becomes the one shown.
    p.wait_for_selector(f'.cell[data-cell="{cell}"][aria-pressed="true"]')
    p.locator(".card.level-2").first.wait_for()

    image = tmp_path / "tower.png"
    scene = [(o["type"], o["x"], o["y"], o["rotation"]) for o in TOWER]
    image.write_bytes(encode_image(render_image(scene, 400, 400, seed=3)))
    p.check('input[name="source"][value="image"]')
    p.select_option("#f-mode", "recognize")
    p.set_input_files("#f-image", str(image))
    p.click("#f-send")
    p.wait_for_selector('#reply[data-state="done"]')
    reply = json.loads(p.text_content("#reply pre") or "")
    assert reply["mode"] == "recognize" and reply["cell"] == cell
    assert sorted(o["name"] for o in reply["objects"]) == ["beam", "cube", "cube"]
    assert reply["ga1"]["category"] == 0
    assert page.errors == []
    p.screenshot(path=str(artifacts / "page-form.png"), full_page=True)
