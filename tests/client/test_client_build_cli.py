"""``artgrid build`` against a real server without Zenoh: a dry run plans from a scene file and a supply image,
refusals are one line with the exit code of the contract, and the client's ``build``/``build_status``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from client import ARTgridClient, InvalidInput, NotFound, Unavailable

if TYPE_CHECKING:
    from tests.client.conftest import Server

ARTGRID = str(Path(sys.executable).with_name("artgrid"))
TOKEN = "client-test-token"
GATE = [
    {"type": "beam", "x": 100, "y": 110},
    {"type": "cube", "x": 90, "y": 90},
    {"type": "cube", "x": 110, "y": 90},
]
LOOSE = [("beam", 40, 170, 0.0), ("cube", 170, 40, 0.0), ("cube", 170, 170, 0.0)]


def run(args: list[str], url: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ARTGRID_")}
    env.update(ARTGRID_URL=url, ARTGRID_API_TOKEN=TOKEN)
    return subprocess.run([ARTGRID, "build", *args], capture_output=True, text=True, env=env, timeout=120)


@pytest.fixture()
def taught(art: ARTgridClient, cell: str) -> int:
    reply = art.learn(GATE, cell=cell, sequence=[0, 1, 2])
    assert reply.ga2.category is not None
    return reply.ga2.category


def test_dry_run_from_a_scene_and_a_supply_image(
    server: Server, cell: str, taught: int, tmp_path: Path, render_png: Callable[..., bytes]
) -> None:
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps([{**o, "x": o["x"] + 30} for o in GATE]))  # the gate, 30 units to the right
    supply = tmp_path / "supply.png"
    supply.write_bytes(render_png(LOOSE))
    done = run(["--cell", cell, "--scene", str(scene), "--parts", str(supply), "--dry-run", "--json"], server.url)
    assert done.returncode == 0, done.stderr
    order = json.loads(done.stdout)
    assert order["category"] == taught and [p["type"] for p in order["parts"]] == [101, 100, 100]
    # built where the scene stood: each part goes where the scene showed it
    assert [(round(p["x"]), round(p["y"])) for p in order["plan"]] == [(130, 110), (120, 90), (140, 90)]
    table = run(["--cell", cell, "--category", str(taught), "--parts", str(supply), "--dry-run"], server.url)
    assert table.returncode == 0 and "dry run: nothing was sent" in table.stdout and "101" in table.stdout


def test_refusals_are_one_line_with_the_contract_code(
    server: Server, cell: str, taught: int, tmp_path: Path, render_png: Callable[..., bytes]
) -> None:
    short = tmp_path / "short.png"
    short.write_bytes(render_png(LOOSE[:2]))
    r = run(["--cell", cell, "--category", str(taught), "--parts", str(short), "--dry-run"], server.url)
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "cube (100): 2 needed, 1 given" in r.stderr and "parts_missing" in r.stderr
    parts = tmp_path / "parts.json"
    parts.write_text(json.dumps([{"type": t, "x": x, "y": y} for t, x, y, _ in LOOSE]))
    # this service runs without Zenoh: an order cannot be sent
    sent = run(["--cell", cell, "--category", str(taught), "--parts", str(parts), "--wait"], server.url)
    assert sent.returncode == 1 and "no_bridge_link" in sent.stderr, sent.stderr
    usage = run(["--cell", cell, "--parts", str(parts)], server.url)
    assert usage.returncode == 2 and "--category" in usage.stderr
    bad_origin = run(["--cell", cell, "--category", "1", "--parts", str(parts), "--origin", "1,2,3,4"], server.url)
    assert bad_origin.returncode == 2 and "X,Y or X,Y,ROT" in bad_origin.stderr


def test_client_build_and_status(art: ARTgridClient, cell: str, taught: int) -> None:
    parts = [{"type": t, "x": x, "y": y} for t, x, y, _ in LOOSE]
    order = art.build(cell, {"category": taught, "parts": parts, "publish": False, "origin": {"x": 60, "y": 100}})
    assert order.plan is not None and round(order.plan[0].x) == 60
    with pytest.raises(InvalidInput) as refused:
        art.build(cell, {"category": taught, "parts": parts[:1], "publish": False})
    assert refused.value.error == "parts_missing"
    with pytest.raises(Unavailable) as off:
        art.build(cell, {"category": taught, "parts": parts})
    assert off.value.error == "no_bridge_link"
    with pytest.raises(NotFound) as unknown:
        art.build_status(cell, order.order_id)  # planned only: nothing to follow
    assert unknown.value.error == "build_not_found"
    with pytest.raises(InvalidInput):
        art.build(cell, {"parts": parts})  # no structure named: refused before sending
