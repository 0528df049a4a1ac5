"""The simulated arm over real loopback sockets: framing, survival, limits, motion, ABORT, e-stop, world file."""

from __future__ import annotations

import asyncio
import json
import math
from pathlib import Path

import pytest

from robot_bridge.client import ArmClient, ArmCommandError
from robot_bridge.sim_arm import Faults, Pose, SimArm, SimArmServer, SimPart, load_parts
from schemas.arm import ErrorCode, Verb


async def _lines(reader: asyncio.StreamReader, n: int, skip_hb: bool = True) -> list[bytes]:
    out: list[bytes] = []
    while len(out) < n:
        line = await asyncio.wait_for(reader.readline(), 5)
        assert line, "arm closed the connection"
        if not (skip_hb and line.startswith(b"* HB")):
            out.append(line)
    return out


def test_raw_socket_garbage_partial_and_overlong_lines() -> None:
    async def main() -> None:
        async with SimArmServer(SimArm(time_scale=50), port=0, hb_interval=0.05) as srv:
            reader, writer = await asyncio.open_connection("127.0.0.1", srv.port)
            writer.write(b"1 HEL")
            await writer.drain()
            await asyncio.sleep(0.05)
            writer.write(b"LO proto=1\n")
            first = await _lines(reader, 2)
            assert first[0] == b"1 ACK\n" and first[1].startswith(b"1 DONE proto=1")
            writer.write(b"\xde\xad\xbe\xef\n" + b"Q" * 1000 + b"\n2 JUMP high=1\n3 MOVEL x=1\n4 PING\n")
            got = await _lines(reader, 6)
            assert got[0].startswith(b"0 ERR E_PARSE")
            assert got[1].startswith(b"0 ERR E_PARSE line of 1000 bytes")
            assert got[2].startswith(b"2 ERR E_UNKNOWN")
            assert got[3].startswith(b"3 ERR E_PARSE MOVEL needs")
            assert got[4:] == [b"4 ACK\n", got[5]] and got[5].startswith(b"4 DONE t=")
            # heartbeats flow while idle
            hb = await asyncio.wait_for(reader.readline(), 2)
            assert hb.startswith(b"* HB t=")
            writer.close()
            # the server survives a client that vanished mid-line
            r2, w2 = await asyncio.open_connection("127.0.0.1", srv.port)
            w2.write(b"1 PING\n")
            assert (await _lines(r2, 2))[0] == b"1 ACK\n"
            w2.write(b"2 PI")
            w2.close()
            r3, w3 = await asyncio.open_connection("127.0.0.1", srv.port)
            w3.write(b"1 PING\n")
            assert (await _lines(r3, 1))[0] == b"1 ACK\n"
            w3.close()

    asyncio.run(main())


def test_non_ascii_digits_get_an_err_and_the_connection_lives_on() -> None:
    async def main() -> None:
        async with SimArmServer(SimArm(time_scale=50), port=0) as srv:
            reader, writer = await asyncio.open_connection("127.0.0.1", srv.port)
            writer.write("\u00b2 PING\n1 PING\n".encode())
            got = await _lines(reader, 2)
            assert got[0].startswith(b"0 ERR E_PARSE") and got[1] == b"1 ACK\n"
            writer.close()

    asyncio.run(main())


def test_unreachable_target_is_refused_before_anything_moves() -> None:
    async def main() -> None:
        arm = SimArm(time_scale=50)
        async with SimArmServer(arm, port=0) as srv, ArmClient("127.0.0.1", srv.port) as c:
            for params, code in [
                ({"x": "900", "y": "0", "z": "100", "rz": "0"}, ErrorCode.E_REACH),  # beyond r_max
                ({"x": "50", "y": "0", "z": "100", "rz": "0"}, ErrorCode.E_REACH),  # inside the column
                ({"x": "400", "y": "0", "z": "-10", "rz": "0"}, ErrorCode.E_REACH),  # below the table
                ({"x": "400", "y": "0", "z": "100", "rz": "250"}, ErrorCode.E_LIMIT),  # wrist
                ({"x": "400", "y": "0", "z": "100", "rz": "0", "v": "5000"}, ErrorCode.E_LIMIT),  # too fast
                ({"x": "-400", "y": "10", "z": "100", "rz": "0"}, ErrorCode.E_REACH),  # straight line crosses base
            ]:
                with pytest.raises(ArmCommandError) as info:
                    await c.request(Verb.MOVEL, params)
                assert info.value.code is code
            assert arm.pose() == arm.home

    asyncio.run(main())


