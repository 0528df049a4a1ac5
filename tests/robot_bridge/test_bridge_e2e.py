"""End to end over real sockets: a real ``artgrid serve`` subprocess, the simulated arm and the bridge.

Teach by demonstration -> recognize a shifted copy -> build it from scattered parts -> the simulated world's
final layout, sent to the service, falls in the same Ga2 category, every part within 2 mm and 3 degrees.
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from robot_bridge.calibration import Calibration
from robot_bridge.demo import run_demo, service_process
from robot_bridge.parts import symmetric_rotation_error
from schemas.observe import ObserveReply

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("service.api") is None, reason="the service (service.api) is not installed"
)


def test_teach_recognize_build_and_recognize_the_result(tmp_path: Path) -> None:
    cal = Calibration.default()
    lines: list[str] = []
    with service_process(tmp_path, timeout=90.0) as url:
        res = run_demo(url, cell="e2e", structure="corner", seed=3, time_scale=40.0, out=lines.append)
        assert res.shown is not None and res.shown.recognized, lines
        assert res.report is not None and res.report.status == "done", lines
        # the test's own check of the world: where did each step's part land, against the stored target
        assert res.order is not None
        for step in res.shown.assembly_sequence:
            part = res.world[res.report.assignment[step.step]]
            assert part.type == step.type
            tx, ty = cal.to_robot(step.x, step.y)  # origin (100, 100): the registered frame as is
            assert math.hypot(part.x - tx, part.y - ty) <= 2.0
            rot = cal.rz_to_workspace(part.x, part.y, part.rz)
            assert symmetric_rotation_error(rot, step.rotation, step.type) <= 3.0
        layout = [
            {"type": p.type, "x": u, "y": v, "rotation": cal.rz_to_workspace(p.x, p.y, p.rz)}
            for p in res.world
            for u, v in [cal.to_workspace(p.x, p.y)]
        ]
        r = httpx.post(url + "/observe", json={"cell": "e2e", "mode": "recognize", "objects": layout}, timeout=30)
        assert r.status_code == 200
        final = ObserveReply.model_validate_json(r.content)
        assert final.recognized and final.ga2.category == res.shown.ga2.category
        assert res.same_category


def test_cli_sim_arm_and_bridge_processes(tmp_path: Path) -> None:
    """``artgrid sim-arm`` and ``artgrid bridge --order`` as real processes, the world read from its file."""
    parts = tmp_path / "parts.json"
    parts.write_text(json.dumps([{"type": 102, "x": 30, "y": 170, "rz": 0}]))
    world = tmp_path / "world.json"
    order = tmp_path / "order.json"
    step = {"step": 1, "mto_index": 0, "type": 102, "x": 100, "y": 100, "rotation": 0, "x_obs": 120, "y_obs": 80}
    order.write_text(json.dumps({"order_id": "cli", "assembly_sequence": [step], "parts": [
        {"type": "cylinder", "x": 30, "y": 170}]}))  # fmt: skip
    arm = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "client.cli",
            "sim-arm",
            "--port",
            "0",
            "--time-scale",
            "40",
            "--parts",
            str(parts),
            "--parts-units",
            "workspace",
            "--world",
            str(world),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert arm.stdout is not None
        banner = arm.stdout.readline()
        assert banner.startswith("sim-arm listening on 127.0.0.1:"), banner
        port = banner.rsplit(":", 1)[1].strip()
        log = tmp_path / "bridge.jsonl"
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "client.cli",
                "bridge",
                "--order",
                str(order),
                "--arm-port",
                port,
                "--log",
                str(log),
                "--quiet",
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 0, done.stderr
        report = json.loads(done.stdout.strip().splitlines()[-1])
        assert report["status"] == "done" and report["steps_done"] == 1
        [placed] = json.loads(world.read_text())["parts"]
        assert (placed["x"], placed["y"]) == pytest.approx(Calibration.default().to_robot(120, 80))
        assert any('"kind": "send"' in line for line in log.read_text().splitlines())
        bad = subprocess.run(
            [sys.executable, "-m", "client.cli", "bridge", "--order", str(parts), "--arm-port", port],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert bad.returncode == 1 and "not a valid build order" in bad.stderr  # an unusable input
    finally:
        arm.terminate()
        code = arm.wait(10)
        if arm.stdout is not None:
            arm.stdout.close()
    assert code == 0  # a clean stop on SIGTERM


@pytest.mark.parametrize(
    "argv",
    [
        ["bridge", "--ack-timeout", "nan", "--dry-run", "--order", "-"],
        ["bridge", "--done-timeout", "inf", "--dry-run", "--order", "-"],
        ["sim-arm", "--speed", "0", "--port", "0"],
        ["sim-arm", "--time-scale", "-1", "--port", "0"],
    ],
)
def test_timeouts_and_speeds_must_be_finite_and_positive(argv: list[str]) -> None:
    r = subprocess.run([sys.executable, "-m", "client.cli", *argv], capture_output=True, text=True, timeout=60,
                       input="")
    assert r.returncode == 2 and "must be a finite number above 0" in r.stderr
