"""The service runs on uvloop's event loop (a dependency on Linux), and the benches time their in-process hub on
the same kind of loop as the server they compare it with."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

import httpx
import pytest
from servers import ServiceProcess

from service.api.server import EVENT_LOOP, run_on_service_loop

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/<pid>/maps")


def test_the_served_process_runs_uvloop(tmp_path: Path) -> None:
    assert EVENT_LOOP == "uvloop"
    with ServiceProcess(tmp_path / "data", tmp_path / "service.log").running() as svc:
        assert svc.process is not None
        r = httpx.post(f"{svc.url}/observe", json={"cell": "c", "mode": "recognize",
                                                    "objects": [{"type": "cube", "x": 100, "y": 100}]})
        assert r.status_code == 404 and r.json()["error"] == "cell_not_found", r.text  # served: nobody taught "c"
        maps = Path(f"/proc/{svc.process.pid}/maps").read_text()
    # uvicorn loads the loop's compiled module only when it runs on it.
    assert any("uvloop" in line and line.rstrip().endswith(".so") for line in maps.splitlines())


def test_the_benches_hub_runs_on_the_servers_loop() -> None:
    async def loop_module() -> str:
        return type(asyncio.get_running_loop()).__module__

    assert run_on_service_loop(loop_module()).startswith(EVENT_LOOP)
