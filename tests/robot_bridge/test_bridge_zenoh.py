"""A build order put on artgrid/<cell>/build is carried out; its events appear on artgrid/<cell>/arm/events."""

from __future__ import annotations

import asyncio
import json
import socket
import threading

import zenoh

from robot_bridge.bridge import Bridge, BridgeConfig, BuildReport
from robot_bridge.calibration import Calibration
from robot_bridge.sim_arm import SimArm, SimArmServer, SimPart
from robot_bridge.zenoh_link import ZenohBridge
from schemas.build import BuildEvent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


ORDER = {
    "cell": "zc",
    "order_id": "z1",
    "assembly_sequence": [
        {"step": 1, "mto_index": 0, "type": 100, "x": 100, "y": 100, "rotation": 0, "x_obs": 100, "y_obs": 100}
    ],
    "parts": [{"type": "cube", "x": 30, "y": 40, "rotation": 20}],
}


def test_build_order_over_zenoh_runs_and_publishes_events() -> None:
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    peer = zenoh.open(config)
    events: list[BuildEvent] = []
    finished = threading.Event()

    def on_event(sample: zenoh.Sample) -> None:
        ev = BuildEvent.model_validate_json(sample.payload.to_bytes())
        events.append(ev)
        if ev.kind in ("done", "failed", "aborted"):
            finished.set()

    cal = Calibration.default()
    x, y = cal.to_robot(30, 40)
    reports: list[BuildReport] = []
    try:
        sub = peer.declare_subscriber("artgrid/zc/arm/events", on_event)

        async def main() -> SimArm:
            arm = SimArm([SimPart(1, 100, x, y, cal.rz_to_robot(30, 40, 20))], time_scale=40)
            async with SimArmServer(arm, port=0) as srv:
                link = ZenohBridge(Bridge(BridgeConfig(arm_port=srv.port)), "zc", endpoint, on_report=reports.append)
                runner = asyncio.create_task(link.run())
                await asyncio.wait_for(link.ready.wait(), 10)
                await asyncio.sleep(0.3)  # let the subscription reach the peer
                peer.put("artgrid/zc/build", b"{not json")
                peer.put("artgrid/zc/build", json.dumps(ORDER).encode())
                # A generous bound (a loaded machine is slow, a lost order never finishes); the asserts below say why.
                for _ in range(1200):
                    if finished.is_set():
                        break
                    await asyncio.sleep(0.05)
                link.stop()
                await asyncio.wait_for(runner, 10)
                return arm

        arm = asyncio.run(main())
        sub.undeclare()
    finally:
        peer.close()
    assert finished.is_set()
    invalid = [e for e in events if e.order_id == "invalid"]
    assert invalid and invalid[0].kind == "failed" and "invalid build order" in invalid[0].message
    kinds = [e.kind for e in events if e.order_id == "z1"]
    assert kinds[0] == "accepted" and "step_done" in kinds and kinds[-1] == "done"
    assert reports and reports[0].status == "done"
    [part] = arm.part_poses()
    assert (part.x, part.y) == cal.to_robot(100, 100)
