"""``artgrid bench service``: POST /observe over real HTTP next to the in-process core, in the same run.

1. A memory of ``--categories`` Ga2 categories is learned in process (random scenes), then copied, so that the
   server and the in-process hub start from the same memory.
2. A real ``artgrid serve`` subprocess (Zenoh off, loopback, throwaway data folder) answers recognize and then
   learn observations from 1, 4 and 16 concurrent clients (httpx, keep-alive): requests per second, median and
   p99 latency. Recognize is measured twice, each on a server of its own started from the same memory: in the
   server's own process (threads, the previous design) and with ``--recognize-workers`` worker processes.
   One client's recognize (and ``GET /healthz``) is also timed through a bare keep-alive socket with no client
   library (with the server's CPU time per request), so the figures split what the server adds from what the
   httpx client adds; and once more in turn with
   the in-process hub and the bare network on each observation (step 3's two, from copies of the same memory),
   so that what the server adds to the network is measured in the same moments.
3. The same observations go through ``CellHub.observe`` in process (one caller), and through the bare network
   (``render`` + ``ARTgrid.recognize`` / ``learn``), so the HTTP cost shows as a ratio.

Learn figures include the fsync of each commit (SQLite ``synchronous=FULL``), over HTTP and in process alike.
Learning is measured twice, each on a server of its own started from the same memory: with group commit (the
default) and with ``--learn-batch 1`` (one transaction per event, the previous design); each at 1, 4 and 16
clients on one cell, and with as many clients as cells on ``--learn-cells`` cells (default 16); the most clients on one
cell and the many-cell run are repeated through bare keep-alive sockets (fresh scenes), which take the client
library's CPU (6-10 ms a request, on the same cores) out of the learn throughput.

With ``--store ADDRESS`` (e.g. ``postgresql://user@host/db``) the run adds learn figures on that store beside
SQLite, and for PostgreSQL the hand-over time after SIGKILL (:mod:`service.bench.store`).
"""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from schemas.cli import doc, plain_text
from schemas.cli import parser as make_parser

__all__ = ["main"]


def _scene(seed: int) -> list[dict[str, Any]]:
    from service.perception import random_scene

    return [
        {"type": o.type, "x": round(o.x, 3), "y": round(o.y, 3), "rotation": round(o.rotation, 3)}
        for o in random_scene(seed, 3 + seed % 4)
    ]


def _jitter(scene: list[dict[str, Any]], k: int) -> list[dict[str, Any]]:
    return [{**o, "x": o["x"] + (k % 3 - 1) * 1.5, "y": o["y"] + (k % 2) * 1.5} for o in scene]


def _stats(latencies: list[float], elapsed: float) -> dict[str, float]:
    lat = sorted(latencies)
    p99 = lat[min(len(lat) - 1, max(0, round(0.99 * len(lat)) - 1))]
    return {
        "requests": len(lat),
        "rps": len(lat) / elapsed if elapsed > 0 else 0.0,
        "median_ms": statistics.median(lat) * 1e3,
        "p99_ms": p99 * 1e3,
    }


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def _build_memory(data_dir: Path, cell: str, target: int) -> tuple[int, int, int]:
    from schemas import Observation
    from service.core import CellHub
    from service.settings import Settings

    hub = CellHub(Settings(data_dir=data_dir, zenoh_enabled=False))
    await hub.start()
    seed = 0
    try:
        while True:
            await hub.observe(Observation(cell=cell, mode="learn", objects=_scene(seed)))  # type: ignore[arg-type]
            seed += 1
            info = await hub.cell(cell)
            if info.ga2_categories >= target or seed > 20 * target:
                return info.ga1_categories, info.ga2_categories, seed
    finally:
        await hub.close()


