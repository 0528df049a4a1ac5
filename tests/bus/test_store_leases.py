"""The database lease holds where the Zenoh network cannot see: two routers that are not connected, one instance
behind each, one PostgreSQL store; the second instance is refused the cells by the lease."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from servers import Router, ServiceProcess, free_port

SCENE = [
    {"type": "beam", "x": 100.0, "y": 110.0, "rotation": 0.0},
    {"type": "cube", "x": 90.0, "y": 90.0, "rotation": 0.0},
]


@pytest.fixture
def two_routers() -> Iterator[tuple[Router, Router]]:
    first = Router()
    try:
        second = Router()
        try:
            yield first, second
        finally:
            second.stop()
    finally:
        first.stop()


def test_a_split_zenoh_network_cannot_give_one_cell_two_writers(
    two_routers: tuple[Router, Router], pg_url: str, tmp_path: Path
) -> None:
    left, right = two_routers
    owner = ServiceProcess(
        data_dir=tmp_path / "a", log=tmp_path / "a.log", zenoh_router=left.endpoint,
        extra_args=("--store", pg_url, "--cells", "line1-*", "--instance-name", "host-a", "--lease-seconds", "3"),
    )
    with owner.running():
        r = httpx.post(f"{owner.url}/observe", json={"cell": "line1-a", "objects": SCENE}, timeout=30)
        assert r.status_code == 200 and r.json()["served_by"] == "host-a"
        # Behind the other router nobody announces line1-*: Zenoh alone would let this instance start.
        intruder = ServiceProcess(
            data_dir=tmp_path / "b", log=tmp_path / "b.log", zenoh_router=right.endpoint,
            extra_args=("--store", pg_url, "--cells", "line1-a", "--instance-name", "host-b"),
        )
        intruder.start()
        assert intruder.process is not None
        code = intruder.process.wait(timeout=120)
        text = intruder.log.read_text()
        assert code != 0, text
        assert "leased in the database to the instance 'host-a'" in text, text
        assert len(text.strip().splitlines()) == 1, text  # one line, no traceback
        # The owner still serves the cell, alone.
        r = httpx.post(f"{owner.url}/observe", json={"cell": "line1-a", "objects": SCENE}, timeout=30)
        assert r.status_code == 200 and r.json()["served_by"] == "host-a"
        assert httpx.get(f"{owner.url}/cells/line1-a", timeout=30).json()["observations"] == 2


def _expiry(pg_url: str, instance: str) -> float:
    """When the lease of ``instance`` expires, in seconds of the database's clock (-1: it holds none)."""
    import psycopg

    with psycopg.connect(pg_url, autocommit=True) as conn:
        row = conn.execute("SELECT extract(epoch FROM max(expires)) FROM leases WHERE instance = %s", (instance,))
        got = row.fetchone()
    return -1.0 if got is None or got[0] is None else float(got[0])


def _start_waiting(standby: ServiceProcess) -> None:
    """Start a standby and return once it waits for the lease (on fresh ports if another process took its own)."""
    for _ in range(5):
        seen = standby.log.stat().st_size if standby.log.exists() else 0
        standby.start()
        assert standby.process is not None
        deadline = time.monotonic() + 120  # a loaded machine can take long to start a Python process
        while time.monotonic() < deadline and standby.process.poll() is None:
            if "taking the cells over when that lease ends" in standby.log.read_text(errors="replace")[seen:]:
                return
            time.sleep(0.05)
        said = standby.log.read_text(errors="replace")[seen:]
        if standby.process.poll() is None or f"port {standby.port} on 127.0.0.1 is in use" not in said:
            raise AssertionError(f"the standby did not wait for the lease: {said}")
        standby.port = free_port()
    raise AssertionError("the standby never found a free port")


def test_a_standby_behind_the_other_router_waits_while_the_owner_lives(
    two_routers: tuple[Router, Router], pg_url: str, tmp_path: Path
) -> None:
    left, right = two_routers
    lease = ("--lease-seconds", "10")  # renewed every 3.3 s: a loaded machine cannot let it lapse
    owner = ServiceProcess(
        data_dir=tmp_path / "a", log=tmp_path / "a.log", zenoh_router=left.endpoint,
        extra_args=("--store", pg_url, "--cells", "line1-*", "--instance-name", "host-a", *lease),
    )  # fmt: skip
    with owner.running():
        r = httpx.post(f"{owner.url}/observe", json={"cell": "line1-a", "objects": SCENE}, timeout=30)
        assert r.status_code == 200
        standby = ServiceProcess(
            data_dir=tmp_path / "b", log=tmp_path / "b.log", zenoh_router=right.endpoint,
            extra_args=("--store", pg_url, "--cells", "line1-*", "--instance-name", "host-b", "--standby", *lease),
        )  # fmt: skip
        _start_waiting(standby)
        try:
            assert standby.process is not None
            # Wait until the owner's lease has outlived the expiry it had when the standby began to wait, by a whole
            # lease time: renewed all along, it is never the standby's, though no Zenoh token of the owner reaches it.
            first = _expiry(pg_url, "host-a")
            assert first > 0
            deadline = time.monotonic() + 120
            while _expiry(pg_url, "host-a") < first + 10:
                assert time.monotonic() < deadline, "the owner's lease was not renewed"
                assert standby.process.poll() is None, standby.log.read_text()
                time.sleep(0.2)
            with pytest.raises(httpx.HTTPError):
                httpx.get(f"{standby.url}/readyz", timeout=1.0)
            r = httpx.post(f"{owner.url}/observe", json={"cell": "line1-a", "objects": SCENE}, timeout=30)
            assert r.status_code == 200 and r.json()["served_by"] == "host-a"
            assert _expiry(pg_url, "host-b") == -1.0
        finally:
            standby.stop()
