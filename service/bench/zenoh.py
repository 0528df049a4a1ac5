"""``artgrid bench zenoh``: Zenoh get->reply latency and throughput beside REST, from one run.

What is measured (all against one ``artgrid serve`` subprocess on loopback, after learning ``--learn`` scenes):

- core: ``CellHub.observe`` in recognize mode in this process (its own hub and store with the same memory), i.e. the
  work any transport has to wait for;
- bare zenoh: get->reply round trip to a queryable that answers at once from Zenoh's thread (two sessions of
  this process, the same client mode and loopback TCP), i.e. the transport alone;
- zenoh / rest recognize: one request at a time, median and p99;
- zenoh / rest throughput: ``--burst`` recognitions, pipelined puts on ``artgrid/<cell>/observe`` counted on
  ``artgrid/<cell>/result``, against ``--workers`` threads posting to ``/observe``.

The aim checked at the end: median Zenoh recognize latency <= 1.5 x (median core + median bare Zenoh round trip).
"""

from __future__ import annotations

import asyncio
import json
import os
import random
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from schemas.cli import doc, plain_text
from schemas.cli import parser as make_parser
from schemas.keys import Topic, cell_key
from schemas.parts import PART_TYPES
from schemas.session import zenoh_config

__all__ = ["main"]

CELL = "bench"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _scenes(n: int, seed: int) -> list[list[dict[str, Any]]]:
    """``n`` structures of 3-6 blocks, each a jittered copy of one of a few families."""
    rng = random.Random(seed)
    types = [p.name for p in PART_TYPES]

    def block() -> tuple[str, float, float, int]:
        return rng.choice(types), rng.uniform(60, 140), rng.uniform(60, 140), rng.choice([0, 90])

    families = [[block() for _ in range(rng.randint(3, 6))] for _ in range(max(1, n // 3))]
    out = []
    for i in range(n):
        fam = families[i % len(families)]
        out.append(
            [
                {"type": t, "x": x + rng.uniform(-2, 2), "y": y + rng.uniform(-2, 2), "rotation": float(r)}
                for t, x, y, r in fam
            ]
        )
    return out


def _stats(samples: list[float]) -> dict[str, float]:
    ordered = sorted(samples)
    p99 = ordered[min(len(ordered) - 1, round(0.99 * (len(ordered) - 1)))]
    return {"median_ms": statistics.median(ordered) * 1e3, "p99_ms": p99 * 1e3, "n": float(len(ordered))}


def _timed(fn: Callable[[], object], n: int, warmup: int = 20) -> list[float]:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


class _Server:
    def __init__(self, tmp: Path) -> None:
        import httpx

        self.port, zport = _free_port(), _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.endpoint = f"tcp/127.0.0.1:{zport}"
        cmd = [
            sys.executable, "-m", "client.cli", "serve", "--port", str(self.port), "--data-dir", str(tmp / "svc"),
            "--zenoh-listen", self.endpoint, "--log-level", "warning",
        ]  # fmt: skip
        self.log = (tmp / "service.log").open("wb")
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, env=dict(os.environ))
        deadline = time.monotonic() + 60
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the service exited with {self.proc.returncode}; see {tmp / 'service.log'}")
            try:
                if httpx.get(f"{self.url}/readyz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError("the service did not become ready within 60 s")
            time.sleep(0.1)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


def _core_latency(tmp: Path, scenes: list[list[dict[str, Any]]], probe: list[dict[str, Any]], n: int) -> list[float]:
    import schemas
    from service.core.hub import CellHub
    from service.settings import Settings

    async def run() -> list[float]:
        hub = CellHub(Settings(data_dir=tmp / "core", zenoh_enabled=False, port=0))
        await hub.start()
        try:
            for scene in scenes:
                await hub.observe(schemas.Observation.model_validate({"cell": CELL, "objects": scene}))
            obs = schemas.Observation.model_validate({"cell": CELL, "mode": "recognize", "objects": probe})
            for _ in range(20):
                await hub.observe(obs)
            out = []
            for _ in range(n):
                t0 = time.perf_counter()
                await hub.observe(obs)
                out.append(time.perf_counter() - t0)
            return out
        finally:
            await hub.close()

    return asyncio.run(run())


def _bare_zenoh(n: int) -> list[float]:
    import zenoh

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    server_cfg = zenoh_config("peer", listen=[endpoint])
    client_cfg = zenoh_config("client", [endpoint])

    def echo(query: zenoh.Query) -> None:
        payload = query.payload
        query.reply(query.key_expr, payload.to_bytes() if payload is not None else b"")
        query.drop()  # type: ignore[no-untyped-call]

    with zenoh.open(server_cfg) as server:
        server.declare_queryable("bench/echo", echo)
        with zenoh.open(client_cfg) as client:
            body = b"x" * 400  # about the size of an observation's JSON

            def once() -> None:
                replies = list(client.get("bench/echo", payload=body, timeout=10))
                if not replies or replies[0].ok is None:
                    raise RuntimeError("the echo queryable did not answer")

            return _timed(once, n)


def _zenoh_throughput(endpoint: str, probe: list[dict[str, Any]], burst: int) -> float:
    import zenoh

    from client._zenoh_client import ZenohClient

    done = threading.Event()
    count = [0]
    lock = threading.Lock()

    def on_result(sample: zenoh.Sample) -> None:
        attachment = sample.attachment.to_string() if sample.attachment is not None else ""
        if "id=b" not in attachment:
            return
        with lock:
            count[0] += 1
            if count[0] >= burst:
                done.set()

    with ZenohClient(endpoint, timeout=30) as zc:
        sub = zc.session.declare_subscriber(cell_key(CELL, Topic.RESULT), on_result)
        zc.recognize(probe, cell=CELL)
        time.sleep(0.5)  # the subscription travels to the service asynchronously
        body = json.dumps({"objects": probe, "mode": "recognize"})
        t0 = time.perf_counter()
        for i in range(burst):
            zc.session.put(
                cell_key(CELL, Topic.OBSERVE), body, attachment=f"id=b{i}",
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        if not done.wait(300):
            raise RuntimeError(f"only {count[0]} of {burst} results arrived")
        elapsed = time.perf_counter() - t0
        sub.undeclare()  # type: ignore[no-untyped-call]
    return burst / elapsed


def _rest_throughput(url: str, probe: list[dict[str, Any]], burst: int, workers: int) -> float:
    import httpx

    body = {"cell": CELL, "mode": "recognize", "objects": probe}
    per = [burst // workers + (1 if i < burst % workers else 0) for i in range(workers)]
    errors: list[str] = []

    def work(k: int) -> None:
        with httpx.Client(base_url=url, timeout=30) as http:
            for _ in range(k):
                r = http.post("/observe", json=body)
                if r.status_code != 200:
                    errors.append(r.text)

    threads = [threading.Thread(target=work, args=(k,)) for k in per]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.perf_counter() - t0
    if errors:
        raise RuntimeError(f"{len(errors)} REST errors, first: {errors[0]}")
    return burst / elapsed


def main(argv: list[str]) -> int:
    """Run the benchmark and print (and with ``--json``, write) the figures."""
    p = make_parser("artgrid bench zenoh", plain_text((__doc__ or "").splitlines()[0]))
    p.add_argument("-n", "--requests", type=int, default=300, help=doc("sequential requests per latency figure"))
    p.add_argument("--burst", type=int, default=1000, help=doc("observations per throughput figure"))
    p.add_argument("--learn", type=int, default=30, help=doc("scenes learned before measuring"))
    p.add_argument("--workers", type=int, default=4, help=doc("REST client threads for throughput"))
    p.add_argument("--seed", type=int, default=7, help=doc("seed of the scenes"))
    p.add_argument("--json", dest="json_path", type=Path, metavar="PATH",
        help=doc("also write the figures as JSON", default="none")
    )
    args = p.parse_args(argv)
    if min(args.requests, args.burst, args.learn, args.workers) < 1:
        p.error("--requests, --burst, --learn and --workers must be at least 1")

    import httpx

    from client._zenoh_client import ZenohClient

    scenes = _scenes(args.learn, args.seed)
    probe = scenes[0]
    results: dict[str, Any] = {"requests": args.requests, "burst": args.burst, "learned": args.learn}
    with tempfile.TemporaryDirectory(prefix="artgrid-bench-zenoh-") as tmpdir:
        tmp = Path(tmpdir)
        print("core (in-process hub) ...", flush=True)
        results["core"] = _stats(_core_latency(tmp, scenes, probe, args.requests))
        print("bare zenoh round trip ...", flush=True)
        results["bare_zenoh"] = _stats(_bare_zenoh(args.requests))
        server = _Server(tmp)
        try:
            with httpx.Client(base_url=server.url, timeout=30) as http:
                for scene in scenes:
                    http.post("/observe", json={"cell": CELL, "objects": scene}).raise_for_status()
                body = {"cell": CELL, "mode": "recognize", "objects": probe}
                print("rest recognize ...", flush=True)
                results["rest"] = _stats(
                    _timed(lambda: http.post("/observe", json=body).raise_for_status(), args.requests)
                )
            with ZenohClient(server.endpoint, timeout=30) as zc:
                print("zenoh recognize ...", flush=True)
                results["zenoh"] = _stats(_timed(lambda: zc.recognize(probe, cell=CELL), args.requests))
            print("throughput ...", flush=True)
            results["zenoh_obs_per_s"] = _zenoh_throughput(server.endpoint, probe, args.burst)
            results["rest_obs_per_s"] = _rest_throughput(server.url, probe, args.burst, args.workers)
        finally:
            server.stop()

    budget = 1.5 * (results["core"]["median_ms"] + results["bare_zenoh"]["median_ms"])
    results["aim_ms"] = budget
    results["aim_met"] = results["zenoh"]["median_ms"] <= budget
    print()
    print(f"{'recognize latency':<26}{'median ms':>11}{'p99 ms':>10}")
    for name, label in [("core", "core (in-process)"), ("bare_zenoh", "bare zenoh get->reply"),
                        ("zenoh", "zenoh get->reply"), ("rest", "REST POST /observe")]:  # fmt: skip
        print(f"{label:<26}{results[name]['median_ms']:>11.2f}{results[name]['p99_ms']:>10.2f}")
    print()
    print(f"sustained recognitions/s: zenoh puts {results['zenoh_obs_per_s']:.0f}, "
          f"REST ({args.workers} threads) {results['rest_obs_per_s']:.0f}")  # fmt: skip
    verdict = "met" if results["aim_met"] else "NOT met"
    print(f"aim: zenoh median <= 1.5 x (core + bare zenoh) = {budget:.2f} ms: {verdict}")
    if args.json_path is not None:
        args.json_path.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {args.json_path}")
    return 0
