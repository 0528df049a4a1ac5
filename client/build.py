"""``artgrid build``: plan a build order on the service, send it to the bridge, and follow it.

``artgrid build --cell C (--category N | --scene FILE) --parts FILE [--origin X,Y[,ROT]] [--dry-run] [--wait]``

The structure is a Ga2 category id, or a scene file (an image, or JSON objects) the service recognizes first; the
loose parts are an image of the supply area or a JSON object list. The plan is printed (one line per step: part
taken, where it goes); without ``--dry-run`` the order goes to the bridge. ``--wait`` follows the order
(``GET /cells/{cell}/builds/{id}``, which the service keeps from the bridge's events) with a progress bar on
stderr until the bridge reports it done (exit 0), failed or aborted (exit 1), or ``--wait-timeout`` passes with
no end (exit 3: no bridge answered). With ``--wait``, a refusal because no bridge serves the cell yet (nothing was
sent) is retried for up to 15 s, so ``artgrid bridge ... &`` just before works.
"""

from __future__ import annotations

import argparse
import base64
import sys
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from client._exceptions import ServerError
from client._inputs import image_type
from client._sync import ARTgridClient
from client.commands import _client, _dump, _FileError, _load_observation, _parser, _print_json, _run, _stdout
from schemas import BuildOrder, BuildStatus, errors
from schemas.cli import CommandError, Exit, add_cell, cell_of, doc
from schemas.keys import Topic, cell_key

__all__ = ["main", "parse_origin"]

_FINAL = ("done", "failed", "aborted")
#: Seconds ``--wait`` gives a bridge to appear when the service says none serves the cell yet.
BRIDGE_WAIT = 15.0


def parse_origin(text: str) -> dict[str, float]:
    """``X,Y`` or ``X,Y,ROT`` as an origin; ``argparse.ArgumentTypeError`` naming the problem otherwise."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (2, 3):
        raise argparse.ArgumentTypeError(f"{text!r}: expected X,Y or X,Y,ROT (workspace units and degrees)")
    return dict(zip(("x", "y", "rotation"), values, strict=False))


def _image(data: bytes | Path) -> dict[str, str]:
    raw = data.read_bytes() if isinstance(data, Path) else data
    return {"encoding": image_type(raw) or "image/png", "data": base64.b64encode(raw).decode()}


def _objects(items: list[Any]) -> list[Any]:
    return [o.model_dump(mode="json") if hasattr(o, "model_dump") else o for o in items]


def _scene_fields(path: Path, what: str, objects_key: str, image_key: str) -> dict[str, Any]:
    loaded = _load_observation(path)
    if loaded.image is not None:
        return {image_key: _image(loaded.image)}
    if loaded.objects is None:
        raise _FileError(f"{path}: no {what} in it")
    return {objects_key: _objects(loaded.objects)}


def _plan_table(order: BuildOrder) -> Table:
    table = Table(title=f"build order {order.order_id} (cell {order.cell}, Ga2 {order.category})")
    for col in ("step", "type", "from (x, y, rot)", "to (x, y, rot)"):
        table.add_column(col)
    for st, planned in zip(order.assembly_sequence, order.plan or [], strict=False):
        part = order.parts[planned.part]
        table.add_row(
            str(st.step),
            str(st.type),
            f"{part.x:.1f}, {part.y:.1f}, {part.rotation:.0f}",
            f"{planned.x:.1f}, {planned.y:.1f}, {planned.rotation:.0f}",
        )
    return table


def _follow(art: ARTgridClient, order: BuildOrder, timeout: float, bar_on: bool) -> BuildStatus:
    deadline = time.monotonic() + timeout
    bar = Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        TextColumn("{task.fields[state]}"), console=Console(stderr=True), disable=not bar_on,
    )  # fmt: skip
    with bar:
        task = bar.add_task(f"building {order.order_id}", total=len(order.assembly_sequence), state="sent")
        while True:
            status = art.build_status(order.cell, order.order_id)
            bar.update(task, completed=status.steps_done, state=status.state)
            if status.state in _FINAL:
                return status
            if time.monotonic() > deadline:
                raise CommandError(
                    f"order {order.order_id} is still {status.state!r} after {timeout:g} s: is a bridge running "
                    f"for cell {order.cell} (artgrid bridge --cell {order.cell})?",
                    Exit.UNREACHABLE,
                )
            time.sleep(0.25)


def _send(art: ARTgridClient, cell: str, request: dict[str, Any], bridge_wait: float) -> BuildOrder:
    """Send the request; with ``bridge_wait``, a ``no_bridge`` refusal (nothing was sent) is retried that long, so a
    bridge started just before is found once it has connected."""
    deadline = time.monotonic() + bridge_wait
    told = False
    while True:
        try:
            return art.build(cell, request)
        except ServerError as exc:
            if exc.error != errors.NO_BRIDGE.code or time.monotonic() > deadline:
                raise
            if not told:
                print(f"artgrid build: waiting for a bridge for cell {cell}", file=sys.stderr, flush=True)
                told = True
            time.sleep(0.5)


def main(argv: list[str]) -> int:
    """Run ``artgrid build``; see the module docstring."""
    p = _parser("build", "Plan a build order for a learned structure, send it to the robot bridge, follow it.")
    add_cell(p)
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--category", type=int, help="Ga2 category id of the structure to build (required: or --scene)")
    what.add_argument(
        "--scene", type=Path, help="image or JSON objects of the structure, recognized first (required: or --category)"
    )
    p.add_argument("--parts", type=Path, required=True, help="image of the supply area, or JSON objects (required)")
    p.add_argument(
        "--origin", type=parse_origin, metavar="X,Y[,ROT]",
        help=doc("where the structure's centre goes, turned by ROT degrees", default="where the scene stood, "
                 "or the service's build area"),
    )  # fmt: skip
    p.add_argument("--order-id", help=doc("id of the order", default="one the service makes up"))
    p.add_argument("--dry-run", action="store_true", help=doc("print the plan only; nothing is sent to the bridge"))
    p.add_argument("--wait", action="store_true", help=doc("follow the build until the bridge reports its end"))
    p.add_argument("--wait-timeout", type=float, default=600.0, help=doc("seconds --wait waits for the end"))

    def body(args: argparse.Namespace) -> int:
        cell = cell_of(p, args)
        request: dict[str, Any] = {"publish": not args.dry_run}
        if args.category is not None:
            request["category"] = args.category
        else:
            request.update(_scene_fields(args.scene, "objects", "objects", "image"))
        request.update(_scene_fields(args.parts, "parts", "parts", "parts_image"))
        if args.origin is not None:
            request["origin"] = args.origin
        if args.order_id is not None:
            request["order_id"] = args.order_id
        with _client(args) as art:
            order = _send(art, cell, request, bridge_wait=min(BRIDGE_WAIT, args.wait_timeout) if args.wait else 0.0)
            if args.json:
                _print_json(_dump(order))
            else:
                _stdout().print(_plan_table(order))
                sent = f"sent to the bridge on {cell_key(cell, Topic.BUILD)}"
                print("dry run: nothing was sent" if args.dry_run else sent)
            if args.dry_run or not args.wait:
                return int(Exit.OK)
            status = _follow(art, order, args.wait_timeout, bar_on=not args.json)
        print(f"build {order.order_id}: {status.state} ({status.steps_done}/{status.of} steps)", flush=True)
        if status.state != "done":
            raise CommandError(f"build {order.order_id} {status.state}: {status.error or 'no reason given'}")
        return int(Exit.OK)

    return _run("build", p, argv, body)