async def _http_run(url: str, bodies: list[dict[str, Any]], clients: int) -> dict[str, float]:
    import httpx

    queue: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
    for b in bodies:
        queue.put_nowait(b)
    latencies: list[float] = []
    errors: list[str] = []

    async def worker(client: httpx.AsyncClient) -> None:
        while True:
            try:
                body = queue.get_nowait()
            except asyncio.QueueEmpty:
                return
            t0 = time.perf_counter()
            r = await client.post("/observe", json=body)
            latencies.append(time.perf_counter() - t0)
            if r.status_code != 200:
                errors.append(f"{r.status_code} {r.text[:200]}")

    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    async with httpx.AsyncClient(base_url=url, timeout=120, limits=limits) as client:
        await client.get("/healthz")  # open a connection before the clock starts
        t0 = time.perf_counter()
        await asyncio.gather(*(worker(client) for _ in range(clients)))
        elapsed = time.perf_counter() - t0
    if errors:
        raise RuntimeError(f"{len(errors)} requests failed, first: {errors[0]}")
    return _stats(latencies, elapsed)


class _RawClient:
    """A minimal HTTP/1.1 keep-alive client on one socket: what the server costs without a client library.

    It sends the same JSON body as the benchmark's httpx client (``json.dumps``), reads the status line, the
    headers up to the blank line and exactly ``content-length`` bytes of body; nothing else (the service always
    answers with a length, never chunked).
    """

    def __init__(self, url: str) -> None:
        host, port = url.removeprefix("http://").rsplit(":", 1)
        self.host = f"{host}:{port}"
        self.sock = socket.create_connection((host, int(port)))
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buf = b""

    def request(self, method: str, path: str, body: dict[str, Any] | None = None) -> tuple[int, bytes]:
        data = json.dumps(body).encode() if body is not None else b""
        head = (f"{method} {path} HTTP/1.1\r\nhost: {self.host}\r\ncontent-type: application/json\r\n"
                f"content-length: {len(data)}\r\n\r\n").encode()
        self.sock.sendall(head + data)
        while b"\r\n\r\n" not in self.buf:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise RuntimeError("the server closed the connection")
            self.buf += chunk
        header, _, rest = self.buf.partition(b"\r\n\r\n")
        lines = header.split(b"\r\n")
        status = int(lines[0].split(b" ")[1])
        length = next(int(v) for k, _, v in (ln.partition(b":") for ln in lines[1:]) if k.lower() == b"content-length")
        while len(rest) < length:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise RuntimeError("the server closed the connection")
            rest += chunk
        self.buf = rest[length:]
        return status, rest[:length]

    def close(self) -> None:
        self.sock.close()


async def _raw_clients(url: str, bodies: list[dict[str, Any]], clients: int) -> dict[str, float]:
    """``clients`` keep-alive connections with no client library (asyncio streams), as :class:`_RawClient` speaks,
    sharing ``bodies`` first come, first served: the server's own latency spread without the client's."""
    host, port = url.removeprefix("http://").rsplit(":", 1)
    queue: asyncio.Queue[bytes] = asyncio.Queue()
    for b in bodies:
        queue.put_nowait(json.dumps(b).encode())
    latencies: list[float] = []

    async def worker() -> None:
        reader, writer = await asyncio.open_connection(host, int(port))
        try:
            while True:
                try:
                    data = queue.get_nowait()
                except asyncio.QueueEmpty:
                    return
                t0 = time.perf_counter()
                writer.write((f"POST /observe HTTP/1.1\r\nhost: {host}:{port}\r\ncontent-type: application/json\r\n"
                              f"content-length: {len(data)}\r\n\r\n").encode() + data)  # fmt: skip
                head = await reader.readuntil(b"\r\n\r\n")
                lines = head.split(b"\r\n")
                length = next(int(v) for k, _, v in (ln.partition(b":") for ln in lines[1:])
                              if k.lower() == b"content-length")  # fmt: skip
                body = await reader.readexactly(length)
                latencies.append(time.perf_counter() - t0)
                status = int(lines[0].split(b" ")[1])
                if status != 200:
                    raise RuntimeError(f"{status} {body[:200]!r}")
        finally:
            writer.close()

    t0 = time.perf_counter()
    await asyncio.gather(*(worker() for _ in range(clients)))
    return _stats(latencies, time.perf_counter() - t0)


