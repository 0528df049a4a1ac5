"""Calibration and planning: assignment, frames, symmetric wrist choice, refusal before anything moves."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robot_bridge.bridge import Bridge, BridgeConfig
from robot_bridge.calibration import Calibration, CalibrationError
from robot_bridge.planner import PlanError, plan_build
from robot_bridge.sim_arm import SimArm, SimArmServer
from schemas.arm import Verb
from schemas.build import BuildOrder

CORNERS = [((0, 0), (600, 200)), ((200, 0), (600, -200)), ((200, 200), (200, -200)), ((0, 200), (200, 200))]


def _step(i: int, t: int, x: float, y: float, rot: float = 0.0) -> dict[str, Any]:
    return {"step": i, "mto_index": i - 1, "type": t, "x": x, "y": y, "rotation": rot, "x_obs": x, "y_obs": y}


def _order(**kw: Any) -> BuildOrder:
    base: dict[str, Any] = {
        "order_id": "t1",
        "assembly_sequence": [_step(1, 101, 100, 110), _step(2, 100, 90, 90), _step(3, 100, 110, 90)],
        "parts": [
            {"type": "cube", "x": 20, "y": 20, "rotation": 37},
            {"type": 101, "x": 170, "y": 30, "rotation": 100},
            {"type": 100, "x": 180, "y": 170, "rotation": -10},
        ],
    }
    base.update(kw)
    return BuildOrder.model_validate(base)


def test_calibration_from_points_yaml_matches_the_default(tmp_path: Path) -> None:
    f = tmp_path / "cal.yaml"
    lines = ["points:"] + [f"  - {{workspace: [{w[0]}, {w[1]}], robot: [{r[0]}, {r[1]}]}}" for w, r in CORNERS]
    f.write_text("\n".join([*lines, "table_z: 5"]) + "\n")
    cal = Calibration.load(f)
    assert np.allclose(cal.matrix, Calibration.default().matrix, atol=1e-9)
    assert cal.table_z == 5.0
    assert cal.to_robot(50, 150) == pytest.approx((300.0, 100.0))
    assert cal.to_workspace(300.0, 100.0) == pytest.approx((50.0, 150.0))


def test_calibration_matrix_json_and_rotation_round_trip(tmp_path: Path) -> None:
    # a perspective-free but rotated and scaled mount: 1.5 mm per unit, turned by 30 degrees
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    m = [[1.5 * c, -1.5 * s, 250.0], [1.5 * s, 1.5 * c, -150.0], [0, 0, 1]]
    f = tmp_path / "cal.json"
    f.write_text(json.dumps({"matrix": m}))
    cal = Calibration.load(f)
    for theta in (-170.0, -45.0, 0.0, 12.5, 90.0):
        rz = cal.rz_to_robot(80, 120, theta)
        assert cal.rz_to_workspace(*cal.to_robot(80, 120), rz) == pytest.approx(theta)
    # default mount: workspace rotation 0 (x axis, right) points along robot -y
    assert Calibration.default().rz_to_robot(10, 10, 0.0) == pytest.approx(-90.0)
    assert Calibration.default().rz_to_robot(10, 10, 90.0) == pytest.approx(0.0)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"matrix": [[1, 0], [0, 1]]}, "3x3"),
        ({"matrix": [[1, 0, 0], [2, 0, 0], [0, 0, 1]]}, "singular"),
        ({"points": [{"workspace": [0, 0], "robot": [1, 1]}]}, "4 or more"),
        ({"points": [{"workspace": [i, i], "robot": [i, i]} for i in range(5)]}, "degenerate|singular"),
        ({"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "points": []}, "exactly one"),
        ({"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "scale": 2}, "unknown"),
    ],
)
def test_bad_calibrations_are_named(data: dict[str, Any], message: str) -> None:
    with pytest.raises(CalibrationError, match=message):
        Calibration.from_dict(data)


def test_unreadable_calibration_file(tmp_path: Path) -> None:
    f = tmp_path / "cal.yaml"
    f.write_text("matrix: [1, 2\n")
    with pytest.raises(CalibrationError, match="not valid"):
        Calibration.load(f)


def test_assignment_is_optimal_per_type_and_commands_expand_each_step() -> None:
    # the cube at (180, 170) is nearer step 3's target than the cube at (20, 20)... only if it were; check sums
    order = _order(
        parts=[
            {"type": "cube", "x": 120, "y": 60, "rotation": 0},  # near step 3 (110, 90)
            {"type": "cube", "x": 80, "y": 60, "rotation": 0},  # near step 2 (90, 90)
            {"type": 101, "x": 100, "y": 180, "rotation": 0},
            {"type": 101, "x": 10, "y": 10, "rotation": 0},  # a spare beam, further away
        ]
    )
    plan = plan_build(order)
    assert {s.step: s.part_index for s in plan.steps} == {1: 2, 2: 1, 3: 0}
    phases = [c.phase for c in plan.commands if c.step == 2]
    assert phases == [
        "pick.approach", "pick.descend", "pick.grip", "pick.retract",
        "place.approach", "place.descend", "place.grip", "place.retract",
    ]  # fmt: skip
    assert plan.commands[0].text == "GRIP state=open" and plan.commands[-1].verb is Verb.HOME
    place = next(c for c in plan.commands if c.step == 2 and c.phase == "place.descend")
    assert (float(place.params["x"]), float(place.params["y"]), float(place.params["z"])) == (420.0, 20.0, 20.0)


def test_origin_shifts_the_registered_frame() -> None:
    order = _order(origin=(60.0, 150.0))
    plan = plan_build(order)
    assert plan.steps[0].target[:2] == (60.0, 160.0)  # (100, 110) + (60, 150) - (100, 100)


def test_wrist_turn_is_minimised_modulo_symmetry() -> None:
    steps = [_step(1, 100, 100, 100, rot=0.0), _step(2, 101, 100, 140, rot=0.0), _step(3, 102, 60, 100, rot=0.0)]
    parts = [
        {"type": "cube", "x": 30, "y": 30, "rotation": 85.0},  # 85 = -5 modulo 90
        {"type": "beam", "x": 160, "y": 30, "rotation": 170.0},  # robot 80 = -100 modulo 180
        {"type": "cylinder", "x": 30, "y": 170, "rotation": 123.0},
    ]
    plan = plan_build(BuildOrder.model_validate({"assembly_sequence": steps, "parts": parts}))
    cube, beam, disc = plan.steps
    # robot rz = workspace rotation - 90 on the default mount; the wrist starts at 0
    assert cube.pick[3] == pytest.approx(-5.0) and cube.place[3] == pytest.approx(0.0)
    # beam: grasp at 80 (nearest the wrist at 0), place at 90 (= -90 modulo 180): a 10 degree turn, not 170
    assert beam.pick[3] == pytest.approx(80.0) and beam.place[3] == pytest.approx(90.0)
    assert disc.pick[3] == disc.place[3] == pytest.approx(90.0)  # a disc is never turned


def test_missing_parts_and_out_of_bounds_are_all_named() -> None:
    with pytest.raises(PlanError, match="need a cube"):
        plan_build(_order(parts=[{"type": "beam", "x": 20, "y": 20}]))
    with pytest.raises(PlanError, match="outside the workspace") as info:
        plan_build(_order(origin=(400.0, 100.0)))
    assert len(info.value.problems) == 3
    with pytest.raises(PlanError, match="unknown part type"):
        plan_build(_order(parts=[{"type": "sphere", "x": 20, "y": 20}]))


def test_out_of_reach_is_refused_before_anything_is_sent() -> None:
    # a calibration 250 mm further out: parts near the far edge are beyond the 750 mm reach
    far = Calibration.from_points([w for w, _ in CORNERS], [(r[0] + 250, r[1]) for _, r in CORNERS])

    async def main() -> None:
        arm = SimArm(time_scale=50)
        async with SimArmServer(arm, port=0) as srv:
            bridge = Bridge(BridgeConfig(arm_port=srv.port), far)
            report = await bridge.execute(_order())
            assert report.status == "failed" and report.error_code == "E_REACH"
            assert "refused before moving" in report.message and "outside [150, 750]" in report.message
            assert srv.connections == 0 and arm.action_count == 0

    asyncio.run(main())


def test_dry_run_prints_commands_and_sends_nothing(tmp_path: Path) -> None:
    printed: list[str] = []
    log = tmp_path / "bridge.jsonl"

    async def main() -> None:
        arm = SimArm(time_scale=50)
        async with SimArmServer(arm, port=0) as srv:
            bridge = Bridge(BridgeConfig(arm_port=srv.port), out=printed.append, log_path=log)
            report = await bridge.execute(_order(dry_run=True))
            bridge.close()
            assert report.status == "dry_run" and srv.connections == 0

    asyncio.run(main())
    assert sum(" MOVEL " in line for line in printed) == 12
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert [r["kind"] for r in records].count("dry_run") == 26
    assert records[-1]["kind"] == "report" and records[-1]["status"] == "dry_run"
