"""``artgrid bench zenoh``: Zenoh get->reply latency and throughput beside REST, from one run.

What is measured (all against ``artgrid serve`` subprocesses on loopback, after learning ``--learn`` scenes of
the service bench's generator, about one Ga2 category each):

- core: the in-process recognize of the same observations: ``CellHub.observe`` in this process (its own hub and
  store with the same memory), and the bare network (``render`` + ``ARTgrid.recognize``), i.e. the work any
  transport has to wait for;
- bare zenoh: get->reply round trip to a queryable that answers at once from Zenoh's thread (two sessions of
  this process, the same client mode and loopback TCP), i.e. the transport alone;
- zenoh / rest recognize: one request at a time, median and p99, through the Python clients; "zenoh raw" sends
  the same JSON with a bare ``Session.get`` and does not parse the reply (what the service itself costs), timed
  in turn with the client's get on each probe;
- throughput: ``--burst`` recognitions, pipelined puts on ``artgrid/<cell>/observe`` counted on
  ``artgrid/<cell>/result``, against ``--workers`` threads posting to ``/observe``; each on a server that
  recognizes in its own process and on one with ``--recognize-workers`` worker processes. The floor beside them
  is what the host's cores can recognize at all: cores / median bare-network recognize time, and measured: the
  bare network in as many processes as cores at once, beside one process alone, in alternate rounds (on the
  2-core development machine two processes together recognized 1.4-1.7x what one did, not 2x: 870-960
  recognitions/s at 100 categories).

Checked at the end, each with its figures: the latency aim, median Zenoh recognize latency <= 1.5 x (median core +
median bare Zenoh round trip); and the two targets the service's Zenoh path is held to, a get->reply recognize within
0.5 ms of the in-process hub's (``latency_target_met``) and 1000 recognize puts a second (``puts_target_met``), the
best of the servers measured, printed beside the measured floor, since puts cannot outrun what the host's cores
recognize without any service at all.
"""

from __future__ import annotations

import json
import os
import pickle
import queue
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
from schemas.session import zenoh_config

__all__ = ["main"]

CELL = "bench"
#: The targets checked at the end (see the module docstring).
LATENCY_TARGET_MS = 0.5
PUTS_TARGET = 1000


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _scenes(n: int, seed: int) -> list[list[dict[str, Any]]]:
    """``n`` random structures of 3-6 blocks (the service bench's), most of them a Ga2 category of their own."""
    from service.perception import random_scene

    return [
        [{"type": o.type, "x": round(o.x, 3), "y": round(o.y, 3), "rotation": round(o.rotation, 3)}
         for o in random_scene(seed * 100_003 + k, 3 + k % 4)]
        for k in range(n)
    ]  # fmt: skip


def _probes(scenes: list[list[dict[str, Any]]], n: int) -> list[list[dict[str, Any]]]:
    """``n`` recognize observations: the learned scenes in turn, each moved by up to 1.5 mm."""
    return [
        [{**o, "x": o["x"] + (k % 3 - 1) * 1.5, "y": o["y"] + (k % 2) * 1.5} for o in scenes[k % len(scenes)]]
        for k in range(n)
    ]


def _stats(samples: list[float]) -> dict[str, float]:
    ordered = sorted(samples)
    p99 = ordered[min(len(ordered) - 1, round(0.99 * (len(ordered) - 1)))]
    return {"median_ms": statistics.median(ordered) * 1e3, "p99_ms": p99 * 1e3, "n": float(len(ordered))}


def _timed(fn: Callable[[Any], object], inputs: list[Any], warmup: int = 20) -> list[float]:
    """Seconds of ``fn`` on each of ``inputs``, after ``warmup`` calls."""
    return _timed_in_turn({"fn": fn}, inputs, warmup)["fn"]