def _raw_run(url: str, bodies: list[dict[str, Any] | None], path: str = "/observe") -> dict[str, float]:
    """One client, one request at a time, through :class:`_RawClient`."""
    client = _RawClient(url)
    latencies = []
    try:
        t_all = time.perf_counter()
        for body in bodies:
            t0 = time.perf_counter()
            status, text = client.request("POST" if body is not None else "GET", path, body)
            latencies.append(time.perf_counter() - t0)
            if status != 200:
                raise RuntimeError(f"{status} {text[:200]!r}")
        return _stats(latencies, time.perf_counter() - t_all)
    finally:
        client.close()


async def _httpx_get(url: str, path: str, count: int) -> dict[str, float]:
    """One httpx client (as in :func:`_http_run`) asking ``GET path`` ``count`` times, one at a time."""
    import httpx

    latencies = []
    async with httpx.AsyncClient(base_url=url, timeout=120) as client:
        await client.get(path)
        t_all = time.perf_counter()
        for _ in range(count):
            t0 = time.perf_counter()
            r = await client.get(path)
            latencies.append(time.perf_counter() - t0)
            if r.status_code != 200:
                raise RuntimeError(f"{r.status_code} {r.text[:200]}")
        return _stats(latencies, time.perf_counter() - t_all)


async def _in_process(data_dir: Path, recognize: list[dict[str, Any]], learn: list[dict[str, Any]]) -> dict[str, Any]:
    from schemas import Observation
    from service.core import CellHub
    from service.core.replay import grid_for, net_objects
    from service.perception import Catalog, SceneObject
    from service.settings import Settings

    hub = CellHub(Settings(data_dir=data_dir, zenoh_enabled=False))
    await hub.start()
    out: dict[str, Any] = {}
    # The bare network starts from the same memory as the hub (taken before the hub learns anything).
    net = hub._cells[recognize[0]["cell"]].front.copy()
    try:
        for mode, bodies in (("recognize", recognize), ("learn", learn)):
            lat = []
            t_all = time.perf_counter()
            for b in bodies:
                obs = Observation.model_validate(b)
                t0 = time.perf_counter()
                await hub.observe(obs)
                lat.append(time.perf_counter() - t0)
            out[f"hub_{mode}"] = _stats(lat, time.perf_counter() - t_all)
        catalog = Catalog.default()
        for mode, bodies in (("recognize", recognize), ("learn", learn)):
            lat = []
            t_all = time.perf_counter()
            for b in bodies:
                scene = [SceneObject(catalog.resolve(o["type"]), o["x"], o["y"], o["rotation"]) for o in b["objects"]]
                t0 = time.perf_counter()
                grid = grid_for(scene, net.config.shape, catalog)
                if mode == "recognize":
                    net.recognize(grid, net_objects(scene))
                else:
                    net.learn(grid, net_objects(scene))
                lat.append(time.perf_counter() - t0)
            out[f"core_{mode}"] = _stats(lat, time.perf_counter() - t_all)
    finally:
        await hub.close()
    return out


