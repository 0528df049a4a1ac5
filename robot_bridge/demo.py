"""``artgrid demo``: teach, recognize and build a structure end to end on loopback.

1. Start the service as a subprocess (``artgrid serve --port P --data-dir TMP --no-zenoh``).
2. Teach three structures by demonstration (frames that add one part at a time; the order of appearance becomes
   the stored assembly sequence), each shown twice with a little jitter.
3. Show a slightly different copy of one of them, elsewhere on the table, in recognize mode.
4. Build that category's stored sequence with the simulated arm (in process, on a loopback TCP port) from
   scattered loose parts, through the bridge, printing each step. The structure is built centred on the table
   (``origin`` = the grid centre).
5. Read the simulated world back, map it to workspace units, send it as a recognize observation and report
   whether it falls in the same Ga2 category, and how far each part landed from its target.

Exit 0 only when the built layout is recognized as the same Ga2 category.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import os
import random
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from robot_bridge.bridge import Bridge, BridgeConfig, BuildReport
from robot_bridge.calibration import Calibration
from robot_bridge.parts import symmetric_rotation_error
from robot_bridge.sim_arm import SimArm, SimArmServer, SimPart
from schemas.build import BuildOrder
from schemas.cli import CommandError, Exit, doc, parser, run
from schemas.objects import AssemblyStep
from schemas.observe import ObserveReply

__all__ = ["STRUCTURES", "DemoResult", "main", "run_demo", "service_process"]

Obj = dict[str, Any]

#: Three structures, each in its assembly order (type, x, y, rotation), workspace units.
STRUCTURES: dict[str, list[Obj]] = {
    "gate": [
        {"type": 101, "x": 100.0, "y": 110.0, "rotation": 0.0},
        {"type": 100, "x": 90.0, "y": 90.0, "rotation": 0.0},
        {"type": 100, "x": 110.0, "y": 90.0, "rotation": 0.0},
    ],
    "corner": [
        {"type": 101, "x": 80.0, "y": 100.0, "rotation": 90.0},
        {"type": 102, "x": 100.0, "y": 110.0, "rotation": 0.0},
        {"type": 100, "x": 120.0, "y": 110.0, "rotation": 0.0},
        {"type": 103, "x": 100.0, "y": 88.0, "rotation": 0.0},
    ],
    "row": [
        {"type": 103, "x": 76.0, "y": 100.0, "rotation": 0.0},
        {"type": 103, "x": 100.0, "y": 100.0, "rotation": 180.0},
        {"type": 103, "x": 124.0, "y": 100.0, "rotation": 0.0},
    ],
}
#: Supply spots along the table's edges, far from the centre where the structure is built.
SUPPLY = [(20.0, 20.0), (60.0, 20.0), (140.0, 20.0), (180.0, 20.0), (20.0, 180.0), (60.0, 180.0), (140.0, 180.0),
          (180.0, 180.0), (20.0, 60.0), (180.0, 60.0), (20.0, 140.0), (180.0, 140.0)]  # fmt: skip


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def service_process(data_dir: Path, port: int | None = None, timeout: float = 30.0) -> Iterator[str]:
    """Run ``artgrid serve`` on loopback as a subprocess; yields its base URL, stops it on exit."""
    port = port or _free_port()
    cmd = [sys.executable, "-m", "client.cli", "serve", "--host", "127.0.0.1", "--port", str(port),
           "--data-dir", str(data_dir), "--no-zenoh"]  # fmt: skip
    log = open(data_dir / "service.log", "wb")  # noqa: SIM115 - closed below, after the process
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + timeout
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"service exited with {proc.returncode}; see {data_dir / 'service.log'}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(url + "/healthz", timeout=1.0).status_code == 200:
                    break
            if time.monotonic() > deadline:
                raise RuntimeError(f"service did not come up on {url} within {timeout:g} s")
            time.sleep(0.1)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


def _jitter(objs: list[Obj], rng: random.Random, shift: tuple[float, float], pos: float, rot: float) -> list[Obj]:
    return [
        {
            **o,
            "x": o["x"] + shift[0] + rng.uniform(-pos, pos),
            "y": o["y"] + shift[1] + rng.uniform(-pos, pos),
            "rotation": o["rotation"] + rng.uniform(-rot, rot),
        }
        for o in objs
    ]


def _post(client: httpx.Client, path: str, body: dict[str, Any]) -> ObserveReply:
    r = client.post(path, json=body)
    if r.status_code != 200:
        raise RuntimeError(f"POST {path} answered {r.status_code}: {r.text[:300]}")
    return ObserveReply.model_validate_json(r.content)


@dataclass
class DemoResult:
    """What the demo saw and built."""

    taught: dict[str, int] = field(default_factory=dict)  # structure -> Ga2 category
    shown: ObserveReply | None = None
    order: BuildOrder | None = None
    report: BuildReport | None = None
    world: list[SimPart] = field(default_factory=list)  # final parts, robot mm
    layout: list[Obj] = field(default_factory=list)  # final parts, workspace units
    final: ObserveReply | None = None
    errors_mm: list[float] = field(default_factory=list)
    errors_deg: list[float] = field(default_factory=list)

    @property
    def same_category(self) -> bool:
        return (
            self.shown is not None
            and self.final is not None
            and self.final.recognized
            and self.final.ga2.category == self.shown.ga2.category
        )


def run_demo(
    url: str, *, cell: str = "demo", structure: str = "gate", seed: int = 7, time_scale: float = 20.0,
    out: Callable[[str], None] = print,
) -> DemoResult:  # fmt: skip
    """Teach, recognize, build and check against the service at ``url``."""
    rng = random.Random(seed)
    cal = Calibration.default()
    res = DemoResult()
    with httpx.Client(base_url=url, timeout=30.0) as http:
        for name, objs in STRUCTURES.items():
            for repeat in range(2):
                shown = _jitter(objs, rng, (0.0, 0.0), 1.0 if repeat else 0.0, 2.0 if repeat else 0.0)
                frames = [{"objects": shown[: i + 1]} for i in range(len(shown))]
                reply = _post(http, "/demonstrations", {"cell": cell, "frames": frames})
            res.taught[name] = int(reply.ga2.category or 0)
            out(f"taught {name!r} by demonstration: Ga1 {reply.ga1.category}, Ga2 {reply.ga2.category}")
        variant = _jitter(STRUCTURES[structure], rng, (-25.0, 30.0), 1.5, 3.0)
        res.shown = _post(http, "/observe", {"cell": cell, "mode": "recognize", "objects": variant})
        out(
            f"showed a shifted, jittered {structure!r}: Ga2 {res.shown.ga2.category} "
            f"(m'={res.shown.ga2.score:.2f}, recognized={res.shown.recognized})"
        )
        if not res.shown.assembly_sequence:
            out("the recognized category has no stored assembly sequence; nothing to build")
            return res
        steps = res.shown.assembly_sequence
        spots = rng.sample(SUPPLY, len(steps))
        loose = [
            {"type": s.type, "x": u, "y": v, "rotation": round(rng.uniform(-180, 180), 1)}
            for s, (u, v) in zip(steps, spots, strict=True)
        ]
        res.order = BuildOrder.model_validate(
            {"cell": cell, "order_id": "demo-build", "category": res.shown.ga2.category,
             "assembly_sequence": [s.model_dump() for s in steps], "parts": loose, "origin": (100.0, 100.0)}
        )  # fmt: skip
        sim_parts = [
            SimPart(
                i + 1, int(p["type"]), *cal.to_robot(p["x"], p["y"]), cal.rz_to_robot(p["x"], p["y"], p["rotation"])
            )
            for i, p in enumerate(loose)
        ]
        res.report, res.world = asyncio.run(_build(res.order, sim_parts, cal, time_scale, out))
        out(f"build {res.report.status}: {res.report.message}")
        if res.report.status != "done":
            return res
        res.layout = [
            {
                "type": p.type,
                "x": round(u, 3),
                "y": round(v, 3),
                "rotation": round(cal.rz_to_workspace(p.x, p.y, p.rz), 3),
            }
            for p in res.world
            for u, v in [cal.to_workspace(p.x, p.y)]
        ]
        _measure(res, steps, cal)
        res.final = _post(http, "/observe", {"cell": cell, "mode": "recognize", "objects": res.layout})
        out(
            f"built layout: Ga2 {res.final.ga2.category} (m'={res.final.ga2.score:.2f}); "
            f"largest placement error {max(res.errors_mm):.2f} mm, {max(res.errors_deg):.2f} deg"
        )
        verdict = "the same" if res.same_category else "NOT the same"
        out(f"the built structure is {verdict} Ga2 category as the one shown ({res.shown.ga2.category})")
    return res


def _measure(res: DemoResult, steps: list[AssemblyStep], cal: Calibration) -> None:
    assert res.order is not None and res.report is not None
    by_step = res.report.assignment
    dx, dy = 0.0, 0.0  # origin is the grid centre: targets are the registered poses
    for s in steps:
        part = res.world[by_step[s.step]]
        tx, ty = cal.to_robot(s.x + dx, s.y + dy)
        res.errors_mm.append(math.hypot(part.x - tx, part.y - ty))
        target_rz = cal.rz_to_robot(s.x, s.y, s.rotation)
        res.errors_deg.append(symmetric_rotation_error(part.rz, target_rz, s.type))


async def _build(
    order: BuildOrder, parts: list[SimPart], cal: Calibration, time_scale: float, out: Callable[[str], None]
) -> tuple[BuildReport, list[SimPart]]:
    arm = SimArm(parts, time_scale=time_scale, place_noise=(0.5, 1.0), seed=1)
    async with SimArmServer(arm, "127.0.0.1", 0, hb_interval=0.5) as srv:
        out(f"simulated arm on 127.0.0.1:{srv.port}; building {len(order.assembly_sequence)} steps")
        bridge = Bridge(BridgeConfig(arm_port=srv.port), cal, out=out)
        report = await bridge.execute(order)
        bridge.close()
    return report, sorted(arm.part_poses(), key=lambda p: p.id)


def main(argv: list[str]) -> int:
    """Run the demo; exit 0 only when the built layout falls in the Ga2 category shown."""
    ap = parser(
        "artgrid demo",
        "Start the service, teach three structures by demonstration, recognize a shifted copy of one, build it\n"
        "with the simulated arm from scattered parts, and check that the result is recognized as the same Ga2\n"
        "category. Everything runs on 127.0.0.1. Exit 0 only when it is.",
    )
    ap.add_argument("--structure", choices=sorted(STRUCTURES), default="gate", help=doc("structure to build"))
    ap.add_argument("--seed", type=int, default=7, help=doc("seed of the jitter and the scattering"))
    ap.add_argument("--time-scale", type=float, default=20.0, help=doc("simulated arm speed-up"))
    ap.add_argument("--service-url", help=doc("use a running service instead of starting one", default="start one"))
    ap.add_argument("--data-dir", type=Path, help=doc("service data folder", default="a temporary one"))
    return run("artgrid demo", lambda: _main(ap, ap.parse_args(argv)))


def _main(ap: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    if args.time_scale <= 0:
        ap.error("--time-scale must be positive")
    started = time.monotonic()

    def say(line: str) -> None:
        print(f"[{time.monotonic() - started:5.1f}s] {line}", flush=True)

    try:
        if args.service_url:
            res = run_demo(args.service_url, structure=args.structure, seed=args.seed, time_scale=args.time_scale,
                           out=say)  # fmt: skip
        else:
            with tempfile.TemporaryDirectory(prefix="artgrid-demo-") as tmp:
                data = args.data_dir or Path(tmp)
                data.mkdir(parents=True, exist_ok=True)
                with service_process(data) as url:
                    say(f"service up at {url} (data in {data})")
                    res = run_demo(url, structure=args.structure, seed=args.seed, time_scale=args.time_scale, out=say)
    except (RuntimeError, httpx.HTTPError, OSError) as exc:
        raise CommandError(str(exc)) from None
    return int(Exit.OK if res.same_category else Exit.FAILED)
