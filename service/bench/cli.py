"""``artgrid bench <what>``: each benchmark is a module of this package with ``main(argv) -> int``."""

from __future__ import annotations

import importlib

from schemas.cli import Exit, parser, run

BENCHES = {
    "core": "network learn/recognize: two-level vs flat vs Fuzzy ART",
    "perception": "image detection and grid rendering",
    "service": "REST POST /observe throughput and latency vs in-process",
    "zenoh": "Zenoh get->reply latency and throughput vs REST",
    "scale": "observations per second for 1, 2 and 3 service instances",
}


def main(argv: list[str]) -> int:
    if argv and argv[0] in BENCHES:
        module = importlib.import_module(f"service.bench.{argv[0]}")
        return int(module.main(argv[1:]) or 0)
    width = max(map(len, BENCHES))
    p = parser(
        "artgrid bench",
        "Benchmarks: each measures and prints figures, comparing things side by side in one run.\n\n"
        + "\n".join(f"  {name:<{width}}  {text}" for name, text in BENCHES.items())
        + "\n\nRun 'artgrid bench <what> --help' for its options.",
    )
    p.add_argument("what", choices=list(BENCHES), help="the benchmark to run")

    def body() -> int:
        p.parse_args(argv)  # --help exits 0, anything else is a usage error (2)
        return int(Exit.USAGE)

    return run("artgrid bench", body)
