"""``artgrid bridge`` and ``artgrid sim-arm``.

Exit codes: 0 success (build done, dry run printed, server stopped by a signal); 1 a build that failed or was
aborted; 2 bad arguments or input files.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import math
import os
import signal
import sys
from collections.abc import Coroutine
from pathlib import Path
from typing import Any, TypeVar

from pydantic import ValidationError

from robot_bridge.bridge import DEFAULT_ARM_PORT, Bridge, BridgeConfig, BuildReport
from robot_bridge.calibration import Calibration, CalibrationError
from robot_bridge.sim_arm import Faults, SimArm, SimArmServer, SimPart, load_parts
from robot_bridge.zenoh_link import DEFAULT_CONNECT, ZenohBridge
from schemas.arm import ErrorCode
from schemas.build import BuildOrder
from schemas.keys import Topic, cell_key

__all__ = ["bridge", "sim_arm"]

T = TypeVar("T")


def _positive(text: str) -> float:
    """An argparse type: a finite number above 0 (a NaN or infinite timeout would never fire)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number above 0")
    return value


def _err(prog: str, message: str) -> int:
    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2


def _calibration(path: str | None) -> Calibration:
    return Calibration.load(path) if path else Calibration.default()


def _on_signals(loop: asyncio.AbstractEventLoop, callback: object) -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, callback)  # type: ignore[arg-type]


def bridge(argv: list[str]) -> int:
    """Run the robot bridge: one build order from a file, or build orders from Zenoh until stopped."""
    ap = argparse.ArgumentParser(
        prog="artgrid bridge",
        description="Turn build orders into pick-and-place commands for an arm controller over TCP. With --order, "
        f"run that one order and exit; otherwise serve orders put on {cell_key('<cell>', Topic.BUILD)} over Zenoh "
        f"and publish progress on {cell_key('<cell>', Topic.ARM_EVENTS)}.",
    )
    ap.add_argument("--order", metavar="FILE", help="a BuildOrder JSON file ('-' for stdin): run it and exit")
    ap.add_argument("--arm-host", default="127.0.0.1", help="arm controller host (default 127.0.0.1)")
    ap.add_argument("--arm-port", type=int, default=DEFAULT_ARM_PORT, help=f"arm port (default {DEFAULT_ARM_PORT})")
    ap.add_argument("--calibration", metavar="FILE", help="workspace->robot calibration (JSON/YAML); default: sim's")
    ap.add_argument("--log", metavar="FILE", help="append a JSON-lines log of every command, reply and event")
    ap.add_argument("--dry-run", action="store_true", help="print the commands instead of sending them")
    ap.add_argument("--cell", default="default", help="cell to serve on Zenoh ('*' for all; default 'default')")
    ap.add_argument("--connect", default=DEFAULT_CONNECT, help=f"Zenoh endpoint, client mode ({DEFAULT_CONNECT})")
    ap.add_argument("--ack-timeout", type=_positive, default=2.0, help="seconds to wait for an ACK (default 2)")
    ap.add_argument("--done-timeout", type=_positive, default=60.0, help="seconds to wait for a DONE (default 60)")
    ap.add_argument("--reconnect-attempts", type=int, default=6, help="reconnection tries after a drop (default 6)")
    ap.add_argument("--quiet", action="store_true", help="print only the final report")
    ap.add_argument(
        "--sim-arm", metavar="PARTS",
        help="drive a simulated arm, run in this process, holding these loose parts (JSON, workspace units: the "
        "file given to 'artgrid build --parts') instead of the arm at --arm-host/--arm-port",
    )  # fmt: skip
    ap.add_argument("--time-scale", type=_positive, default=10.0, help="speed-up of --sim-arm (default 10)")
    ap.add_argument("--orders", type=int, default=0, help="stop after this many orders from Zenoh (default 0: never)")
    args = ap.parse_args(argv)
    if args.orders < 0:
        return _err(ap.prog, "--orders must be 0 (never stop) or more")
    if not 0 < args.arm_port < 65536:
        return _err(ap.prog, f"--arm-port {args.arm_port} is not a TCP port")
    if args.ack_timeout <= 0 or args.done_timeout <= 0 or args.reconnect_attempts < 1:
        return _err(ap.prog, "timeouts must be positive and --reconnect-attempts at least 1")
    try:
        cal = _calibration(args.calibration)
    except CalibrationError as exc:
        return _err(ap.prog, str(exc))
    config = BridgeConfig(
        arm_host=args.arm_host,
        arm_port=args.arm_port,
        ack_timeout=args.ack_timeout,
        done_timeout=args.done_timeout,
        reconnect_attempts=args.reconnect_attempts,
    )
    out = None if args.quiet else (lambda line: print(line, flush=True))
    sim: SimArm | None = None
    if args.sim_arm:
        try:
            sim = SimArm(_workspace_parts(args.sim_arm, cal), time_scale=args.time_scale)
        except ValueError as exc:
            return _err(ap.prog, str(exc))
    order: BuildOrder | None = None
    if args.order:
        try:
            text = sys.stdin.read() if args.order == "-" else Path(args.order).read_text(encoding="utf-8")
            order = BuildOrder.model_validate_json(text)
        except OSError as exc:
            return _err(ap.prog, f"cannot read {args.order}: {exc.strerror}")
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in first["loc"]) or "order"
            return _err(ap.prog, f"{args.order} is not a valid build order: {where}: {first['msg']}")
        if args.dry_run:
            order = order.model_copy(update={"dry_run": True})
    b = Bridge(config, cal, log_path=args.log, out=out)
    try:
        if order is not None:
            report = asyncio.run(_with_sim(sim, b, b.execute(order)))
            print(json.dumps(report.to_dict()), flush=True)
            return 0 if report.status in ("done", "dry_run") else 1
        return asyncio.run(_with_sim(sim, b, _serve_zenoh(b, args.cell, args.connect, args.dry_run, args.orders)))
    except BrokenPipeError:
        # stdout closed early (e.g. piped into head): stop quietly, as other command-line tools do
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115
        return 1
    finally:
        b.close()


