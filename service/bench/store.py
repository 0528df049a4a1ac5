"""The store part of ``artgrid bench service --store ADDRESS``: learning on that store beside SQLite, and hand-over.

1. Two real ``artgrid serve`` processes run side by side in the same run: one on a throwaway SQLite folder, one on
   ``ADDRESS``. Each learns the same observations (distinct scenes, into a fresh cell) from 1, 4 and 16 clients;
   requests per second, median and p99 latency of each, and their ratio. Each learn is acknowledged after its
   commit on both stores (SQLite ``synchronous=FULL``; PostgreSQL with the server's own ``synchronous_commit``).
2. Hand-over (PostgreSQL only): a chain of owners and standbys on the same cells; each owner learns and is then
   killed with SIGKILL (its process dies, its host closes its connections), the standby already waiting or started
   only then, or frozen with SIGSTOP (as a lost or cut-off host: its connections stay open, only the lease expiry
   frees the cells). Measured from the signal: the lease time it had left, when the standby's lease appears in the
   database, when the standby answers its first learn; and a check that every acknowledged learn is in the
   standby's memory.

Use a scratch database: the bench writes cells named ``bench-<random>`` there and deletes them at the end.
"""

from __future__ import annotations

import asyncio
import os
import signal
import statistics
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


def _lease_left(conn: Any, instance: str) -> float:
    row = conn.execute(
        "SELECT extract(epoch FROM max(expires) - now()) FROM leases WHERE instance = %s", (instance,)
    ).fetchone()
    return float(row[0]) if row and row[0] is not None else float("nan")


def _claimed(conn: Any, instance: str, limit: float) -> float:
    """When the lease row of ``instance`` appears (polled every 2 ms on the bench's own connection)."""
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        if conn.execute("SELECT 1 FROM leases WHERE instance = %s", (instance,)).fetchone():
            return time.monotonic()
        time.sleep(0.002)
    raise RuntimeError(f"{instance} never took the lease")


def _first_learn(port: int, body: dict[str, Any], limit: float) -> float:
    """When the standby first answers a learn (it listens only once its cells are loaded)."""
    import httpx

    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        try:
            r = httpx.post(f"http://127.0.0.1:{port}/observe", json=body, timeout=10)
            if r.status_code == 200:
                return time.monotonic()
        except httpx.HTTPError:
            pass
        time.sleep(0.002)
    raise RuntimeError("the standby never answered a learn")


#: The hand-overs measured, in turn: the owner killed with a standby already waiting, killed with the standby
#: started only afterwards, frozen with a standby waiting (a lost or cut-off host: only the expiry frees the cells).
KINDS = ("SIGKILL, waiting", "SIGKILL, started after", "SIGSTOP, waiting")


def _handover(address: str, work: Path, lease: float, learns: int, rounds: int) -> dict[str, Any]:
    """``rounds`` hand-overs in a chain, of the :data:`KINDS` in turn.

    Each round: the owner learns ``learns`` observations, then (at a random point of its renewal period) is killed
    or stopped; the figures are the lease time left at that moment, the time from the signal until the standby's
    lease row appears in the database and until it answers its first learn, and the learns present in its memory
    against those acknowledged. The standby then owns the cell for the next round.
    """
    import random

    import httpx
    import psycopg

    from service.bench.service import _free_port

    cells = f"bench-{uuid.uuid4().hex[:8]}-*"
    cell = cells[:-1] + "x"
    common = ("--store", address, "--cells", cells, "--lease-seconds", str(lease))
    rng = random.Random(20)
    procs: list[subprocess.Popen[bytes]] = []

    def start(k: int, *extra: str) -> tuple[subprocess.Popen[bytes], int, str, Path]:
        port, name, log = _free_port(), f"bench-{k}", work / f"instance-{k}.log"
        proc = _serve(port, log, "--data-dir", str(work / name), *common, "--instance-name", name, *extra)
        procs.append(proc)
        return proc, port, name, log

    def waiting(proc: subprocess.Popen[bytes], log: Path) -> None:
        deadline = time.monotonic() + 120
        while "taking the cells over when that lease ends" not in log.read_text(errors="replace"):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the standby did not wait: {log.read_text(errors='replace')[-2000:]}")
            time.sleep(0.05)

    out: list[dict[str, Any]] = []
    acked = 0
    seed = 0
    try:
        with psycopg.connect(address, autocommit=True) as db:
            owner, port, name, log = start(0)
            _ready(owner, port, log)
            for k in range(1, rounds + 1):
                kind = KINDS[(k - 1) % len(KINDS)]
                late = "after" in kind
                if not late:
                    standby, s_port, s_name, s_log = start(k, "--standby")
                    waiting(standby, s_log)
                with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60) as c:
                    for body in _learn_bodies(cell, learns, seed):
                        r = c.post("/observe", json=body)
                        if r.status_code != 200:
                            raise RuntimeError(f"learn refused: {r.status_code} {r.text[:200]}")
                        acked += 1
                seed += learns
                time.sleep(rng.uniform(0.0, lease / 3))  # any point of the renewal period
                left = _lease_left(db, name)
                owner.send_signal(signal.SIGSTOP if kind.startswith("SIGSTOP") else signal.SIGKILL)
                hit = time.monotonic()
                if late:
                    standby, s_port, s_name, s_log = start(k, "--standby")
                claimed = _claimed(db, s_name, limit=60 + 4 * lease)
                served = _first_learn(s_port, _learn_bodies(cell, 1, seed)[0], limit=120)
                seed += 1
                acked += 1
                with httpx.Client(base_url=f"http://127.0.0.1:{s_port}", timeout=60) as c:
                    present = int(c.get(f"/cells/{cell}").json()["observations"])
                out.append({"kind": kind, "lease_left_s": left, "claim_s": claimed - hit, "served_s": served - hit,
                            "acknowledged": acked, "present": present})  # fmt: skip
                owner.kill()
                owner.wait(timeout=30)
                owner, port, name, log = standby, s_port, s_name, s_log
            with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60) as c:
                c.delete(f"/cells/{cell}")
    finally:
        for proc in procs[:-1]:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=30)
        if procs:
            _stop(procs[-1])
    return {"lease_s": lease, "rounds": out}


