"""Cells on a shared PostgreSQL store: hand-over after SIGKILL to a standby on "another host" (its own folder,
nothing shared but the database), and a database restart in the middle of learning."""

from __future__ import annotations

import random
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from pgserver import PostgresServer

from service.artgrid import ARTgrid, ARTgridConfig
from service.core.replay import replay, same_state
from service.perception import Catalog, random_scene
from service.store import decode
from service.store.postgres import PostgresStore

WAITING = "taking the cells over when that lease ends"


def _scene(seed: int) -> list[dict[str, Any]]:
    return [
        {"type": o.type, "x": o.x, "y": o.y, "rotation": o.rotation, "scale": o.scale}
        for o in random_scene(seed, 2 + seed % 4)
    ]


def _replayed(url: str, cell: str) -> tuple[dict[str, Any], set[int]]:
    store = PostgresStore(url)
    try:
        net = ARTgrid(ARTgridConfig.from_dict(dict(store.cells())[cell]))
        rows = list(store.log(cell))
        replay(net, rows, Catalog.default())
    finally:
        store.close()
    return net.state_dict(), {r.id for r in rows}


def _served(url: str, cell: str) -> dict[str, Any]:
    r = httpx.get(f"{url}/cells/{cell}/export", timeout=60)
    assert r.status_code == 200, r.text
    return decode(r.content).state


class Senders:
    """Threads that learn distinct scenes into one cell and record what each reply said."""

    def __init__(self, cell: str, n: int = 3) -> None:
        self.cell = cell
        self.acked: dict[int, list[dict[str, Any]]] = {}
        self.codes: list[str] = []
        self.errors: list[str] = []
        self._lock = threading.Lock()
        self._seed = 0
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._run) for _ in range(n)]
        self.url = ""

    def start(self, url: str) -> Senders:
        self.url = url
        for t in self._threads:
            t.start()
        return self

    def _run(self) -> None:
        with httpx.Client(base_url=self.url, timeout=30) as c:
            while not self._stop.is_set():
                with self._lock:
                    seed = self._seed
                    self._seed += 1
                objects = _scene(seed)
                try:
                    r = c.post("/observe", json={"cell": self.cell, "objects": objects})
                except httpx.HTTPError:
                    time.sleep(0.05)
                    continue  # the server died under us or is busy: this one was never acknowledged
                with self._lock:
                    if r.status_code == 200:
                        self.acked[r.json()["observation_id"]] = objects
                    elif r.status_code == 503:
                        self.codes.append(r.json()["error"])
                        time.sleep(0.05)
                    else:
                        self.errors.append(r.text)

    def wait_for(self, count: int, what: str, limit: float = 60.0) -> None:
        deadline = time.monotonic() + limit
        while len(self.acked) < count:
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            time.sleep(0.01)

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=60)


def _ready(url: str, limit: float = 60.0) -> float:
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/readyz", timeout=1.0).status_code == 200:
                return time.monotonic()
        except httpx.HTTPError:
            pass
        time.sleep(0.02)
    raise AssertionError(f"{url} did not become ready")


@pytest.mark.parametrize("standby_starts", ["before", "after"])
def test_a_standby_on_another_host_takes_over_after_sigkill(  # type: ignore[no-untyped-def]
    spawn, pg_url: str, tmp_path: Path, standby_starts: str
) -> None:
    # A lease of five minutes: the standby serving within the two-minute hang detector below shows that it took
    # over when the killed owner's connection closed, well within the lease time, not at the lease's expiry.
    common = ("--store", pg_url, "--lease-seconds", "300")
    owner = spawn(*common, "--cells", "line-*", "--instance-name", "host-a", data_dir=tmp_path / "a" / "data")

    def start_standby():  # type: ignore[no-untyped-def]
        # An overlapping pattern, its own folder: nothing shared with the owner but the database.
        return spawn(*common, "--cells", "*", "--standby", "--instance-name", "host-b",
                     data_dir=tmp_path / "b" / "data", until_log=WAITING if standby_starts == "before" else None,
                     limit=120.0)  # fmt: skip

    senders = Senders("line-1").start(owner.url)
    senders.wait_for(5, "the owner's first learns")
    if standby_starts == "before":
        standby = start_standby()  # returns once it waits for the lease
        try:
            httpx.get(f"{standby.url}/readyz", timeout=1.0)
            raise AssertionError("the standby answered while the owner held the lease")
        except httpx.HTTPError:
            pass
    senders.wait_for(len(senders.acked) + 3, "more learns")
    time.sleep(random.Random(7).uniform(0.0, 0.4))
    owner.kill()
    killed = time.monotonic()
    senders.stop()
    if standby_starts == "after":
        standby = start_standby()  # returns once it serves
        served_at = time.monotonic()
    else:
        served_at = _ready(standby.url, limit=120.0)
    print(f"hand-over after SIGKILL, standby started {standby_starts}: {served_at - killed:.2f} s (lease 300 s)")
    assert not senders.errors, senders.errors
    state, logged = _replayed(pg_url, "line-1")
    missing = sorted(set(senders.acked) - logged)
    assert not missing, f"acknowledged learns missing after the hand-over: {missing}"
    served = _served(standby.url, "line-1")
    assert served["n_events"] == len(logged) and same_state(served, state)
    with standby.client() as c:
        r = c.post("/observe", json={"cell": "line-1", "objects": _scene(10_000)})
        assert r.status_code == 200 and r.json()["served_by"] == "host-b"
        assert c.get("/cells/line-1").json()["observations"] == len(logged) + 1