def _timed_in_turn(fns: dict[str, Callable[[Any], object]], inputs: list[Any], warmup: int = 20
                   ) -> dict[str, list[float]]:
    """Seconds of each of ``fns`` on each of ``inputs`` (after ``warmup`` calls of each), taken in turn on every
    input, the order rotated from one input to the next, so that the machine's moments fall on all of them alike
    (the client library's get against a bare one)."""
    names = list(fns)
    for k in range(warmup):
        for name in names:
            fns[name](inputs[k % len(inputs)])
    out: dict[str, list[float]] = {name: [] for name in names}
    for i, x in enumerate(inputs):
        for name in names[i % len(names):] + names[:i % len(names)]:
            t0 = time.perf_counter()
            fns[name](x)
            out[name].append(time.perf_counter() - t0)
    return out


class _Server:
    def __init__(self, tmp: Path, data: Path, workers: int) -> None:
        import httpx

        self.port, zport = _free_port(), _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.endpoint = f"tcp/127.0.0.1:{zport}"
        cmd = [
            sys.executable, "-m", "client.cli", "serve", "--port", str(self.port), "--data-dir", str(data),
            "--zenoh-listen", self.endpoint, "--log-level", "warning", "--recognize-workers", str(workers),
        ]  # fmt: skip
        self.log = (tmp / f"service-{workers}.log").open("wb")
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


def _core_latency(
    data: Path, scenes: list[list[dict[str, Any]]], probes: list[list[dict[str, Any]]], state_path: Path
) -> tuple[list[float], list[float], tuple[int, int]]:
    """Learn ``scenes`` into a fresh store at ``data``; the in-process hub's and the bare network's recognize
    times of ``probes``, and the memory's (Ga1, Ga2) categories. The network's state is written to ``state_path``
    (for :func:`_floor`)."""
    import schemas
    from service.api.server import run_on_service_loop
    from service.core.hub import CellHub
    from service.settings import Settings

    async def run() -> tuple[list[float], list[float], tuple[int, int]]:
        hub = CellHub(Settings(data_dir=data, zenoh_enabled=False, port=0))
        await hub.start()
        try:
            for scene in scenes:
                await hub.observe(schemas.Observation.model_validate({"cell": CELL, "objects": scene}))
            info = await hub.cell(CELL)
            obs = [schemas.Observation.model_validate({"cell": CELL, "mode": "recognize", "objects": p})
                   for p in probes]  # fmt: skip
            for o in obs[:20]:
                await hub.observe(o)
            hub_times = []
            for o in obs:
                t0 = time.perf_counter()
                await hub.observe(o)
                hub_times.append(time.perf_counter() - t0)
            net = hub._cells[CELL].front
            with state_path.open("wb") as fh:
                pickle.dump(net.state_dict(), fh)
            return hub_times, _timed(_bare_network(net), probes), (info.ga1_categories, info.ga2_categories)
        finally:
            await hub.close()

    return run_on_service_loop(run())


def _bare_network(net: Any) -> Callable[[list[dict[str, Any]]], None]:
    """The bare network's work for one probe, as every figure of it here times it: the scene's objects, ``render``
    and ``ARTgrid.recognize`` on ``net`` (what any transport has to wait for)."""
    from service.core.replay import grid_for, net_objects
    from service.perception import Catalog, SceneObject

    catalog = Catalog.default()

    def bare(probe: list[dict[str, Any]]) -> None:
        scene = [SceneObject(catalog.resolve(o["type"]), o["x"], o["y"], o["rotation"]) for o in probe]
        net.recognize(grid_for(scene, net.config.shape, catalog), net_objects(scene))

    return bare


_FLOOR_ROUNDS = 6  # alternately one process alone and all at once


def _floor_worker(index: int, state_path: str, probes: list[list[dict[str, Any]]], sync: Any, out: Any) -> None:
    """Process ``index`` of :func:`_floor`: the bare network (``render`` + ``ARTgrid.recognize``) of ``probes`` in
    each round where it runs (process 0 alone in the even rounds, every process in the odd ones), each round
    started by every process together; puts ``(index, round, seconds)`` on ``out``."""
    from service.artgrid import ARTgrid

    with open(state_path, "rb") as fh:
        bare = _bare_network(ARTgrid.from_state(pickle.load(fh)))
    for probe in probes[:20]:  # compiled kernels load, caches warm
        bare(probe)
    for rnd in range(_FLOOR_ROUNDS):
        sync.wait()
        if rnd % 2 == 1 or index == 0:
            t0 = time.perf_counter()
            for probe in probes:
                bare(probe)
            out.put((index, rnd, time.perf_counter() - t0))
        sync.wait()  # the round ends when every process has ended it


