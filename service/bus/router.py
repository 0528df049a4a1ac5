"""A Zenoh router in one Python process, for tests and benchmarks on one machine: ``python -m service.bus.router``.

Deployments use Zenoh's own router (``zenohd``, the ``eclipse/zenoh`` image in ``docker/compose.yaml``); this is the
same engine through the Python package, so a test can start a real router on a free port without installing it.
It prints ``ready`` once listening and runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import zenoh

from schemas.session import zenoh_config

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m service.bus.router", description=__doc__)
    p.add_argument("--listen", action="append", required=True, metavar="LOCATOR", help="e.g. tcp/127.0.0.1:7447")
    p.add_argument("--connect", action="append", default=[], metavar="LOCATOR", help="another router of the mesh")
    args = p.parse_args(argv)
    config = zenoh_config("router", args.connect, args.listen)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    zenoh.init_log_from_env_or("error")
    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        print(f"router: cannot listen on {args.listen}: {exc}", file=sys.stderr)
        return 2
    try:
        print("ready", flush=True)
        stop.wait()
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return 0


if __name__ == "__main__":
    sys.exit(main())