def test_a_database_restart_during_learning(spawn, pg_url: str, postgres: PostgresServer) -> None:  # type: ignore[no-untyped-def]
    s = spawn("--store", pg_url, "--lease-seconds", "60", "--checkpoint-every", "5")
    senders = Senders("k").start(s.url)
    try:
        senders.wait_for(6, "learns before the restart")
        postgres.stop("fast")
        deadline = time.monotonic() + 60
        while "store_unavailable" not in senders.codes:
            assert time.monotonic() < deadline, "no learn was refused while the database was down"
            time.sleep(0.02)
        # A read that needs the database is refused the same way, not answered 500.
        exported = httpx.get(f"{s.url}/cells/k/export", timeout=30)
        assert exported.status_code == 503 and exported.json()["error"] == "store_unavailable", exported.text
        before = len(senders.acked)
        postgres.start()
        senders.wait_for(before + 6, "learns after the database came back")
    finally:
        senders.stop()
        if not postgres.data.joinpath("postmaster.pid").exists():
            postgres.start()
    assert not senders.errors, senders.errors
    assert set(senders.codes) == {"store_unavailable"}
    state, logged = _replayed(pg_url, "k")
    missing = sorted(set(senders.acked) - logged)
    assert not missing, f"acknowledged learns missing after the database restart: {missing}"
    served = _served(s.url, "k")
    # A commit whose answer was lost with the connection may be in the log although its client got a 503: the
    # service reloads such a cell before its next learn, so memory and log agree either way.
    assert served["n_events"] == len(logged) and same_state(served, state)


def test_a_waiting_standby_outlives_a_database_restart(  # type: ignore[no-untyped-def]
    spawn, pg_url: str, postgres: PostgresServer, tmp_path: Path
) -> None:
    common = ("--store", pg_url, "--lease-seconds", "300", "--cells", "line-*")
    owner = spawn(*common, "--instance-name", "host-a", data_dir=tmp_path / "a" / "data")
    with owner.client() as c:
        assert c.post("/observe", json={"cell": "line-1", "objects": _scene(1)}).status_code == 200
    standby = spawn(*common, "--standby", "--instance-name", "host-b", data_dir=tmp_path / "b" / "data",
                    until_log=WAITING, limit=120.0)  # fmt: skip
    try:
        postgres.stop("fast")
        deadline = time.monotonic() + 120
        while "standby: cannot reach the store" not in standby.log():
            assert time.monotonic() < deadline and standby.proc.poll() is None, standby.log()
            time.sleep(0.05)
    finally:
        postgres.start()
    # Back, the owner renews over a new connection (its lease is tied to this run of the server again) and learns.
    deadline = time.monotonic() + 120
    while postgres.psql("SELECT count(*) FROM leases WHERE locked_on = pg_postmaster_start_time()",
                        pg_url.rsplit("/", 1)[1]) != "1":  # fmt: skip
        assert time.monotonic() < deadline, "the owner never renewed its lease after the restart"
        time.sleep(0.1)
    with owner.client() as c:
        deadline = time.monotonic() + 120
        while (r := c.post("/observe", json={"cell": "line-1", "objects": _scene(2)})).status_code != 200:
            assert r.status_code == 503 and time.monotonic() < deadline, r.text
            time.sleep(0.1)
    assert standby.proc.poll() is None, standby.log()
    owner.kill()
    _ready(standby.url, limit=120.0)  # the lease has 5 minutes left: the killed owner's closed connection ended it
    with standby.client() as c:
        assert c.get("/cells/line-1").json()["observations"] == 2
        r = c.post("/observe", json={"cell": "line-1", "objects": _scene(3)})
        assert r.status_code == 200 and r.json()["served_by"] == "host-b"