def test_pick_and_place_moves_the_part_with_the_gripper() -> None:
    async def main() -> None:
        arm = SimArm([SimPart(1, 101, 400.0, 100.0, rz=30.0)], time_scale=50)
        async with SimArmServer(arm, port=0) as srv, ArmClient("127.0.0.1", srv.port) as c:
            await c.request(Verb.MOVEJ, {"x": "401", "y": "99", "z": "20", "rz": "-150"})  # beam: 180 symmetric
            assert (await c.request(Verb.GRIP, {"state": "close"})).params["held"] == "1"
            await c.request(Verb.MOVEL, {"x": "401", "y": "99", "z": "150", "rz": "-150"})
            held = arm.part_poses()[0]
            assert held.z == pytest.approx(130.0)
            await c.request(Verb.MOVEJ, {"x": "300", "y": "-50", "z": "20", "rz": "100"})
            assert (await c.request(Verb.GRIP, {"state": "open"})).params["released"] == "1"
        [part] = arm.part_poses()
        assert (part.x, part.y, part.z) == (300.0, -50.0, 0.0)
        # the part turned with the wrist: -150 -> 100 is -110 degrees (mod 360)
        assert math.isclose((part.rz - (30.0 - 110.0)) % 360.0, 0.0, abs_tol=1e-9)

    asyncio.run(main())


def test_closing_away_from_a_part_grasps_nothing() -> None:
    async def main() -> None:
        arm = SimArm([SimPart(1, 100, 400.0, 100.0, rz=0.0)], time_scale=50)
        async with SimArmServer(arm, port=0) as srv, ArmClient("127.0.0.1", srv.port) as c:
            await c.request(Verb.MOVEJ, {"x": "400", "y": "100", "z": "20", "rz": "45"})  # misaligned jaws
            assert (await c.request(Verb.GRIP, {"state": "close"})).params["held"] == "none"
            await c.request(Verb.GRIP, {"state": "open"})
            await c.request(Verb.MOVEJ, {"x": "406", "y": "100", "z": "20", "rz": "90"})  # 6 mm off
            assert (await c.request(Verb.GRIP, {"state": "close"})).params["held"] == "none"

    asyncio.run(main())


def test_abort_stops_a_move_midway_and_busy_is_refused() -> None:
    async def main() -> None:
        arm = SimArm(time_scale=1.0, speed=200.0)  # 300 mm at 200 mm/s: 1.5 s
        async with SimArmServer(arm, port=0) as srv, ArmClient("127.0.0.1", srv.port) as c:
            move = asyncio.create_task(c.request(Verb.MOVEL, {"x": "400", "y": "300", "z": "300", "rz": "0"}))
            await asyncio.sleep(0.3)
            with pytest.raises(ArmCommandError) as info:
                await c.request(Verb.GRIP, {"state": "close"})
            assert info.value.code is ErrorCode.E_BUSY
            assert (await c.request(Verb.STATUS)).params["moving"] == "1"
            assert await c.abort() is True
            done = await move
            assert done.params["stopped"] == "1"
            y = float(done.params["y"])
            assert 0.0 < y < 300.0
            assert arm.pose().y == pytest.approx(y, abs=1e-3)

    asyncio.run(main())


