"""Durability: restarts keep the memory; SIGKILL at random moments loses nothing acknowledged, half-writes nothing."""

from __future__ import annotations

import io
import random
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from service.artgrid import ARTgrid, ARTgridConfig
from service.core.replay import replay
from service.perception import Catalog, random_scene
from service.store import SQLiteStore, decode, open_store


def _scene(seed: int) -> list[dict[str, Any]]:
    count = 2 + seed % 4
    return [
        {"type": o.type, "x": o.x, "y": o.y, "rotation": o.rotation, "scale": o.scale}
        for o in random_scene(seed, count)
    ]


def _replayed_state(data_dir: Path | str, cell: str) -> dict[str, Any]:
    store = open_store(data_dir)
    try:
        config = ARTgridConfig.from_dict(dict(store.cells())[cell])
        net = ARTgrid(config)
        replay(net, store.log(cell), Catalog.default())
    finally:
        store.close()
    return net.state_dict()


def _assert_same_state(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype and np.array_equal(a[key], b[key]), key
        else:
            assert a[key] == b[key], key


def _served_state(url: str, cell: str) -> dict[str, Any]:
    r = httpx.get(f"{url}/cells/{cell}/export", timeout=60)
    assert r.status_code == 200
    return decode(r.content).state


def test_memory_survives_a_clean_restart(spawn, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    data = tmp_path / "data"
    s = spawn("--checkpoint-every", "3", data_dir=data)
    with s.client() as c:
        for seed in range(7):
            body = {"cell": "p", "objects": _scene(seed), "sequence": [1, 0]}
            assert c.post("/observe", json=body).status_code == 200
        tree = c.get("/cells/p/categories").json()
        info = c.get("/cells/p").json()
        rec = c.post("/observe", json={"cell": "p", "mode": "recognize", "objects": _scene(3)}).json()
    state = _served_state(s.url, "p")
    # uvicorn re-raises SIGTERM after its graceful shutdown, so the exit status is -SIGTERM.
    assert s.stop() in (0, -15)
    store = SQLiteStore(data)
    try:
        # The clean shutdown wrote a checkpoint covering the whole log.
        checkpoint = store.checkpoint("p")
        assert checkpoint is not None and checkpoint.event_id == store.last_id("p") and checkpoint.events == 7
    finally:
        store.close()
    s2 = spawn(data_dir=data)
    with s2.client() as c:
        assert c.get("/cells/p/categories").json() == tree
        assert c.get("/cells/p").json()["observations"] == info["observations"] == 7
        again = c.post("/observe", json={"cell": "p", "mode": "recognize", "objects": _scene(3)}).json()
        assert {k: again[k] for k in ("ga1", "ga2", "mto", "assembly_sequence")} == {
            k: rec[k] for k in ("ga1", "ga2", "mto", "assembly_sequence")
        }
    _assert_same_state(_served_state(s2.url, "p"), state)


@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
def test_sigkill_loses_nothing_acknowledged(spawn, tmp_path: Path, kind: str, request: pytest.FixtureRequest) -> None:  # type: ignore[no-untyped-def]
    data = tmp_path / "data"
    # The same test on the shared store: a restart after SIGKILL is a standby that waits for the dead lease.
    address: Path | str = data
    extra: tuple[str, ...] = ()
    if kind == "postgresql":
        address = request.getfixturevalue("pg_url")
        extra = ("--store", str(address), "--standby", "--lease-seconds", "1")
    rng = random.Random(20240601)
    acked: dict[int, list[dict[str, Any]]] = {}
    lock = threading.Lock()
    next_seed = [0]
    errors: list[str] = []

    def sender(url: str, stop: threading.Event) -> None:
        with httpx.Client(base_url=url, timeout=30) as c:
            while not stop.is_set():
                with lock:
                    seed = next_seed[0]
                    next_seed[0] += 1
                objects = _scene(seed)
                try:
                    r = c.post("/observe", json={"cell": "k", "objects": objects})
                except httpx.HTTPError:
                    return  # the server died under us: this one was never acknowledged
                with lock:
                    if r.status_code != 200:
                        errors.append(r.text)
                        return
                    acked[r.json()["observation_id"]] = objects

    for _ in range(4):
        s = spawn("--checkpoint-every", "4", *extra, data_dir=data)
        stop = threading.Event()
        threads = [threading.Thread(target=sender, args=(s.url, stop)) for _ in range(3)]
        for t in threads:
            t.start()
        # Let a few events through whatever the machine's load, then kill at a random moment.
        start = len(acked)
        deadline = time.monotonic() + 60
        while len(acked) < start + 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.6))
        s.kill()
        stop.set()
        for t in threads:
            t.join(timeout=60)

    assert not errors, errors
    assert len(acked) >= 12, "too few observations were acknowledged to test anything"
    store = open_store(address)
    try:
        logged = {row.id: row for row in store.log("k")}
        checkpoint = store.checkpoint("k")
    finally:
        store.close()
    missing = sorted(set(acked) - set(logged))
    assert not missing, f"acknowledged observations missing from the log: {missing}"
    for oid, objects in acked.items():
        got = [(t, x, y) for (t, x, y, _r, _s) in logged[oid].objects]
        assert got == [(o["type"], o["x"], o["y"]) for o in objects]
    assert checkpoint is not None and checkpoint.event_id <= max(logged)

    # The memory the restarted server loads (checkpoint + tail of the log) equals a replay of the whole log.
    s = spawn(*extra, data_dir=data)
    served = _served_state(s.url, "k")
    assert served["n_events"] == len(logged)
    s.stop()
    _assert_same_state(served, _replayed_state(address, "k"))


def test_export_archive_has_no_pickle(spawn, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    s = spawn(data_dir=tmp_path / "data")
    with s.client() as c:
        c.post("/observe", json={"cell": "x", "objects": _scene(1)})
        blob = c.get("/cells/x/export").content
    with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
        assert all(npz[k].dtype != object for k in npz.files)
    snap = decode(blob)
    assert snap.extra["cell"] == "x" and snap.extra["events"] == 1 and len(snap.extra["log"]) == 1
