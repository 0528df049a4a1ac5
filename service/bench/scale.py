"""``artgrid bench scale``: observations per second for 1, 2 and 3 instances behind one Zenoh router, and the
added latency of a REST request forwarded to another instance, from one run.

Everything runs on this machine over loopback: a router (``artgrid router``) and ``artgrid serve``
processes in client mode, instance ``k`` owning the cells ``s<k>-*`` in its own fresh data folder.

- throughput: for n = 1, 2, 3 instances, ``--clients`` threads per instance each post ``--per-client`` learn
  observations over REST to a cell of their own on that instance (distinct cells, nothing forwarded); the figure
  is all observations over the wall time of the whole burst. Learning commits each event to SQLite with
  ``synchronous=FULL`` before it replies, so the disk is part of what is measured.
- forwarding: with two instances, ``--probes`` recognize requests on instance 1, alternately for its own cell and
  for a cell of instance 2 (forwarded over Zenoh through the router); median and p99 of each and their difference.

Instances share the machine's cores: on a small machine the processes compete for CPU and one disk, so the
scaling shown is what this machine gives, not what separate hosts would.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx

from schemas.cli import doc, plain_text
from schemas.cli import parser as make_parser
from service.bench.zenoh import _free_port, _scenes, _stats

__all__ = ["main"]


class _Proc:
    def __init__(self, cmd: list[str], log: Path) -> None:
        self.log = log.open("wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, env=env)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


def _instance(tmp: Path, k: int, router: str) -> tuple[_Proc, str]:
    port = _free_port()
    folder = tmp / f"i{k}-{port}"
    folder.mkdir()
    cmd = [
        sys.executable, "-m", "client.cli", "serve", "--port", str(port), "--data-dir", str(folder / "data"),
        "--zenoh-mode", "client", "--zenoh-connect", router, "--cells", f"s{k}-*", "--instance-name", f"bench-{k}",
        "--log-level", "warning",
    ]  # fmt: skip
    proc = _Proc(cmd, folder / "service.log")
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        if proc.proc.poll() is not None:
            raise RuntimeError(f"instance {k} exited with {proc.proc.returncode}; see {folder / 'service.log'}")
        try:
            if httpx.get(f"{url}/readyz", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            proc.stop()
            raise RuntimeError(f"instance {k} did not become ready within 60 s")
        time.sleep(0.1)


def _burst(urls: list[str], clients: int, per_client: int, scenes: list[list[dict[str, Any]]]) -> float:
    errors: list[str] = []
    start = threading.Barrier(len(urls) * clients + 1)

    def work(k: int, url: str, c: int) -> None:
        with httpx.Client(base_url=url, timeout=120) as http:
            start.wait()
            for i in range(per_client):
                body = {"cell": f"s{k}-c{c}", "mode": "learn", "objects": scenes[i % len(scenes)]}
                r = http.post("/observe", json=body)
                if r.status_code != 200:
                    errors.append(r.text[:200])
                    return

    threads = [
        threading.Thread(target=work, args=(k, url, c)) for k, url in enumerate(urls, 1) for c in range(clients)
    ]
    for t in threads:
        t.start()
    start.wait()
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    elapsed = time.perf_counter() - t0
    if errors:
        raise RuntimeError(f"observations failed: {errors[0]}")
    return len(threads) * per_client / elapsed


def _forwarding(url: str, probes: int, scene: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    samples: dict[str, list[float]] = {"local": [], "forwarded": []}
    cells = {"local": "s1-c0", "forwarded": "s2-c0"}
    with httpx.Client(base_url=url, timeout=60) as http:
        for i in range(probes + 20):
            for kind, cell in cells.items():
                t0 = time.perf_counter()
                r = http.post("/observe", json={"cell": cell, "mode": "recognize", "objects": scene})
                dt = time.perf_counter() - t0
                if r.status_code != 200:
                    raise RuntimeError(f"recognize on {cell} failed: {r.text[:200]}")
                if i >= 20:  # warm-up
                    samples[kind].append(dt)
    return {k: _stats(v) for k, v in samples.items()}


def main(argv: list[str]) -> int:
    p = make_parser("artgrid bench scale", plain_text((__doc__ or "").split("\n\n")[0]))
    p.add_argument("--clients", type=int, default=2, help=doc("REST client threads per instance"))
    p.add_argument("--per-client", type=int, default=60, help=doc("learn observations per client"))
    p.add_argument("--probes", type=int, default=200, help=doc("recognize requests of each kind, local and forwarded"))
    p.add_argument("--max-instances", type=int, default=3, choices=[1, 2, 3], help=doc("instances at most"))
    p.add_argument("--seed", type=int, default=7, help=doc("seed of the scenes"))
    p.add_argument("--json", type=Path, metavar="PATH", help=doc("also write the figures as JSON", default="none"))
    args = p.parse_args(argv)
    scenes = _scenes(30, args.seed)
    result: dict[str, Any] = {
        "cpus": os.cpu_count(), "clients_per_instance": args.clients, "per_client": args.per_client,
        "throughput": {}, "forwarding": None,
    }  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="artgrid-bench-scale-") as name:
        tmp = Path(name)
        router_ep = f"tcp/127.0.0.1:{_free_port()}"
        router = _Proc([sys.executable, "-m", "client.cli", "router", "--listen", router_ep], tmp / "router.log")
        try:
            time.sleep(0.5)
            for n in range(1, args.max_instances + 1):
                procs: list[_Proc] = []
                try:
                    urls = []
                    for k in range(1, n + 1):
                        proc, url = _instance(tmp, k, router_ep)
                        procs.append(proc)
                        urls.append(url)
                    rate = _burst(urls, args.clients, args.per_client, scenes)
                    result["throughput"][str(n)] = rate
                    print(f"{n} instance(s): {rate:8.1f} observations/s "
                          f"({n * args.clients} clients x {args.per_client} learns)", flush=True)
                    if n == 2:
                        fwd = _forwarding(urls[0], args.probes, scenes[0])
                        fwd["added_median_ms"] = {
                            "value": fwd["forwarded"]["median_ms"] - fwd["local"]["median_ms"]
                        }
                        result["forwarding"] = fwd
                finally:
                    for proc in procs:
                        proc.stop()
        finally:
            router.stop()
    base = result["throughput"].get("1")
    for n, rate in result["throughput"].items():
        print(f"  speed-up with {n}: {rate / base:.2f}x" if base else "")
    fwd = result["forwarding"]
    if fwd is not None:
        print(
            f"recognize on instance 1, own cell:       median {fwd['local']['median_ms']:.2f} ms, "
            f"p99 {fwd['local']['p99_ms']:.2f} ms\n"
            f"recognize on instance 1, instance 2's:   median {fwd['forwarded']['median_ms']:.2f} ms, "
            f"p99 {fwd['forwarded']['p99_ms']:.2f} ms\n"
            f"added by forwarding (median):            {fwd['added_median_ms']['value']:.2f} ms"
        )
    print(f"({result['cpus']} CPUs on this machine; instances, router and clients share them)")
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2))
    return 0