def test_estop_stops_motion_until_reset() -> None:
    async def main() -> None:
        arm = SimArm(time_scale=1.0, speed=200.0)
        events: list[str] = []
        async with SimArmServer(arm, port=0) as srv, ArmClient("127.0.0.1", srv.port, on_notice=events.append) as c:
            move = asyncio.create_task(c.request(Verb.MOVEL, {"x": "400", "y": "300", "z": "300", "rz": "0"}))
            await asyncio.sleep(0.2)
            arm.trigger_estop()
            with pytest.raises(ArmCommandError) as info:
                await move
            assert info.value.code is ErrorCode.E_ESTOP
            with pytest.raises(ArmCommandError) as again:
                await c.request(Verb.HOME)
            assert again.value.code is ErrorCode.E_ESTOP
            await c.request(Verb.RESET)
            await c.request(Verb.HOME)
            await asyncio.sleep(0.05)
        assert events[:2] == ["ESTOP", "READY"]

    asyncio.run(main())


def test_world_file_is_rewritten_on_every_change(tmp_path: Path) -> None:
    parts_file = tmp_path / "parts.json"
    parts_file.write_text(json.dumps([{"type": 100, "x": 400, "y": 100, "rz": 0}]))
    world = tmp_path / "world.json"

    async def main() -> None:
        arm = SimArm(load_parts(parts_file), time_scale=50, world_path=world)
        async with SimArmServer(arm, port=0) as srv, ArmClient("127.0.0.1", srv.port) as c:
            await c.request(Verb.MOVEJ, {"x": "400", "y": "100", "z": "20", "rz": "0"})
            await c.request(Verb.GRIP, {"state": "close"})
            assert json.loads(world.read_text())["held"] == 1
            await c.request(Verb.MOVEJ, {"x": "300", "y": "0", "z": "20", "rz": "0"})
            await c.request(Verb.GRIP, {"state": "open"})

    asyncio.run(main())
    data = json.loads(world.read_text())
    assert data["parts"][0]["x"] == 300.0 and data["parts"][0]["held"] is False
    assert data["tcp"] == {"x": 300.0, "y": 0.0, "z": 20.0, "rz": 0.0}
    assert list(tmp_path.glob(".world-*")) == []


def test_bad_parts_file_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "parts.json"
    bad.write_text('[{"type": 100, "x": "left"}]')
    with pytest.raises(ValueError, match="part 0 is malformed"):
        load_parts(bad)


def test_move_duration_follows_speed_and_time_scale() -> None:
    async def main() -> float:
        arm = SimArm(time_scale=1.0, speed=100.0, home=Pose(400.0, 0.0, 300.0, 0.0))
        await arm.move(Pose(400.0, 0.0, 200.0, 0.0), v=1000.0)  # 100 mm at 1000 mm/s
        return arm.sim_time

    assert asyncio.run(main()) == pytest.approx(0.1, rel=0.2)


