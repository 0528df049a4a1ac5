"""``artgrid bench <what>``: each benchmark is a module of this package with ``main(argv) -> int``."""

from __future__ import annotations

import importlib

BENCHES = {
    "core": "network learn/recognize: two-level vs flat vs Fuzzy ART",
    "perception": "image detection and grid rendering",
    "service": "REST POST /observe throughput and latency vs in-process",
    "zenoh": "Zenoh get->reply latency and throughput vs REST",
    "scale": "observations per second for 1, 2 and 3 service instances",
}


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in BENCHES:
        print("usage: artgrid bench {" + "|".join(BENCHES) + "} [options]")
        for name, text in BENCHES.items():
            print(f"  {name:<11} {text}")
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    module = importlib.import_module(f"service.bench.{argv[0]}")
    return int(module.main(argv[1:]) or 0)