def _floor(state_path: Path, probes: list[list[dict[str, Any]]], processes: int) -> tuple[float, float]:
    """Recognitions per second of one process running the bare network alone, and of ``processes`` processes
    running it at once, each on its own copy of the memory (no service, no transport), in alternate rounds of the
    same processes (medians over the rounds): what this host's cores give when they all recognize, which is less
    than ``processes`` times the one where the cores share a physical core or its caches."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")  # a fresh interpreter: nothing of this process's threads
    sync = ctx.Barrier(processes)
    out = ctx.Queue()
    procs = [ctx.Process(target=_floor_worker, args=(i, str(state_path), probes, sync, out))
             for i in range(processes)]  # fmt: skip
    for proc in procs:
        proc.start()
    runs = (_FLOOR_ROUNDS + 1) // 2 + _FLOOR_ROUNDS // 2 * processes  # one in each even round, all in the odd
    got: list[tuple[int, int, float]] = []
    finished = False
    try:
        deadline = time.monotonic() + 600
        while len(got) < runs:
            try:
                got.append(out.get(timeout=1))
            except queue.Empty:
                failed = [p.exitcode for p in procs if p.exitcode not in (None, 0)]
                if failed or time.monotonic() > deadline:  # the others would wait at the barrier for ever
                    raise RuntimeError(f"the floor's processes did not finish (exit codes {failed})") from None
        finished = True
    finally:
        for proc in procs:
            proc.join(30 if finished else 0)
            if proc.is_alive():
                proc.kill()
                proc.join()
    alone = [t for _, rnd, t in got if rnd % 2 == 0]
    together = [max(t for _, r, t in got if r == rnd) for rnd in range(1, _FLOOR_ROUNDS, 2)]
    n = len(probes)
    return n / statistics.median(alone), processes * n / statistics.median(together)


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

            def once(_: object) -> None:
                replies = list(client.get("bench/echo", payload=body, timeout=10))
                if not replies or replies[0].ok is None:
                    raise RuntimeError("the echo queryable did not answer")

            return _timed(once, [None] * n)


def _zenoh_throughput(endpoint: str, probes: list[list[dict[str, Any]]], burst: int) -> float:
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
        zc.recognize(probes[0], cell=CELL)
        time.sleep(0.5)  # the subscription travels to the service asynchronously
        bodies = [json.dumps({"objects": p, "mode": "recognize"}) for p in probes]
        t0 = time.perf_counter()
        for i in range(burst):
            zc.session.put(
                cell_key(CELL, Topic.OBSERVE), bodies[i % len(bodies)], attachment=f"id=b{i}",
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        if not done.wait(300):
            raise RuntimeError(f"only {count[0]} of {burst} results arrived")
        elapsed = time.perf_counter() - t0
        sub.undeclare()  # type: ignore[no-untyped-call]
    return burst / elapsed


def _rest_throughput(url: str, probes: list[list[dict[str, Any]]], burst: int, workers: int) -> float:
    import httpx

    bodies = [{"cell": CELL, "mode": "recognize", "objects": p} for p in probes]
    per = [burst // workers + (1 if i < burst % workers else 0) for i in range(workers)]
    errors: list[str] = []

    def work(k: int) -> None:
        with httpx.Client(base_url=url, timeout=30) as http:
            for j in range(k):
                r = http.post("/observe", json=bodies[j % len(bodies)])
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


def _raw_get(session: Any, probe: list[dict[str, Any]]) -> None:
    """One recognize get with a bare ``Session.get``: the JSON sent as is, the reply's bytes not parsed."""
    body = json.dumps({"objects": probe})
    replies = list(session.get(cell_key(CELL, Topic.RECOGNIZE), payload=body, timeout=30))
    if not replies or replies[0].ok is None:
        raise RuntimeError("the recognize queryable did not answer")