def test_a_refused_handshake_closes_its_socket_and_cannot_cut_the_next_link() -> None:
    async def main() -> None:
        closed_by_client = asyncio.Event()

        async def refuse(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            line = await reader.readline()
            writer.write(line.split()[0] + b" ERR E_BUSY warming up\n")
            await writer.drain()
            if await reader.read() == b"":
                closed_by_client.set()
            writer.close()

        refuser = await asyncio.start_server(refuse, "127.0.0.1", 0)
        try:
            async with SimArmServer(SimArm(time_scale=50), port=0, hb_interval=0.05) as srv:
                c = ArmClient("127.0.0.1", refuser.sockets[0].getsockname()[1])
                with pytest.raises(ArmCommandError, match="E_BUSY"):
                    await c.connect()
                await asyncio.wait_for(closed_by_client.wait(), 5)
                c.port = srv.port
                await c.connect()
                for _ in range(3):
                    assert (await c.request(Verb.PING)).kind == "DONE"
                await c.close()
        finally:
            refuser.close()
            await refuser.wait_closed()

    asyncio.run(main())


def test_wrist_turns_through_zero_within_its_limits() -> None:
    """The wrist is a limited joint: 170° -> -170° is a 340° turn through 0, never a 20° turn across ±180°."""

    async def main() -> tuple[float, list[float]]:
        arm = SimArm(time_scale=1.0, home=Pose(400.0, 0.0, 300.0, 170.0))
        seen: list[float] = []
        move = asyncio.create_task(arm.move(Pose(400.0, 0.0, 300.0, -170.0)))
        while not move.done():
            seen.append(arm.pose().rz)
            await asyncio.sleep(0.01)
        await move
        return arm.sim_time, seen

    sim_seconds, seen = asyncio.run(main())
    arm = SimArm()
    assert sim_seconds == pytest.approx(340.0 / arm.wrist_speed, rel=0.05)
    assert all(-180.0 <= rz <= 180.0 for rz in seen)
    assert any(abs(rz) < 90.0 for rz in seen)  # it went through 0


def test_abort_cancels_a_command_still_waiting_for_its_ack() -> None:
    """A sender that gave up waiting for an ACK and said ABORT must not see that command start afterwards."""

    async def main() -> None:
        arm = SimArm(time_scale=50.0, faults=Faults(delay_at=1, delay_s=0.5))
        before = arm.pose()
        async with SimArmServer(arm, port=0) as srv, ArmClient("127.0.0.1", srv.port) as c:
            move = asyncio.create_task(c.request(Verb.MOVEL, {"x": "400", "y": "300", "z": "300", "rz": "0"}))
            await asyncio.sleep(0.1)  # the move is held before its ACK
            assert await c.abort() is False  # nothing was moving yet
            with pytest.raises(ArmCommandError) as info:
                await move
            assert info.value.code is ErrorCode.E_BUSY and "aborted" in str(info.value)
            await asyncio.sleep(0.2)
            assert arm.pose() == before

    asyncio.run(main())


def test_a_verb_without_a_handler_is_answered_unknown_not_timed_out() -> None:
    async def main() -> None:
        arm = SimArm(time_scale=50)
        async with SimArmServer(arm, port=0) as srv:
            del srv.handlers[Verb.MOVEL]  # a verb the protocol knows but this dispatch does not serve
            reader, writer = await asyncio.open_connection("127.0.0.1", srv.port)
            writer.write(b"1 HELLO proto=1\n")
            hello = await _lines(reader, 2)
            assert hello[0] == b"1 ACK\n" and hello[1].startswith(b"1 DONE proto=1")
            writer.write(b"2 MOVEL x=300 y=0 z=100 rz=0\n3 PING\n")
            got = await _lines(reader, 3)
            assert got[0].startswith(b"2 ERR E_UNKNOWN") and b"MOVEL" in got[0]
            assert got[1] == b"3 ACK\n" and got[2].startswith(b"3 DONE t=")
            assert arm.action_count == 0  # refused before it counted as an action
            writer.close()

    asyncio.run(main())


def test_a_request_cancelled_as_its_answer_arrives_is_cancelled() -> None:
    # The cancellation and the DONE land in one loop iteration (the cancel is asked for while the DONE is being
    # dispatched): the request must still raise CancelledError. Python 3.11's asyncio.wait_for returned the answer
    # there and dropped the cancellation, so a bridge cancelled at that moment went on with the build.
    async def main() -> str:
        async with SimArmServer(SimArm(time_scale=50), port=0, hb_interval=5) as srv:
            jobs: list[asyncio.Task[object]] = []

            def on_line(direction: str, line: str) -> None:
                if direction == "recv" and " DONE" in line and jobs:
                    jobs[0].cancel()

            async with ArmClient("127.0.0.1", srv.port, on_line=on_line) as c:
                jobs.append(asyncio.create_task(c.request(Verb.STATUS)))
                try:
                    await jobs[0]
                except asyncio.CancelledError:
                    return "cancelled"
                return "answered"

    assert asyncio.run(main()) == "cancelled"
