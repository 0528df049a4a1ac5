"""From a structure taught by demonstration to the same structure built by the arm, every piece a real process:
a Zenoh router, ``artgrid serve`` (Zenoh client), ``artgrid sim-arm``, ``artgrid bridge`` and ``artgrid watch``.

The service plans each build from an image of the supply area (the synthetic camera over the loose parts the
arm holds), the bridge carries it out, ``GET /cells/{cell}/builds/{id}`` says done, and an image of the result
(the arm's world, rendered by the same synthetic camera over the build area) is recognized as the Ga2 category
taught. Once through REST, once through ``artgrid build --wait``.
"""

from __future__ import annotations

import base64
import json
import math
import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import zenoh
from servers import ARTGRID, CellStack

from robot_bridge.calibration import Calibration
from service.perception.camera import render_image
from service.perception.imageio import encode_image

CELL = "e2e-build"
#: The arch, in its assembly order (type, x, y, rotation), workspace units.
ARCH = [(101, 100.0, 110.0, 0.0), (100, 90.0, 90.0, 0.0), (100, 110.0, 90.0, 0.0)]
#: Two sets of loose parts: the REST build takes them from the first supply area, the CLI build from the second.
SUPPLY_A = [(100, 30.0, 25.0, 15.0), (101, 100.0, 25.0, 30.0), (100, 170.0, 25.0, 0.0)]
SUPPLY_B = [(101, 30.0, 178.0, 80.0), (100, 100.0, 178.0, 40.0), (100, 170.0, 178.0, 10.0)]
BUILD_AREA = (60.0, 100.0)  # where the REST build goes (the service's --build-area)
CLI_ORIGIN = (140.0, 100.0)


def _image(objects: list[tuple[int, float, float, float]], seed: int) -> bytes:
    return encode_image(render_image(objects, 400, 400, seed=seed))


class Stack(CellStack):
    """The cell's topology with ``artgrid watch`` on ``artgrid/<cell>/**`` at the router, writing JSON lines."""

    def __init__(self, root: Path) -> None:
        self.watch_out = root / "watch.jsonl"
        parts = [{"type": t, "x": x, "y": y, "rz": r} for t, x, y, r in SUPPLY_A + SUPPLY_B]
        super().__init__(root, parts, cell=CELL, service_args=("--build-area", f"{BUILD_AREA[0]},{BUILD_AREA[1]}"))

    def started(self) -> None:
        self.procs.spawn(
            "watch",
            [ARTGRID, "watch", f"artgrid/{CELL}/**", "--connect", self.router, "--json", "--duration", "300"],
            stdout=self.watch_out,
        )
        self.procs.wait_for("watch", r"^watching ")  # said once its subscription is declared

    def watched(self) -> list[dict[str, Any]]:
        return [json.loads(line) for line in self.watch_out.read_text().splitlines() if line.strip()]

    def built_near(self, centre: tuple[float, float]) -> list[tuple[int, float, float, float]]:
        """The arm's parts standing within 35 units of ``centre``, in workspace units (what a camera there sees)."""
        cal = Calibration.default()
        out = []
        for p in json.loads(self.world.read_text())["parts"]:
            u, v = cal.to_workspace(p["x"], p["y"])
            if math.hypot(u - centre[0], v - centre[1]) < 35:
                out.append((int(p["type"]), u, v, cal.rz_to_workspace(p["x"], p["y"], p["rz"])))
        return out


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[Stack]:
    s = Stack(tmp_path)
    try:
        yield s
    finally:
        s.stop()


def _wait(predicate: Any, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


def _recognize_image(api: httpx.Client, png: bytes) -> dict[str, Any]:
    r = api.post(
        "/observe", files={"image": ("result.png", png, "image/png")}, data={"cell": CELL, "mode": "recognize"}
    )
    assert r.status_code == 200, r.text
    reply: dict[str, Any] = r.json()
    return reply


@pytest.fixture
def api(stack: Stack) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=stack.service.url, timeout=60.0) as client:
        yield client


