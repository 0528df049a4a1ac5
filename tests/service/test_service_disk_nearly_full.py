"""On a nearly full disk a cell whose checkpoint is due still learns when its log row fits.

The checkpoint is a shortcut for replaying the log, written after the events it covers are answered: it waits (logged
once) while the learning events commit.
The disk is real: a small tmpfs mounted for the test (root only; skipped elsewhere), filled up to a little
less room than one checkpoint needs.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from service.perception import random_scene

from .conftest import SCENES, memory_of, shifted, start_server

#: Room left on the disk: a dozen log rows fit (a row costs a few WAL pages of 4 KB); a checkpoint of the network
#: of :data:`KNOWN` scenes (about 11 KB compressed per scene: 200 x 200 float32 weights per category of either
#: level, mostly zeros) does not.
ROOM = 256 * 1024
#: Distinct scenes learned before the disk fills up.
KNOWN = 40


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """The data folder, on a disk of its own (the server's log is beside it, on the big disk)."""
    disk = tmp_path / "data"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=24m", "tmpfs", str(disk)], capture_output=True,
                             text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small disk here: {mounted.stderr.strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=True)


def _fill(disk: Path, room: int) -> Path:
    """Write a file that leaves ``room`` bytes free on ``disk``."""
    st = os.statvfs(disk)
    free = st.f_bavail * st.f_frsize
    filler = disk / "filler"
    with open(filler, "wb") as f:
        left = free - room
        while left > 0:
            chunk = min(left, 1 << 20)
            f.write(b"\0" * chunk)
            left -= chunk
    return filler


def test_a_due_checkpoint_waits_while_the_log_row_fits(small_disk: Path) -> None:
    data = small_disk
    server = start_server(data, "--checkpoint-every", "3")
    learned = 0
    try:
        with server.client() as c:
            for seed in range(KNOWN):
                scene = [{"type": o.type, "x": o.x, "y": o.y, "rotation": o.rotation} for o in random_scene(seed, 4)]
                assert c.post("/observe", json={"cell": "full", "objects": scene}).status_code == 200
                learned += 1
    finally:
        server.stop()  # a clean stop writes the last checkpoint: nothing is being written when the disk fills
    server = start_server(data, "--checkpoint-every", "3")
    try:
        with server.client() as c:
            filler = _fill(small_disk, ROOM)
            # Events 3..9: a checkpoint is due at the 3rd and tried again every 3 events; none fits.
            for k in range(7):
                r = c.post("/observe", json={"cell": "full", "objects": shifted(SCENES["row"], 0, 2 * k)})
                assert r.status_code == 200, (k, r.text)
                learned += 1
            info = c.get("/cells/full").json()
            assert info["observations"] == learned, info
            memory = memory_of(c, "full")
    finally:
        server.stop()
    log = server.log()
    deferred = [line for line in log.splitlines() if "checkpoint deferred, the disk is full" in line]
    assert len(deferred) == 1, log[-3000:]
    assert "Traceback" not in log, log[-3000:]
    # With room again, a restart brings every acknowledged event back (the log is the memory).
    filler.unlink()
    again = start_server(data)
    try:
        with again.client() as c:
            assert c.get("/cells/full").json()["observations"] == learned
            assert memory_of(c, "full") == memory
    finally:
        again.stop()
