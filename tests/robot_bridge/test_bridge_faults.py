"""The bridge against a faulty simulated arm: resume after a drop, stop on ERR and e-stop, timeouts, abort."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import pytest

from robot_bridge.bridge import Bridge, BridgeConfig, BuildReport
from robot_bridge.calibration import Calibration
from robot_bridge.limits import ArmLimits
from robot_bridge.parts import symmetric_rotation_error
from robot_bridge.sim_arm import Faults, SimArm, SimArmServer, SimPart
from schemas.arm import ErrorCode
from schemas.build import BuildEvent, BuildOrder

CAL = Calibration.default()
STEPS = [
    {"step": 1, "mto_index": 0, "type": 101, "x": 100, "y": 110, "rotation": 0, "x_obs": 100, "y_obs": 110},
    {"step": 2, "mto_index": 1, "type": 100, "x": 90, "y": 90, "rotation": 0, "x_obs": 90, "y_obs": 90},
    {"step": 3, "mto_index": 2, "type": 100, "x": 110, "y": 90, "rotation": 15, "x_obs": 110, "y_obs": 90},
]
LOOSE = [
    {"type": 100, "x": 20, "y": 20, "rotation": 37},
    {"type": 101, "x": 170, "y": 30, "rotation": 100},
    {"type": 100, "x": 30, "y": 170, "rotation": -10},
]
ORDER = BuildOrder.model_validate({"order_id": "f1", "cell": "c1", "assembly_sequence": STEPS, "parts": LOOSE})


def _sim_parts() -> list[SimPart]:
    out = []
    for i, p in enumerate(LOOSE):
        x, y = CAL.to_robot(p["x"], p["y"])
        out.append(SimPart(i + 1, int(p["type"]), x, y, CAL.rz_to_robot(p["x"], p["y"], p["rotation"])))
    return out


def _run(
    faults: Faults, *, config: dict[str, Any] | None = None, during: Any = None, log: Path | None = None
) -> tuple[BuildReport, SimArm, list[BuildEvent]]:
    events: list[BuildEvent] = []

    async def main() -> tuple[BuildReport, SimArm]:
        arm = SimArm(_sim_parts(), time_scale=40, faults=faults)
        async with SimArmServer(arm, port=0, hb_interval=0.2) as srv:
            bridge = Bridge(BridgeConfig(arm_port=srv.port, **(config or {})), on_event=events.append, log_path=log)
            job = asyncio.create_task(bridge.execute(ORDER))
            if during is not None:
                await during(bridge, arm, srv)
            report = await job
            bridge.close()
            return report, arm

    report, arm = asyncio.run(main())
    return report, arm, events


def _placed_like_targets(arm: SimArm, steps: list[int]) -> None:
    by_id = {p.id: p for p in arm.part_poses()}
    for s in STEPS:
        if s["step"] not in steps:
            continue
        # which part went there: the one now closest to the target
        u, v = s["x_obs"], s["y_obs"]
        best = min(
            by_id.values(),
            key=lambda p: abs(CAL.to_workspace(p.x, p.y)[0] - u) + abs(CAL.to_workspace(p.x, p.y)[1] - v),
        )
        bu, bv = CAL.to_workspace(best.x, best.y)
        assert (bu, bv) == pytest.approx((u, v), abs=0.5)
        rot = CAL.rz_to_workspace(best.x, best.y, best.rz)
        assert symmetric_rotation_error(rot, s["rotation"], best.type) < 1.0


def test_clean_build_places_every_part(tmp_path: Path) -> None:
    log = tmp_path / "log.jsonl"
    report, arm, events = _run(Faults(), log=log)
    assert report.status == "done" and report.steps_done == 3 and report.commands_confirmed == 26
    _placed_like_targets(arm, [1, 2, 3])
    kinds = [e.kind for e in events]
    assert kinds[:2] == ["accepted", "planned"] and kinds[-1] == "done"
    assert kinds.count("step_done") == 3
    records = [json.loads(line) for line in log.read_text().splitlines()]
    sent = [r["line"] for r in records if r["kind"] == "send"]
    assert sent[0] == "1 HELLO proto=1" and any(" GRIP state=close" in line for line in sent)
    assert sum(r["kind"] == "recv" and " DONE" in r["line"] for r in records) >= 27


def test_connection_drop_mid_sequence_resumes_and_keeps_the_held_part() -> None:
    # action 4 is the pick's GRIP close of step 1: the connection drops with the beam being gripped
    report, arm, events = _run(Faults(drop_at=4))
    assert report.status == "done" and report.reconnects == 1
    kinds = [e.kind for e in events]
    assert "reconnecting" in kinds and "resumed" in kinds
    _placed_like_targets(arm, [1, 2, 3])


def test_err_on_a_command_aborts_with_a_report() -> None:
    report, arm, events = _run(Faults(err_at=12, err_code=ErrorCode.E_REACH))
    assert report.status == "failed" and report.error_code == "E_REACH"
    assert report.failed_step == 2 and report.steps_done == 1
    assert report.failed_command == "GRIP state=close"  # action 1 opens, 2-9 are step 1, 12 the grasp of step 2
    assert "injected fault on action 12" in report.message
    assert events[-1].kind == "failed"
    assert arm.action_count == 12  # nothing sent after the refusal


def test_estop_stops_the_build() -> None:
    report, arm, events = _run(Faults(estop_at=10))
    assert report.status == "aborted" and report.error_code == "E_ESTOP"
    assert arm.estopped and arm.action_count == 10
    assert events[-1].kind == "aborted"


def test_missing_ack_times_out_and_aborts() -> None:
    report, _arm, _ = _run(Faults(delay_at=3, delay_s=1.5), config={"ack_timeout": 0.3})
    assert report.status == "failed" and report.error_code == "E_TIMEOUT"
    assert "no ACK" in report.message and report.failed_step == 1


def test_arm_gone_for_good_gives_up_with_a_report() -> None:
    async def kill(bridge: Bridge, arm: SimArm, srv: SimArmServer) -> None:
        while arm.action_count < 5:
            await asyncio.sleep(0.01)
        await srv.close()

    report, _, events = _run(Faults(), config={"reconnect_attempts": 3, "backoff_initial": 0.05}, during=kill)
    assert report.status == "failed" and "after 3 attempts" in report.message
    assert [e.kind for e in events].count("reconnecting") == 1


def test_abort_on_request_stops_the_move_under_way() -> None:
    async def stop(bridge: Bridge, arm: SimArm, srv: SimArmServer) -> None:
        while arm.action_count < 7:
            await asyncio.sleep(0.005)
        bridge.abort()

    report, arm, events = _run(Faults(), during=stop)
    assert report.status == "aborted" and report.steps_done < 3
    assert events[-1].kind == "aborted"
    assert not arm.moving


def test_estop_reset_between_commands_still_stops_the_build() -> None:
    # an arm that reports an e-stop, and its reset, in the same write as a DONE: no request is waiting then
    received: list[bytes] = []

    async def arm(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        while line := await reader.readline():
            received.append(line)
            seq, verb = line.split()[:2]
            extra = b" held=1" if b"state=close" in line else b""
            estop = b"* EVT ESTOP\n* EVT READY\n" if verb == b"GRIP" and len(received) == 2 else b""
            writer.write(seq + b" ACK\n" + seq + b" DONE" + extra + b"\n" + estop)
            await writer.drain()
        writer.close()

    async def main() -> BuildReport:
        server = await asyncio.start_server(arm, "127.0.0.1", 0)
        async with server:
            bridge = Bridge(BridgeConfig(arm_port=server.sockets[0].getsockname()[1]))
            report = await bridge.execute(ORDER)
            bridge.close()
        return report

    report = asyncio.run(main())
    assert report.status == "aborted" and report.error_code == "E_ESTOP"
    assert report.commands_confirmed <= 1
    assert not any(b" MOVEJ " in line or b" MOVEL " in line for line in received)


class _ShrinkingArm(SimArm):
    """A controller that comes back from a dropped connection with a shorter reach."""

    @property
    def limits(self) -> ArmLimits:
        return ArmLimits(r_max=300.0) if self.action_count >= 4 else self._limits

    @limits.setter
    def limits(self, value: ArmLimits) -> None:
        self._limits = value


def test_resume_is_checked_against_the_limits_announced_on_reconnect() -> None:
    async def main() -> tuple[BuildReport, SimArm]:
        arm = _ShrinkingArm(_sim_parts(), time_scale=40, faults=Faults(drop_at=4))
        async with SimArmServer(arm, port=0, hb_interval=0.2) as srv:
            bridge = Bridge(BridgeConfig(arm_port=srv.port))
            report = await bridge.execute(ORDER)
            bridge.close()
        return report, arm

    report, arm = asyncio.run(main())
    assert report.status == "failed" and report.error_code == "E_REACH" and report.reconnects == 1
    assert "announced limits" in report.message
    assert arm.action_count == 4  # nothing sent on the new connection


def test_cancelling_the_build_aborts_the_move_under_way(tmp_path: Path) -> None:
    log = tmp_path / "log.jsonl"

    async def main() -> None:
        arm = SimArm(_sim_parts(), time_scale=2)
        async with SimArmServer(arm, port=0, hb_interval=0.2) as srv:
            bridge = Bridge(BridgeConfig(arm_port=srv.port), log_path=log)
            try:
                job = asyncio.create_task(bridge.execute(ORDER))
                while not arm.moving or arm.action_count < 2:
                    await asyncio.sleep(0.005)
                job.cancel()
                with pytest.raises(asyncio.CancelledError):
                    await job
            finally:
                bridge.close()  # also when the test fails: its log file must not outlive it

    asyncio.run(main())
    lines = [json.loads(line)["line"] for line in log.read_text().splitlines() if '"line"' in line]
    [abort] = [line for line in lines if line.endswith(" ABORT")]
    seq = abort.split()[0]
    assert f"{seq} DONE stopped=1" in lines