async def _paired(url: str, data_dir: Path, bodies: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """One client's recognize three ways in turn on each observation: a bare socket to the server
    (:class:`_RawClient`), the in-process hub, and the bare network (``render`` + ``ARTgrid.recognize``), the order
    rotated from one observation to the next. Timed in the same moments, so a change of load on the machine falls
    on all three alike (the sections timed one after another can be minutes apart)."""
    from schemas import Observation
    from service.core import CellHub
    from service.core.replay import grid_for, net_objects
    from service.perception import Catalog, SceneObject
    from service.settings import Settings

    hub = CellHub(Settings(data_dir=data_dir, zenoh_enabled=False))
    await hub.start()
    client = _RawClient(url)
    catalog = Catalog.default()
    net = hub._cells[bodies[0]["cell"]].front.copy()
    lat: dict[str, list[float]] = {"raw": [], "hub": [], "core": []}

    async def raw(b: dict[str, Any]) -> None:
        status, text = client.request("POST", "/observe", b)
        if status != 200:
            raise RuntimeError(f"{status} {text[:200]!r}")

    async def in_hub(b: dict[str, Any]) -> None:
        await hub.observe(Observation.model_validate(b))

    async def core(b: dict[str, Any]) -> None:
        scene = [SceneObject(catalog.resolve(o["type"]), o["x"], o["y"], o["rotation"]) for o in b["objects"]]
        net.recognize(grid_for(scene, net.config.shape, catalog), net_objects(scene))

    ways = [("raw", raw), ("hub", in_hub), ("core", core)]
    try:
        for i, b in enumerate(bodies):
            for name, way in ways[i % 3:] + ways[: i % 3]:
                t0 = time.perf_counter()
                await way(b)
                lat[name].append(time.perf_counter() - t0)
    finally:
        client.close()
        await hub.close()
    return {name: _stats(v, sum(v)) for name, v in lat.items()}


def _learn_label(key: str) -> str:
    """``learn_single_16cells_c16`` -> ``--learn-batch 1, 16cells, clients 16`` (group commit: ``learn_c16``; bare
    sockets: ``learn_raw_c16``)."""
    design, _, rest = key.removeprefix("learn").rpartition("_c")
    single = design.startswith("_single")
    raw = "_raw" in design
    where = design.removeprefix("_single").removeprefix("_raw").strip("_")
    return ", ".join(p for p in ("--learn-batch 1" if single else "group commit", "bare sockets" if raw else "",
                                 where, f"clients {rest}") if p)


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of process ``pid`` so far (None where /proc is not there)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _with_server_cpu(
    proc: subprocess.Popen[bytes], url: str, bodies: list[dict[str, Any]], clients: int, raw: bool = False
) -> dict[str, float]:
    """:func:`_http_run`'s figures (:func:`_raw_clients`' with ``raw``), with the server's CPU time per request
    during it (``server_cpu_ms``) where known."""
    before = _cpu_seconds(proc.pid)
    got = asyncio.run((_raw_clients if raw else _http_run)(url, bodies, clients))
    after = _cpu_seconds(proc.pid)
    if before is not None and after is not None and got["requests"]:
        got["server_cpu_ms"] = (after - before) / got["requests"] * 1e3
    return got


def _start_server(data_dir: Path, port: int, log: Path, extra: tuple[str, ...] = ()) -> subprocess.Popen[bytes]:
    import httpx

    env = {k: v for k, v in os.environ.items() if not k.startswith("ARTGRID_")}
    env["ARTGRID_ZENOH_ENABLED"] = "false"
    cmd = [sys.executable, "-m", "client.cli", "serve", "--port", str(port), "--data-dir", str(data_dir),
           "--log-level", "warning", *extra]
    with open(log, "ab") as fh:
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=fh)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited: {log.read_text(errors='replace')[-2000:]}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    proc.kill()
    raise RuntimeError("server did not become ready")


