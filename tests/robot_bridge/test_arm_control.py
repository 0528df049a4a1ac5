"""One connection at a time controls the arm; others may read; take-over is explicit; motion stays physical."""

from __future__ import annotations

import asyncio

from robot_bridge.sim_arm import SimArm, SimArmServer


class _Line:
    """A raw protocol connection to the arm, as any program on the network could open."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer, self.seq = reader, writer, 0

    @classmethod
    async def open(cls, port: int, take: bool = False) -> _Line:
        line = cls(*await asyncio.open_connection("127.0.0.1", port))
        final = await line.ask("HELLO proto=1" + (" take=1" if take else ""))
        assert final.startswith(b"DONE"), final
        return line

    async def ask(self, command: str) -> bytes:
        """Send one request; return its final answer (DONE ... or ERR ...) without the sequence number."""
        self.seq += 1
        self.writer.write(f"{self.seq} {command}\n".encode())
        await self.writer.drain()
        prefix = f"{self.seq} ".encode()
        while True:
            line = await asyncio.wait_for(self.reader.readline(), 10)
            assert line, "the arm closed the connection"
            if line.startswith(prefix) and not line.startswith(prefix + b"ACK"):
                return line[len(prefix):].strip()

    def close(self) -> None:
        self.writer.close()


def test_control_is_held_by_one_connection_and_taken_over_explicitly() -> None:
    async def main() -> None:
        async with SimArmServer(SimArm(time_scale=20), port=0, hb_interval=0.2) as srv:
            bridge = await _Line.open(srv.port)
            other = await _Line.open(srv.port)
            assert (await bridge.ask("GRIP state=open")).startswith(b"DONE")
            # Another connection may read, but not act, abort or reset.
            assert (await other.ask("STATUS")).startswith(b"DONE")
            for verb in ("GRIP state=close", "ABORT", "RESET", "HOME", "MOVEJ x=400 y=0 z=200 rz=0"):
                answer = await other.ask(verb)
                assert answer.startswith(b"ERR E_BUSY") and b"take=1" in answer, (verb, answer)
            # The controller's work goes on undisturbed.
            for _ in range(3):
                assert (await bridge.ask("GRIP state=close")).startswith(b"DONE")
            # Take-over: the newcomer commands, the previous controller is refused.
            taker = await _Line.open(srv.port, take=True)
            assert (await taker.ask("GRIP state=open")).startswith(b"DONE")
            assert (await bridge.ask("GRIP state=close")).startswith(b"ERR E_BUSY")
            # Control passes when the controller leaves.
            taker.close()
            await asyncio.sleep(0.1)
            assert (await other.ask("GRIP state=close")).startswith(b"DONE")
            bridge.close()
            other.close()

    asyncio.run(main())


def test_motion_parameters_outside_physical_ranges_are_refused() -> None:
    async def main() -> None:
        async with SimArmServer(SimArm(time_scale=20), port=0, hb_interval=0.2) as srv:
            arm = await _Line.open(srv.port)
            for params in ("v=1e-300", "v=0.001", "a=1e-300", "v=0", "v=1e9"):
                answer = await arm.ask(f"MOVEJ x=400 y=0 z=200 rz=0 {params}")
                assert answer.startswith(b"ERR E_LIMIT"), (params, answer)
                status = await arm.ask("STATUS")
                assert b"moving=0" in status or b"moving" not in status, status
            assert (await arm.ask("MOVEJ x=400 y=0 z=200 rz=0 v=500")).startswith(b"DONE")
            arm.close()

    asyncio.run(main())