def store_figures(
    address: str, requests: int, levels: list[int], lease: float, handovers: int = 6, learn: bool = True
) -> dict[str, Any]:
    """Learn figures of ``address`` beside SQLite, and (for PostgreSQL) the hand-over time; printed as a table."""
    from service.store import is_postgres

    with tempfile.TemporaryDirectory(prefix="artgrid-bench-store-") as tmp:
        work = Path(tmp)
        figures: dict[str, Any] = {}
        if learn:
            figures["learn"] = _side_by_side(address, work, requests, levels)
        if is_postgres(address) and handovers > 0:
            figures["handover"] = _handover(address, work, lease, learns=20, rounds=handovers)
    if learn:
        got = figures["learn"]
        print()
        print(f"learn, SQLite beside {'PostgreSQL' if is_postgres(address) else address} (same observations, "
              "same run)")  # fmt: skip
        print(f"{'clients':<10}{'SQLite req/s':>14}{'median ms':>11}{'p99 ms':>9}{'store req/s':>14}"
              f"{'median ms':>11}{'p99 ms':>9}{'store/SQLite':>14}")  # fmt: skip
        for clients in levels:
            a, b = got[f"sqlite_learn_c{clients}"], got[f"store_learn_c{clients}"]
            print(f"{clients:<10}{a['rps']:>14.1f}{a['median_ms']:>11.2f}{a['p99_ms']:>9.2f}{b['rps']:>14.1f}"
                  f"{b['median_ms']:>11.2f}{b['p99_ms']:>9.2f}{b['rps'] / a['rps']:>13.2f}x")  # fmt: skip
    if "handover" in figures:
        h = figures["handover"]
        print()
        print(f"hand-over, lease {h['lease_s']:g} s (times from the signal to the owner; the standby waiting for the "
              "lease, or started after the signal)")  # fmt: skip
        print(f"{'owner, standby':<24}{'lease left s':>13}{'lease taken s':>15}{'first learn s':>15}"
              f"{'learns present':>18}")  # fmt: skip
        for r in h["rounds"]:
            print(f"{r['kind']:<24}{r['lease_left_s']:>13.2f}{r['claim_s']:>15.2f}{r['served_s']:>15.2f}"
                  f"{r['present']:>11} of {r['acknowledged']}")  # fmt: skip
        for kind in KINDS:
            rows = [r for r in h["rounds"] if r["kind"] == kind]
            if not rows:
                continue
            for r in rows:
                r["after_expiry_s"] = r["served_s"] - r["lease_left_s"]
            key = "after_expiry_s" if kind.startswith("SIGSTOP") else "served_s"
            got = sorted(r[key] for r in rows)
            whole = all(r["present"] >= r["acknowledged"] for r in rows)
            print(f"{kind}: first learn served {got[0]:.2f}-{got[-1]:.2f} s (median {statistics.median(got):.2f}) "
                  f"{'after the lease expired' if kind.startswith('SIGSTOP') else 'after the kill'}; "
                  f"every acknowledged learn present: {whole}")  # fmt: skip
    return figures
