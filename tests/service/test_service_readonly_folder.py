"""A data folder or memory file the server may not write is reported as what it is, and nothing is lost.

The folder is made read-only for real: its mode bits where they count, else (as root, who ignores them) the
immutable attribute, so SQLite cannot create its journal files beside the memory file.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from .conftest import free_port, memory_of, start_server

CUBE = {"type": "cube", "x": 100.0, "y": 100.0}


def _can_create_in(folder: Path) -> bool:
    probe = folder / ".probe"
    try:
        probe.write_bytes(b"")
    except OSError:
        return False
    probe.unlink()
    return True


@contextmanager
def _read_only(path: Path) -> Iterator[None]:
    """``path`` (a folder or a file) cannot be written while inside."""
    mode = path.stat().st_mode
    path.chmod(0o555 if path.is_dir() else 0o444)
    immutable = False
    try:
        # Root ignores mode bits; the immutable attribute stops it.
        if _can_create_in(path) if path.is_dir() else os.geteuid() == 0:
            made = subprocess.run(["chattr", "+i", str(path)], capture_output=True, text=True)
            if made.returncode != 0:
                pytest.skip(f"cannot make {path} read-only here: {made.stderr.strip()}")
            immutable = True
        yield
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(path)], check=True)
        path.chmod(mode)


def _serve(data: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "client.cli", "serve", "--no-zenoh", "--port", str(free_port()),
         "--data-dir", str(data)],
        capture_output=True, text=True, timeout=120,
    )


def test_a_read_only_data_folder_is_reported_as_read_only(tmp_path: Path) -> None:
    data = tmp_path / "data"
    server = start_server(data)
    try:
        with server.client() as c:
            assert c.post("/observe", json={"cell": "k", "objects": [CUBE]}).status_code == 200
            before = memory_of(c, "k")
    finally:
        assert server.stop() == 0
    cases = ((data, f"the data folder {data} is read-only"), (data / "artgrid.sqlite3", "cannot be written"))
    for target, words in cases:
        with _read_only(target):
            r = _serve(data)
        assert r.returncode == 4, r.stderr  # the data folder is unusable: cannot run here
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0], r.stderr
        assert "not an ARTgrid memory file" not in r.stderr and "move it away" not in r.stderr, r.stderr
    # Nothing was lost: writable again, the memory is the one learned.
    again = start_server(data)
    try:
        with again.client() as c:
            assert memory_of(c, "k") == before
    finally:
        again.stop()
