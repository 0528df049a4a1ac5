"""The database lease holds where the Zenoh network cannot see: two routers that are not connected, one instance
behind each, one PostgreSQL store; the second instance is refused the cells by the lease."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from servers import Router, ServiceProcess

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