def main(argv: list[str]) -> int:
    p = make_parser("artgrid bench service", plain_text((__doc__ or "").split("\n\n")[0]))
    p.add_argument("--categories", type=int, default=100, help=doc("Ga2 categories in the memory"))
    p.add_argument("--requests", type=int, default=200, help=doc("recognize requests per concurrency level"))
    p.add_argument("--learn-requests", type=int, default=60, help=doc("learn requests per concurrency level"))
    p.add_argument("--concurrency", default="1,4,16", help=doc("comma-separated client counts"))
    p.add_argument("--learn-cells", type=int, default=16,
                   help=doc("cells (and clients, one per cell) of the many-cell learn run"))
    p.add_argument("--json", dest="json_path", type=Path,
        help=doc("also write the figures to this JSON file", default="none")
    )
    p.add_argument("--store", metavar="ADDRESS",
                   help=doc("also learn on this store beside SQLite, e.g. postgresql://... (a scratch database)",
                            default="none"))  # fmt: skip
    p.add_argument("--recognize-workers", type=int, default=os.cpu_count() or 1,
                   help=doc("recognize worker processes of the second recognize server (0: no such run)",
                            default="the host's cores"))
    p.add_argument("--checkpoint-every", type=int, metavar="N",
                   help=doc("the learn servers' --checkpoint-every (a small N puts checkpoints in the learn runs)",
                            default="the server's default"))  # fmt: skip
    p.add_argument("--lease-seconds", type=float, default=2.0, help=doc("lease time of the hand-over run"))
    p.add_argument("--handovers", type=int, default=6,
                   help=doc("hand-overs measured with --store postgresql://..., in turn: the owner killed with "
                            "SIGKILL while a standby waits, killed and the standby started after, frozen with "
                            "SIGSTOP"))  # fmt: skip
    p.add_argument("--store-only", action="store_true",
                   help=doc("with --store, measure only the store figures (learning beside SQLite, "
                            "hand-over)"))  # fmt: skip
    args = p.parse_args(argv)
    try:
        levels = [int(x) for x in args.concurrency.split(",") if x.strip()]
    except ValueError:
        levels = []
    if not levels or min(levels) < 1 or args.requests < 1 or args.learn_requests < 1 or args.categories < 1 \
            or args.handovers < 0 or (args.checkpoint_every is not None and args.checkpoint_every < 1):  # fmt: skip
        print("artgrid bench service: counts must be positive", file=sys.stderr)
        return 2
    if args.store_only:
        if not args.store:
            print("artgrid bench service: --store-only needs --store ADDRESS", file=sys.stderr)
            return 2
        from service.bench.store import store_figures

        store = store_figures(args.store, args.learn_requests, levels, args.lease_seconds, args.handovers)
        if args.json_path is not None:
            args.json_path.write_text(json.dumps({"store": store}, indent=2))
            print(f"figures written to {args.json_path}")
        return 0

    cell = "bench"
    work = Path(tempfile.mkdtemp(prefix="artgrid-bench-"))
    proc: subprocess.Popen[bytes] | None = None
    try:
        served, local = work / "served", work / "local"
        print(f"building a memory of {args.categories} Ga2 categories ...", flush=True)
        n1, n2, seeds = asyncio.run(_build_memory(served, cell, args.categories))
        shutil.copytree(served, local)
        shutil.copytree(served, work / "paired")
        single, pooled = work / "single", work / "pooled"
        shutil.copytree(served, single)
        shutil.copytree(served, pooled)
        print(f"memory: {n1} Ga1 / {n2} Ga2 categories from {seeds} scenes")

        recognize = [
            {"cell": cell, "mode": "recognize", "objects": _jitter(_scene(k % seeds), k)} for k in range(args.requests)
        ]
        learn_all = [
            {"cell": cell, "mode": "learn", "objects": _scene(10_000 + k)}
            for k in range(args.learn_requests * len(levels))
        ]

        every = () if args.checkpoint_every is None else ("--checkpoint-every", str(args.checkpoint_every))
        port = _free_port()
        proc = _start_server(served, port, work / "server.log", every)
        url = f"http://127.0.0.1:{port}"
        http: dict[str, Any] = {}
        asyncio.run(_http_run(url, recognize[:20], 1))  # warm up (compiled kernels load on first use)
        for c in levels:
            http[f"recognize_c{c}"] = asyncio.run(_http_run(url, recognize, c))
        # Without a client library (what the server itself costs), and a trivial route.
        before = _cpu_seconds(proc.pid)
        raw = {"recognize_raw_c1": _raw_run(url, list(recognize))}
        after = _cpu_seconds(proc.pid)
        if before is not None and after is not None:
            raw["recognize_raw_c1"]["server_cpu_ms"] = (after - before) / len(recognize) * 1e3
        for c in levels[1:]:
            raw[f"recognize_raw_c{c}"] = asyncio.run(_raw_clients(url, recognize, c))
        paired = asyncio.run(_paired(url, work / "paired", recognize))
        raw["healthz_raw_c1"] = _raw_run(url, [None] * args.requests, "/healthz")
        raw["healthz_c1"] = asyncio.run(_httpx_get(url, "/healthz", args.requests))
        http.update(raw)
        if args.recognize_workers:
            port2 = _free_port()
            pool_proc = _start_server(pooled, port2, work / "server-pooled.log",
                                      ("--recognize-workers", str(args.recognize_workers)))
            try:
                url2 = f"http://127.0.0.1:{port2}"
                asyncio.run(_http_run(url2, recognize[:20], args.recognize_workers))
                for c in levels:
                    http[f"recognize_workers_c{c}"] = asyncio.run(_http_run(url2, recognize, c))
                for c in levels:
                    http[f"recognize_workers_raw_c{c}"] = asyncio.run(_raw_clients(url2, recognize, c))
            finally:
                pool_proc.send_signal(signal.SIGTERM)
                pool_proc.wait(timeout=60)
        many = max(1, args.learn_cells)
        spread = [{**body, "cell": f"{cell}-{k % many}"} for k, body in enumerate(learn_all[: args.learn_requests])]
        warm = [{**body, "cell": f"{cell}-{k}"} for k, body in enumerate(learn_all[:many])]  # create the cells
        top = levels[-1]
        learn_raw = [{"cell": cell, "mode": "learn", "objects": _scene(20_000 + k)} for k in range(args.learn_requests)]
        spread_raw = [{"cell": f"{cell}-{k % many}", "mode": "learn", "objects": _scene(30_000 + k)}
                      for k in range(args.learn_requests)]
        for design, data, extra in (("", served, ()), ("_single", single, ("--learn-batch", "1", *every))):
            if extra:
                proc.send_signal(signal.SIGTERM)
                proc.wait(timeout=60)
                port = _free_port()
                proc = _start_server(data, port, work / "server-single.log", extra)
                url = f"http://127.0.0.1:{port}"
            for i, c in enumerate(levels):
                chunk = learn_all[i * args.learn_requests : (i + 1) * args.learn_requests]
                http[f"learn{design}_c{c}"] = _with_server_cpu(proc, url, chunk, c)
            # The most clients again through bare sockets (fresh scenes): what the server takes without httpx's CPU.
            http[f"learn{design}_raw_c{top}"] = _with_server_cpu(proc, url, learn_raw, top, raw=True)
            asyncio.run(_http_run(url, warm, many))
            http[f"learn{design}_{many}cells_c{many}"] = _with_server_cpu(proc, url, spread, many)
            http[f"learn{design}_raw_{many}cells_c{many}"] = _with_server_cpu(proc, url, spread_raw, many, raw=True)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        proc = None

        # In process: the same recognitions, and the learn observations in the same order as the server saw.
        from service.api.server import run_on_service_loop

        local_fig = run_on_service_loop(_in_process(local, recognize, learn_all))
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        shutil.rmtree(work, ignore_errors=True)

    figures: dict[str, Any] = {
        "memory": {"ga1": n1, "ga2": n2},
        "http": http,
        "in_process": local_fig,
        "ratio_recognize_c1_http_vs_hub": http[f"recognize_c{levels[0]}"]["median_ms"]
        / local_fig["hub_recognize"]["median_ms"],
        "ratio_recognize_c1_http_vs_core": http[f"recognize_c{levels[0]}"]["median_ms"]
        / local_fig["core_recognize"]["median_ms"],
        "cpu_count": os.cpu_count(),
    }
    print()
    print(f"{'what':<34}{'req/s':>9}{'median ms':>12}{'p99 ms':>10}")
    rows = [(f"HTTP {k.replace('_c', ', clients ')}", v) for k, v in http.items()]
    rows += [
        ("in-process hub recognize", local_fig["hub_recognize"]),
        ("in-process hub learn", local_fig["hub_learn"]),
        ("bare network recognize", local_fig["core_recognize"]),
        ("bare network learn", local_fig["core_learn"]),
    ]
    for name, v in rows:
        print(f"{name:<34}{v['rps']:>9.1f}{v['median_ms']:>12.2f}{v['p99_ms']:>10.2f}")
    print()
    print(f"single-client recognize, HTTP / in-process hub median: {figures['ratio_recognize_c1_http_vs_hub']:.2f}x")
    print(f"single-client recognize, HTTP / bare network median:   {figures['ratio_recognize_c1_http_vs_core']:.2f}x")
    core1 = local_fig["core_recognize"]["median_ms"]
    h1, r1 = http.get("recognize_c1", http["recognize_raw_c1"])["median_ms"], http["recognize_raw_c1"]["median_ms"]
    print(f"one client's recognize, median: httpx {h1:.2f} ms, raw socket {r1:.2f} ms, in-process hub "
          f"{local_fig['hub_recognize']['median_ms']:.2f} ms, bare network {core1:.2f} ms: the service adds "
          f"{r1 - core1:+.2f} ms to the network (HTTP stack, validation, serialisation, hub), httpx "
          f"{h1 - r1:+.2f} ms more; GET /healthz {http['healthz_c1']['median_ms']:.2f} ms with httpx, "
          f"{http['healthz_raw_c1']['median_ms']:.2f} ms raw")
    cpu1 = http["recognize_raw_c1"].get("server_cpu_ms")
    if cpu1 is not None:
        print(f"one client's recognize through a bare socket: the server's CPU time per request {cpu1:.2f} ms (user + "
              f"system, its process), {cpu1 - core1:+.2f} ms against the bare network's median")
    pr, ph, pc = (paired[k]["median_ms"] for k in ("raw", "hub", "core"))
    print(f"one client's recognize, the three in turn on each observation: raw socket {pr:.2f} ms, in-process hub "
          f"{ph:.2f} ms, bare network {pc:.2f} ms: the server adds {pr - pc:+.2f} ms to the network (the hub "
          f"{ph - pc:+.2f} ms of it)")
    figures["paired_recognize_c1"] = paired
    base1 = http[f"recognize_c{levels[0]}"]
    for design in ("recognize", "recognize_raw", "recognize_workers", "recognize_workers_raw"):
        first = http.get(f"{design}_c{levels[0]}")
        if first is None or any(f"{design}_c{c}" not in http for c in levels):
            continue
        label = "in threads" if design.startswith("recognize_raw") or design == "recognize" else \
            f"{args.recognize_workers} worker processes"  # fmt: skip
        label += ", raw sockets" if design.endswith("raw") else ", httpx"
        grow = ", ".join(f"{c} clients {http[f'{design}_c{c}']['rps'] / first['rps']:.2f}x" for c in levels[1:])
        tail = http[f"{design}_c{levels[-1]}"]
        print(f"recognize {label}: req/s against its 1 client: {grow}; p99 / median at {levels[-1]} clients "
              f"{tail['p99_ms'] / tail['median_ms']:.1f}x; 1 client {first['median_ms'] - base1['median_ms']:+.2f} ms "
              f"median against threads, {first['median_ms'] - local_fig['core_recognize']['median_ms']:+.2f} ms "
              "against the bare network")
    for key in [k for k in http if k.startswith("learn_") and not k.startswith("learn_single")]:
        before = http.get(key.replace("learn_", "learn_single_", 1))
        if before:
            print(f"{key.replace('learn_', 'learn, ').replace('_c', ', clients ')}: group commit / one transaction "
                  f"per event {http[key]['rps'] / before['rps']:.1f}x req/s")
    for key in [k for k in http if k.startswith("learn") and "_raw" in k]:
        v = http[key]
        print(f"learn, {_learn_label(key)}: {v['rps']:.1f} learns/s, p99 / median {v['p99_ms'] / v['median_ms']:.1f}x")
    cpu = [(k, v["server_cpu_ms"]) for k, v in http.items() if k.startswith("learn") and "server_cpu_ms" in v]
    if cpu:
        print("learn, the server's CPU time per request (user + system, its process): " + ", ".join(
            f"{_learn_label(k)} {ms:.1f} ms" for k, ms in cpu))
    if args.store:
        from service.bench.store import store_figures

        figures["store"] = store_figures(args.store, args.learn_requests, levels, args.lease_seconds, args.handovers)
    if args.json_path is not None:
        args.json_path.write_text(json.dumps(figures, indent=2))
        print(f"figures written to {args.json_path}")
    return 0