def test_demonstrate_then_build_from_a_supply_image_and_recognize_the_result(
    stack: Stack, api: httpx.Client, tmp_path: Path
) -> None:
    frames = [
        {"objects": [{"type": t, "x": x, "y": y, "rotation": r} for t, x, y, r in ARCH[: i + 1]]} for i in range(3)
    ]
    taught = api.post("/demonstrations", json={"cell": CELL, "frames": frames})
    assert taught.status_code == 200, taught.text
    ga2 = taught.json()["ga2"]["category"]
    assert [s["type"] for s in taught.json()["assembly_sequence"]] == [101, 100, 100]

    # A camera node's observation on the bus; repeated until the watcher (subscribed via the router) shows it.
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([stack.router]))
    with zenoh.open(config) as session:
        shifted = [{"type": t, "x": x + 15, "y": y + 20, "rotation": r} for t, x, y, r in ARCH]

        def observed() -> bool:
            session.put(f"artgrid/{CELL}/observe", json.dumps({"mode": "recognize", "objects": shifted}))
            return any(s["key"].endswith("/result") for s in stack.watched())

        _wait(observed, 60, "the watcher to show a result")

    # 1. Through REST: the structure by its category, the parts from an image of the first supply area.
    supply = base64.b64encode(_image(SUPPLY_A, seed=11)).decode()
    r = api.post(f"/cells/{CELL}/build", json={"category": ga2, "parts_image": {"data": supply}})
    assert r.status_code == 200, r.text
    order = r.json()
    assert [(p["type"], round(p["y"])) for p in order["parts"]] == [(101, 25), (100, 25), (100, 25)]

    def status() -> dict[str, Any]:
        got: dict[str, Any] = api.get(f"/cells/{CELL}/builds/{order['order_id']}").json()
        return got

    _wait(lambda: status()["state"] in ("done", "failed", "aborted"), 120, "the bridge to finish")
    assert status()["state"] == "done", status()
    assert status()["steps_done"] == 3
    built = stack.built_near(BUILD_AREA)
    assert sorted(t for t, *_ in built) == [100, 100, 101]
    result = _recognize_image(api, _image(built, seed=12))
    assert result["recognized"] and result["ga2"]["category"] == ga2

    # 2. Through the command line, from an image of the second supply area, at another origin.
    (tmp_path / "supply-b.png").write_bytes(_image(SUPPLY_B, seed=13))
    env = {**os.environ, "ARTGRID_URL": stack.service.url}
    env.pop("ARTGRID_API_TOKEN", None)
    cli = subprocess.run(
        [ARTGRID, "build", "--cell", CELL, "--category", str(ga2), "--parts", str(tmp_path / "supply-b.png"),
         "--origin", f"{CLI_ORIGIN[0]},{CLI_ORIGIN[1]}", "--wait", "--wait-timeout", "120"],
        capture_output=True, text=True, env=env, timeout=180,
    )  # fmt: skip
    assert cli.returncode == 0, cli.stdout + cli.stderr
    assert "done (3/3 steps)" in cli.stdout
    built = stack.built_near(CLI_ORIGIN)
    assert sorted(t for t, *_ in built) == [100, 100, 101]
    result = _recognize_image(api, _image(built, seed=14))
    assert result["recognized"] and result["ga2"]["category"] == ga2

    # The watcher saw the whole conversation of the cell.
    _wait(lambda: sum(s["key"].endswith("/arm/events") for s in stack.watched()) >= 2, 30, "arm events in watch")
    keys = {s["key"] for s in stack.watched()}
    for verb in ("observe", "result", "build", "arm/events"):
        assert f"artgrid/{CELL}/{verb}" in keys, (verb, keys)
    done = [s for s in stack.watched() if s["key"].endswith("/arm/events") and s["payload"]["kind"] == "done"]
    assert len(done) == 2
