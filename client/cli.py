"""The ``artgrid`` command: a thin front that hands each subcommand to the package that implements it.

Subcommands are imported only when run, so ``artgrid observe`` does not load the server, and the client does
not import the service (the dependency direction stays one way). Each target is ``main(argv) -> int``.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Sequence

#: subcommand -> ("module:function", one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "serve": ("service.cli:serve", "run the ARTgrid service (REST + Zenoh)"),
    "router": ("service.cli:router", "run a Zenoh router for instances sharded behind it"),
    "replay": ("service.cli:replay", "rebuild a cell's memory from its log, optionally with other parameters"),
    "store": ("service.cli:store", "memory stores: check a folder, migrate, copy SQLite <-> PostgreSQL, leases"),
    "observe": ("client.commands:observe", "send images or JSON object lists to the service"),
    "learn": ("client.commands:learn", "send observations in learn mode"),
    "recognize": ("client.commands:recognize", "send observations in recognize mode (memory unchanged)"),
    "demonstrate": ("client.commands:demonstrate", "send an ordered series of frames as a demonstration"),
    "categories": ("client.commands:categories", "show a cell's categories (table or Ga1 -> Ga2 tree)"),
    "cells": ("client.commands:cells", "list the cells of the service"),
    "create-cell": ("client.commands:create_cell", "create a cell with a configuration"),
    "delete-cell": ("client.commands:delete_cell", "delete a cell"),
    "export": ("client.commands:export", "export a cell's memory to a file"),
    "import": ("client.commands:import_", "import a cell's memory from a file"),
    "calibrate": ("client.commands:calibrate", "calibrate a cell's camera from four ArUco markers"),
    "background": ("client.commands:background", "store a cell's empty-table image"),
    "experiment": ("service.simulation.cli:main", "reproduce the paper's Section 5 experiments"),
    "bench": ("service.bench.cli:main", "benchmarks: core | perception | service | zenoh | scale"),
    "bridge": ("robot_bridge.cli:bridge", "run the robot bridge (build orders -> arm commands)"),
    "sim-arm": ("robot_bridge.cli:sim_arm", "run the simulated arm controller on a TCP socket"),
    "demo": ("robot_bridge.demo:main", "teach, recognize and build a structure end to end on loopback"),
    "build": ("client.build:main", "plan a build order for a learned structure and send it to the robot bridge"),
    "watch": ("client.watch:main", "print every Zenoh sample of the conversation (or of one key expression)"),
}


def _usage() -> str:
    width = max(len(name) for name in COMMANDS)
    lines = ["usage: artgrid <command> [options]", "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["", "Run 'artgrid <command> --help' for a command's options."]
    return "\n".join(lines)


def _resolve(target: str) -> Callable[[list[str]], int]:
    module_name, _, attr = target.partition(":")
    func: Callable[[list[str]], int] = getattr(importlib.import_module(module_name), attr)
    return func


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0 if args else 2
    if args[0] == "--version":
        from importlib.metadata import version

        print(f"artgrid {version('artgrid')}")
        return 0
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"artgrid: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    return int(_resolve(COMMANDS[name][0])(rest) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