def _workspace_parts(path: str, cal: Calibration) -> list[SimPart]:
    """Loose parts from a JSON file in workspace units, placed on the simulated table in robot mm."""
    parts = []
    for p in load_parts(path):
        x, y = cal.to_robot(p.x, p.y)
        parts.append(SimPart(p.id, p.type, x, y, cal.rz_to_robot(p.x, p.y, p.rz)))
    return parts


async def _with_sim(sim: SimArm | None, b: Bridge, work: Coroutine[Any, Any, T]) -> T:
    """Run ``work`` with the bridge pointed at ``sim`` served on a loopback port of its own (when given)."""
    if sim is None:
        return await work
    async with SimArmServer(sim, "127.0.0.1", 0) as server:
        b.config = dataclasses.replace(b.config, arm_host="127.0.0.1", arm_port=server.port)
        print(f"bridge: simulated arm on 127.0.0.1:{server.port}", flush=True)
        return await work


async def _serve_zenoh(b: Bridge, cell: str, connect: str, dry_run: bool, orders: int = 0) -> int:
    done = 0

    def report(r: BuildReport) -> None:
        nonlocal done
        print(json.dumps(r.to_dict()), flush=True)
        done += 1
        if orders and done >= orders:
            link.stop()

    if dry_run:
        original = b.execute

        async def forced(order: BuildOrder) -> BuildReport:
            return await original(order.model_copy(update={"dry_run": True}))

        b.execute = forced  # type: ignore[method-assign]
    link = ZenohBridge(b, cell=cell, connect=connect, on_report=report)
    _on_signals(asyncio.get_running_loop(), link.stop)
    print(f"bridge: serving {cell_key(cell, Topic.BUILD)} via {connect}", flush=True)
    await link.run()
    return 0


def sim_arm(argv: list[str]) -> int:
    """Run the simulated arm controller until SIGINT/SIGTERM."""
    ap = argparse.ArgumentParser(
        prog="artgrid sim-arm",
        description="A simulated 6-DOF arm over a table, speaking the arm link protocol on a TCP socket.",
    )
    ap.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    ap.add_argument("--port", type=int, default=DEFAULT_ARM_PORT, help=f"port (default {DEFAULT_ARM_PORT}; 0: any)")
    ap.add_argument("--time-scale", type=_positive, default=1.0, help="simulated seconds per real second (default 1)")
    ap.add_argument("--speed", type=_positive, default=250.0, help="default speed, mm/s (default 250)")
    ap.add_argument("--parts", metavar="FILE", help="initial parts: JSON list of {type, x, y, rz}")
    ap.add_argument(
        "--parts-units",
        choices=("mm", "workspace"),
        default="mm",
        help="units of --parts: robot mm, or workspace units mapped through --calibration (rz: rotation)",
    )
    ap.add_argument("--calibration", metavar="FILE", help="calibration for --parts-units workspace (default: sim's)")
    ap.add_argument("--world", metavar="FILE", help="JSON file rewritten atomically with the world on every change")
    ap.add_argument("--hb-interval", type=_positive, default=1.0, help="seconds between heartbeats (default 1)")
    ap.add_argument("--fault-delay-at", type=int, metavar="N", help="hold action command N before its ACK")
    ap.add_argument("--fault-delay", type=_positive, default=3.0, metavar="S", help="seconds of that hold (default 3)")
    ap.add_argument("--fault-drop-at", type=int, metavar="N", help="drop the connection after ACKing action N")
    ap.add_argument("--fault-err-at", type=int, metavar="N", help="refuse action command N with --fault-err-code")
    ap.add_argument("--fault-err-code", default="E_LIMIT", choices=[c.value for c in ErrorCode])
    ap.add_argument("--fault-estop-at", type=int, metavar="N", help="hit the e-stop during action command N")
    args = ap.parse_args(argv)
    if not 0 <= args.port < 65536:
        return _err(ap.prog, f"--port {args.port} is not a TCP port")
    if args.time_scale <= 0 or args.speed <= 0 or args.hb_interval <= 0:
        return _err(ap.prog, "--time-scale, --speed and --hb-interval must be positive")
    parts: list[SimPart] = []
    try:
        if args.parts:
            if args.parts_units == "workspace":
                parts = _workspace_parts(args.parts, _calibration(args.calibration))
            else:
                parts = load_parts(args.parts)
        faults = Faults(
            delay_at=args.fault_delay_at,
            delay_s=args.fault_delay,
            drop_at=args.fault_drop_at,
            err_at=args.fault_err_at,
            err_code=ErrorCode(args.fault_err_code),
            estop_at=args.fault_estop_at,
        )
        arm = SimArm(parts, time_scale=args.time_scale, speed=args.speed, world_path=args.world, faults=faults)
    except (ValueError, OSError) as exc:
        return _err(ap.prog, str(exc))
    try:
        return asyncio.run(_serve_arm(arm, args.host, args.port, args.hb_interval))
    except OSError as exc:
        return _err(ap.prog, f"cannot listen on {args.host}:{args.port}: {exc.strerror or exc}")


async def _serve_arm(arm: SimArm, host: str, port: int, hb_interval: float) -> int:
    stop = asyncio.Event()
    _on_signals(asyncio.get_running_loop(), stop.set)
    async with SimArmServer(arm, host, port, hb_interval=hb_interval) as server:
        print(f"sim-arm listening on {host}:{server.port}", flush=True)
        await stop.wait()
    return 0
