"""One process at a time owns a data folder: a second server, ``replay`` and the store are refused with one line."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from service.store import SQLiteStore, StoreError

from .conftest import SCENES, Spawner, free_port, memory_of


def _artgrid(*args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ARTGRID_")}
    env["ARTGRID_ZENOH_ENABLED"] = "false"
    return subprocess.run(
        [sys.executable, "-m", "client.cli", *args], env=env, capture_output=True, text=True, timeout=60
    )


def test_a_second_server_replay_and_the_store_are_refused_while_one_serves(spawn: Spawner, tmp_path: Path) -> None:
    data = tmp_path / "data"
    first = spawn(data_dir=data)
    with first.client() as c:
        assert c.post("/observe", json={"cell": "k", "objects": SCENES["arch"]}).status_code == 200
        before = memory_of(c, "k")

    second = _artgrid("serve", "--port", str(free_port()), "--data-dir", str(data), "--log-level", "warning")
    assert second.returncode == 4  # cannot run here: the folder is held
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and "in use by process" in lines[0] and str(data) in lines[0], second.stderr

    replayed = _artgrid("replay", "k", "--data-dir", str(data))
    assert replayed.returncode == 4
    assert len(replayed.stderr.strip().splitlines()) == 1 and "in use" in replayed.stderr, replayed.stderr

    with pytest.raises(StoreError, match="in use by process"):
        SQLiteStore(data)

    with first.client() as c:  # the serving process is untouched by the refusals
        assert memory_of(c, "k") == before
    first.kill()  # SIGKILL: the kernel drops the lock, the stale lock file must not block a restart
    again = spawn(data_dir=data)
    with again.client() as c:
        assert c.get("/cells/k").json()["observations"] == 1
    again.stop()
    assert _artgrid("replay", "k", "--data-dir", str(data)).returncode == 0

