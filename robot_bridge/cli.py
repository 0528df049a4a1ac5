"""``artgrid bridge`` and ``artgrid sim-arm``.

Exit codes (:class:`schemas.cli.Exit`): 0 success (build done, dry run printed, server stopped by a signal); 1 a
build that failed or was aborted, or an order or parts file that cannot be used; 2 bad arguments; 3 the arm could
not be reached; 4 ``sim-arm`` cannot listen on its port.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import math
import os
import re
import signal
import sys
from collections.abc import Coroutine
from pathlib import Path
from typing import Any, TypeVar

import zenoh
from pydantic import ValidationError

from robot_bridge.bridge import DEFAULT_ARM_PORT, Bridge, BridgeConfig, BuildReport
from robot_bridge.calibration import Calibration, CalibrationError
from robot_bridge.sim_arm import Faults, SimArm, SimArmServer, SimPart, load_parts
from robot_bridge.zenoh_link import DEFAULT_CONNECT, ZenohBridge
from schemas.arm import ErrorCode
from schemas.build import BuildOrder
from schemas.cli import DEFAULT_CELL, CommandError, Exit, doc, parser, run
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


def _usage(message: str) -> CommandError:
    return CommandError(message, Exit.USAGE)


def _calibration(path: str | None) -> Calibration:
    return Calibration.load(path) if path else Calibration.default()


def _on_signals(loop: asyncio.AbstractEventLoop, callback: object) -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, callback)  # type: ignore[arg-type]


def bridge(argv: list[str]) -> int:
    """Run the robot bridge: one build order from a file, or build orders from Zenoh until stopped."""
    ap = parser(
        "artgrid bridge",
        "Turn build orders into pick-and-place commands for an arm controller over TCP. With --order, run that\n"
        f"one order and exit; otherwise serve orders put on {cell_key('<cell>', Topic.BUILD)} over Zenoh and\n"
        f"publish progress on {cell_key('<cell>', Topic.ARM_EVENTS)}.",
    )
    ap.add_argument(
        "--order", metavar="FILE", help=doc("a BuildOrder JSON file ('-' for stdin): run it and exit", default="serve")
    )
    ap.add_argument("--arm-host", default="127.0.0.1", help=doc("arm controller host"))
    ap.add_argument("--arm-port", type=int, default=DEFAULT_ARM_PORT, help=doc("arm controller port"))
    ap.add_argument(
        "--calibration", metavar="FILE", help=doc("workspace->robot calibration (JSON/YAML)", default="the sim's")
    )
    ap.add_argument(
        "--log", metavar="FILE", help=doc("append a JSON-lines log of every command, reply and event", default="none")
    )
    ap.add_argument("--dry-run", action="store_true", help=doc("print the commands instead of sending them"))
    ap.add_argument("--cell", metavar="NAME", default=DEFAULT_CELL, help=doc("cell to serve on Zenoh ('*' for all)"))
    ap.add_argument("--connect", default=DEFAULT_CONNECT, metavar="LOCATOR", help=doc("Zenoh router, client mode"))
    ap.add_argument("--ack-timeout", type=_positive, default=2.0, metavar="S", help=doc("seconds to wait for an ACK"))
    ap.add_argument("--done-timeout", type=_positive, default=60.0, metavar="S", help=doc("seconds to wait for a DONE"))
    ap.add_argument(
        "--reconnect-attempts", type=int, default=6, metavar="N", help=doc("reconnection tries after a drop")
    )
    ap.add_argument("--quiet", action="store_true", help=doc("print only the final report"))
    ap.add_argument(
        "--sim-arm", metavar="PARTS",
        help=doc("drive a simulated arm, run in this process, holding these loose parts (JSON, workspace units: the "
                 "file given to 'artgrid build --parts') instead of the arm at --arm-host/--arm-port",
                 default="the arm at --arm-host"),
    )  # fmt: skip
    ap.add_argument("--time-scale", type=_positive, default=10.0, help=doc("speed-up of --sim-arm"))
    ap.add_argument(
        "--orders", type=int, default=0, metavar="N", help=doc("stop after this many orders from Zenoh (0: never)")
    )
    return run("artgrid bridge", lambda: _bridge(ap.parse_args(argv)))


def _bridge(args: argparse.Namespace) -> int:
    if args.orders < 0:
        raise _usage("--orders must be 0 (never stop) or more")
    if not 0 < args.arm_port < 65536:
        raise _usage(f"--arm-port {args.arm_port} is not a TCP port")
    if args.reconnect_attempts < 1:
        raise _usage("--reconnect-attempts must be at least 1")
    try:
        cal = _calibration(args.calibration)
    except CalibrationError as exc:
        raise CommandError(f"--calibration: {exc}") from None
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
            raise CommandError(f"--sim-arm: {exc}") from None
    order: BuildOrder | None = None
    if args.order:
        try:
            text = sys.stdin.read() if args.order == "-" else Path(args.order).read_text(encoding="utf-8")
            order = BuildOrder.model_validate_json(text)
        except OSError as exc:
            raise CommandError(f"cannot read {args.order}: {exc.strerror}") from None
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in first["loc"]) or "order"
            raise CommandError(f"{args.order} is not a valid build order: {where}: {first['msg']}") from None
        if args.dry_run:
            order = order.model_copy(update={"dry_run": True})
    b = Bridge(config, cal, log_path=args.log, out=out)
    try:
        if order is not None:
            report = asyncio.run(_with_sim(sim, b, b.execute(order)))
            print(json.dumps(report.to_dict()), flush=True)
            if report.status in ("done", "dry_run"):
                return int(Exit.OK)
            return int(Exit.UNREACHABLE if report.arm_unreachable else Exit.FAILED)
        return asyncio.run(_with_sim(sim, b, _serve_zenoh(b, args.cell, args.connect, args.dry_run, args.orders)))
    except zenoh.ZError as exc:
        reason = re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(exc))
        raise CommandError(
            f"no Zenoh router at {args.connect} ({reason}); start it or change --connect", Exit.UNREACHABLE
        ) from None
    except BrokenPipeError:
        # stdout closed early (e.g. piped into head): stop quietly, as other command-line tools do
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115
        return int(Exit.FAILED)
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
    ap = parser(
        "artgrid sim-arm", "A simulated 6-DOF arm over a table, speaking the arm link protocol on a TCP socket."
    )
    ap.add_argument("--host", default="127.0.0.1", help=doc("address to listen on"))
    ap.add_argument("--port", type=int, default=DEFAULT_ARM_PORT, help=doc("port (0: any free one)"))
    ap.add_argument("--time-scale", type=_positive, default=1.0, help=doc("simulated seconds per real second"))
    ap.add_argument("--speed", type=_positive, default=250.0, help=doc("default speed, mm/s"))
    ap.add_argument("--parts", metavar="FILE", help=doc("initial parts: JSON list of {type, x, y, rz}", default="none"))
    ap.add_argument(
        "--parts-units",
        choices=("mm", "workspace"),
        default="mm",
        help=doc("units of --parts: robot mm, or workspace units mapped through --calibration (rz: rotation)"),
    )
    ap.add_argument(
        "--calibration", metavar="FILE", help=doc("calibration for --parts-units workspace", default="the sim's")
    )
    ap.add_argument(
        "--world", metavar="FILE", help=doc("JSON file rewritten atomically with the world on every change",
                                            default="none")
    )
    ap.add_argument("--hb-interval", type=_positive, default=1.0, metavar="S", help=doc("seconds between heartbeats"))
    ap.add_argument(
        "--fault-delay-at", type=int, metavar="N", help=doc("hold action command N before its ACK", default="never")
    )
    ap.add_argument("--fault-delay", type=_positive, default=3.0, metavar="S", help=doc("seconds of that hold"))
    ap.add_argument(
        "--fault-drop-at", type=int, metavar="N", help=doc("drop the connection after ACKing action N", default="never")
    )
    ap.add_argument(
        "--fault-err-at", type=int, metavar="N", help=doc("refuse action command N with --fault-err-code",
                                                          default="never")
    )
    ap.add_argument(
        "--fault-err-code", default="E_LIMIT", choices=[c.value for c in ErrorCode], help=doc("the code of that ERR")
    )
    ap.add_argument(
        "--fault-estop-at", type=int, metavar="N", help=doc("hit the e-stop during action command N", default="never")
    )
    return run("artgrid sim-arm", lambda: _sim_arm(ap.parse_args(argv)))


def _sim_arm(args: argparse.Namespace) -> int:
    if not 0 <= args.port < 65536:
        raise _usage(f"--port {args.port} is not a TCP port")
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
        raise CommandError(str(exc)) from None
    try:
        return asyncio.run(_serve_arm(arm, args.host, args.port, args.hb_interval))
    except OSError as exc:
        raise CommandError(
            f"cannot listen on {args.host}:{args.port}: {exc.strerror or exc}; change --port or --host",
            Exit.CANNOT_START,
        ) from None


async def _serve_arm(arm: SimArm, host: str, port: int, hb_interval: float) -> int:
    stop = asyncio.Event()
    _on_signals(asyncio.get_running_loop(), stop.set)
    async with SimArmServer(arm, host, port, hb_interval=hb_interval) as server:
        print(f"sim-arm listening on {host}:{server.port}", flush=True)
        await stop.wait()
    return 0
