"""The store part of ``artgrid bench service --store ADDRESS``: learning on that store beside SQLite, and hand-over.

1. Two real ``artgrid serve`` processes run side by side in the same run: one on a throwaway SQLite folder, one on
   ``ADDRESS``. Each learns the same observations (distinct scenes, into a fresh cell) from 1, 4 and 16 clients;
   requests per second, median and p99 latency of each, and their ratio. Each learn is acknowledged after its
   commit on both stores (SQLite ``synchronous=FULL``; PostgreSQL with the server's own ``synchronous_commit``).
2. Hand-over (PostgreSQL only): an owner and a standby on the same cells, the owner learns, is killed with
   SIGKILL, and the time from the kill to the standby answering ``/readyz`` is measured, with a check that every
   acknowledged learn is in the standby's memory.

Use a scratch database: the bench writes cells named ``bench-<random>`` there and deletes them at the end.
"""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

__all__ = ["store_figures"]


def _serve(port: int, log: Path, *args: str) -> subprocess.Popen[bytes]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ARTGRID_")}
    env["ARTGRID_ZENOH_ENABLED"] = "false"
    cmd = [sys.executable, "-m", "client.cli", "serve", "--port", str(port), "--log-level", "warning", *args]
    with open(log, "ab") as fh:
        return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=fh)


def _ready(proc: subprocess.Popen[bytes], port: int, log: Path, limit: float = 120.0) -> float:
    import httpx

    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited: {log.read_text(errors='replace')[-2000:]}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=1).status_code == 200:
                return time.monotonic()
        except httpx.HTTPError:
            pass
        time.sleep(0.01)
    raise RuntimeError(f"server did not become ready: {log.read_text(errors='replace')[-2000:]}")


def _stop(proc: subprocess.Popen[bytes] | None) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=30)


def _learn_bodies(cell: str, n: int, offset: int) -> list[dict[str, Any]]:
    from service.bench.service import _scene

    return [{"cell": cell, "mode": "learn", "objects": _scene(20_000 + offset + k)} for k in range(n)]


def _side_by_side(address: str, work: Path, requests: int, levels: list[int]) -> dict[str, Any]:
    from service.bench.service import _free_port, _http_run

    out: dict[str, Any] = {}
    cell = f"bench-{uuid.uuid4().hex[:8]}"
    servers: dict[str, tuple[subprocess.Popen[bytes], int]] = {}
    try:
        for name, args in (
            ("sqlite", ("--data-dir", str(work / "sqlite"))),
            ("store", ("--data-dir", str(work / "store"), "--store", address, "--cells", "bench-*")),
        ):
            port = _free_port()
            log = work / f"{name}.log"
            proc = _serve(port, log, *args)
            servers[name] = (proc, port)
            _ready(proc, port, log)
        for i, clients in enumerate(levels):
            bodies = _learn_bodies(cell, requests, i * requests)
            for name, (_, port) in servers.items():  # the same observations, one store after the other
                out[f"{name}_learn_c{clients}"] = asyncio.run(_http_run(f"http://127.0.0.1:{port}", bodies, clients))
        import httpx

        for _, port in servers.values():
            httpx.delete(f"http://127.0.0.1:{port}/cells/{cell}", timeout=60)
    finally:
        for proc, _ in servers.values():
            _stop(proc)
    return out


def _handover(address: str, work: Path, lease: float, learns: int) -> dict[str, Any]:
    import httpx

    from service.bench.service import _free_port

    cells = f"bench-{uuid.uuid4().hex[:8]}-*"
    cell = cells[:-1] + "x"
    common = ("--store", address, "--cells", cells, "--lease-seconds", str(lease))
    owner_port, standby_port = _free_port(), _free_port()
    owner = _serve(owner_port, work / "owner.log", "--data-dir", str(work / "owner"), *common, "--instance-name",
                   "bench-owner")  # fmt: skip
    standby: subprocess.Popen[bytes] | None = None
    try:
        _ready(owner, owner_port, work / "owner.log")
        standby = _serve(standby_port, work / "standby.log", "--data-dir", str(work / "standby"), *common,
                         "--standby", "--instance-name", "bench-standby")  # fmt: skip
        acked = 0
        with httpx.Client(base_url=f"http://127.0.0.1:{owner_port}", timeout=60) as c:
            for body in _learn_bodies(cell, learns, 0):
                r = c.post("/observe", json=body)
                if r.status_code != 200:
                    raise RuntimeError(f"learn refused: {r.status_code} {r.text[:200]}")
                acked += 1
        time.sleep(lease / 2)  # the standby is waiting on the lease by now
        owner.kill()
        killed = time.monotonic()
        owner.wait(timeout=30)
        served = _ready(standby, standby_port, work / "standby.log", limit=60 + 4 * lease)
        with httpx.Client(base_url=f"http://127.0.0.1:{standby_port}", timeout=60) as c:
            present = int(c.get(f"/cells/{cell}").json()["observations"])
            c.delete(f"/cells/{cell}")
        return {"lease_s": lease, "handover_s": served - killed, "acknowledged": acked, "present": present}
    finally:
        if owner.poll() is None:
            owner.kill()
            owner.wait(timeout=30)
        _stop(standby)


def store_figures(address: str, requests: int, levels: list[int], lease: float) -> dict[str, Any]:
    """Learn figures of ``address`` beside SQLite, and (for PostgreSQL) the hand-over time; printed as a table."""
    from service.store import is_postgres

    with tempfile.TemporaryDirectory(prefix="artgrid-bench-store-") as tmp:
        work = Path(tmp)
        figures: dict[str, Any] = {"learn": _side_by_side(address, work, requests, levels)}
        if is_postgres(address):
            figures["handover"] = _handover(address, work, lease, learns=20)
    learn = figures["learn"]
    print()
    print(f"learn, SQLite beside {'PostgreSQL' if is_postgres(address) else address} (same observations, same run)")
    print(f"{'clients':<10}{'SQLite req/s':>14}{'median ms':>11}{'p99 ms':>9}{'store req/s':>14}{'median ms':>11}"
          f"{'p99 ms':>9}{'store/SQLite':>14}")  # fmt: skip
    for clients in levels:
        a, b = learn[f"sqlite_learn_c{clients}"], learn[f"store_learn_c{clients}"]
        print(f"{clients:<10}{a['rps']:>14.1f}{a['median_ms']:>11.2f}{a['p99_ms']:>9.2f}{b['rps']:>14.1f}"
              f"{b['median_ms']:>11.2f}{b['p99_ms']:>9.2f}{b['rps'] / a['rps']:>13.2f}x")  # fmt: skip
    if "handover" in figures:
        h = figures["handover"]
        print(f"hand-over after SIGKILL: {h['handover_s']:.2f} s with a {h['lease_s']:g} s lease; "
              f"{h['present']} of {h['acknowledged']} acknowledged learns present")  # fmt: skip
    return figures