def main(argv: list[str]) -> int:
    """Run the benchmark and print (and with ``--json``, write) the figures."""
    p = make_parser("artgrid bench zenoh", plain_text((__doc__ or "").splitlines()[0]))
    p.add_argument("-n", "--requests", type=int, default=300, help=doc("sequential requests per latency figure"))
    p.add_argument("--burst", type=int, default=1000, help=doc("observations per throughput figure"))
    p.add_argument("--learn", type=int, default=100, help=doc("scenes learned before measuring (a category each)"))
    p.add_argument("--workers", type=int, default=4, help=doc("REST client threads for throughput"))
    p.add_argument("--recognize-workers", type=int, default=os.cpu_count() or 1,
                   help=doc("recognize worker processes of the second server (0: no such server)",
                            default="the host's cores"))  # fmt: skip
    p.add_argument("--seed", type=int, default=7, help=doc("seed of the scenes"))
    p.add_argument("--json", dest="json_path", type=Path, metavar="PATH",
        help=doc("also write the figures as JSON", default="none")
    )
    args = p.parse_args(argv)
    if min(args.requests, args.burst, args.learn, args.workers) < 1 or args.recognize_workers < 0:
        p.error("--requests, --burst, --learn and --workers must be at least 1, --recognize-workers at least 0")

    import shutil

    from client._zenoh_client import ZenohClient

    scenes = _scenes(args.learn, args.seed)
    probes = _probes(scenes, args.requests)
    cores = os.cpu_count() or 1
    results: dict[str, Any] = {"requests": args.requests, "burst": args.burst, "learned": args.learn, "cores": cores}
    with tempfile.TemporaryDirectory(prefix="artgrid-bench-zenoh-") as tmpdir:
        tmp = Path(tmpdir)
        print(f"learning {args.learn} scenes; core (in-process hub, bare network) ...", flush=True)
        hub_times, bare_times, (ga1, ga2) = _core_latency(tmp / "core", scenes, probes, tmp / "state.pickle")
        results["memory"] = {"ga1": ga1, "ga2": ga2}
        results["core"] = _stats(hub_times)
        results["bare_network"] = _stats(bare_times)
        results["floor_obs_per_s"] = cores / (results["bare_network"]["median_ms"] / 1e3)
        print(f"bare network in 1 and in {cores} processes at once ...", flush=True)
        floor_probes = probes * max(1, -(-200 // len(probes)))  # long enough to time (the probes again)
        one, many = _floor(tmp / "state.pickle", floor_probes, cores)
        results["one_process_obs_per_s"], results["measured_floor_obs_per_s"] = one, many
        print("bare zenoh round trip ...", flush=True)
        results["bare_zenoh"] = _stats(_bare_zenoh(args.requests))
        designs = [("", 0)] + ([("_workers", args.recognize_workers)] if args.recognize_workers else [])
        for suffix, workers in designs:
            data = tmp / f"served{suffix}"
            shutil.copytree(tmp / "core", data)  # the same memory as the in-process figures
            server = _Server(tmp, data, workers)
            try:
                import httpx

                with httpx.Client(base_url=server.url, timeout=30) as http:
                    print(f"rest recognize{suffix} ...", flush=True)
                    results[f"rest{suffix}"] = _stats(_timed(
                        lambda b: http.post("/observe", json=b).raise_for_status(),
                        [{"cell": CELL, "mode": "recognize", "objects": p} for p in probes],
                    ))  # fmt: skip
                with ZenohClient(server.endpoint, timeout=30) as zc:
                    print(f"zenoh recognize{suffix} ...", flush=True)
                    gets = _timed_in_turn({"lib": lambda x: zc.recognize(x, cell=CELL),
                                           "raw": lambda x: _raw_get(zc.session, x)}, probes)
                    results[f"zenoh{suffix}"] = _stats(gets["lib"])
                    results[f"zenoh_raw{suffix}"] = _stats(gets["raw"])
                print(f"throughput{suffix} ...", flush=True)
                results[f"zenoh_obs_per_s{suffix}"] = _zenoh_throughput(server.endpoint, probes, args.burst)
                results[f"rest_obs_per_s{suffix}"] = _rest_throughput(server.url, probes, args.burst, args.workers)
            finally:
                server.stop()

    budget = 1.5 * (results["core"]["median_ms"] + results["bare_zenoh"]["median_ms"])
    results["aim_ms"] = budget
    results["aim_met"] = results["zenoh"]["median_ms"] <= budget
    latency_target = results["core"]["median_ms"] + LATENCY_TARGET_MS
    results["latency_target_ms"] = latency_target
    results["latency_target_met"] = results["zenoh"]["median_ms"] <= latency_target
    best_puts = max(results[f"zenoh_obs_per_s{suffix}"] for suffix, _ in designs)
    results["puts_target_met"] = best_puts >= PUTS_TARGET
    print()
    print(f"memory: {ga1} Ga1 / {ga2} Ga2 categories from {args.learn} scenes; {cores} cores")
    print(f"{'recognize latency':<34}{'median ms':>11}{'p99 ms':>10}")
    rows = [("core", "core (in-process hub)"), ("bare_network", "bare network (render + recognize)"),
            ("bare_zenoh", "bare zenoh get->reply")]  # fmt: skip
    for suffix, workers in designs:
        what = f", {workers} workers" if workers else ""
        rows += [(f"zenoh{suffix}", f"zenoh get->reply{what}"), (f"zenoh_raw{suffix}", f"zenoh raw get{what}"),
                 (f"rest{suffix}", f"REST POST /observe{what}")]  # fmt: skip
    for name, label in rows:
        print(f"{label:<34}{results[name]['median_ms']:>11.2f}{results[name]['p99_ms']:>10.2f}")
    print()
    core_ms = results["bare_network"]["median_ms"]
    for suffix, workers in designs:
        what = f"{workers} recognize workers" if workers else "in process"
        z, r = results[f"zenoh_obs_per_s{suffix}"], results[f"rest_obs_per_s{suffix}"]
        print(f"sustained recognitions/s, {what}: zenoh puts {z:.0f}, REST ({args.workers} threads) {r:.0f}; "
              f"zenoh puts / floor {z / results['floor_obs_per_s']:.2f}, / measured floor "
              f"{z / results['measured_floor_obs_per_s']:.2f}")  # fmt: skip
        raw = results[f"zenoh_raw{suffix}"]["median_ms"]
        print(f"  zenoh raw get, {what}: {raw - core_ms:+.2f} ms against the bare network, "
              f"{raw - results['core']['median_ms']:+.2f} ms against the in-process hub")  # fmt: skip
    print(f"floor: {cores} cores / {core_ms:.2f} ms bare-network recognize = {results['floor_obs_per_s']:.0f} "
          "recognitions/s")
    one, many = results["one_process_obs_per_s"], results["measured_floor_obs_per_s"]
    print(f"measured floor: the bare network in {cores} processes at once {many:.0f} recognitions/s, "
          f"{many / one:.2f}x one process's {one:.0f}/s")
    verdict = "met" if results["aim_met"] else "NOT met"
    print(f"aim: zenoh median <= 1.5 x (core + bare zenoh) = {budget:.2f} ms: {verdict}")
    verdict = "met" if results["latency_target_met"] else "NOT met"
    print(f"target: zenoh get->reply median <= in-process hub + {LATENCY_TARGET_MS} ms = {latency_target:.2f} ms: "
          f"{verdict} ({results['zenoh']['median_ms'] - results['core']['median_ms']:+.2f} ms)")
    verdict = "met" if results["puts_target_met"] else "NOT met"
    print(f"target: >= {PUTS_TARGET} recognize puts/s: {verdict} (best {best_puts:.0f}/s; the measured floor "
          f"{many:.0f}/s{', itself below the target' if many < PUTS_TARGET else ''})")
    if args.json_path is not None:
        args.json_path.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {args.json_path}")
    return 0
