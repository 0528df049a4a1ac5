"""One bad row stops one cell, not the service: the cell answers 503 naming the row, every other cell serves."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
from pathlib import Path

from .conftest import SCENES, Spawner, memory_of

BAD_ROWS = {
    "bad-json": "[[100, 90.0, 90.0",
    "bad-nan": "[[100, NaN, 90.0, 0.0, 1.0]]",
    "bad-scale": "[[100, 90.0, 90.0, 0.0, 0.0]]",
    "bad-x": "[[100, 1e300, 90.0, 0.0, 1.0]]",
    "bad-type": "[[999, 90.0, 90.0, 0.0, 1.0]]",
}


def _store_check(data: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ARTGRID_")}
    return subprocess.run([sys.executable, "-m", "client.cli", "store", "check", "--data-dir", str(data)],
                          capture_output=True, text=True, timeout=120, env=env)


def test_a_bad_row_quarantines_its_cell_only(spawn: Spawner, tmp_path: Path) -> None:
    data = tmp_path / "data"
    s = spawn(data_dir=data)
    names = ["good", *BAD_ROWS, "ahead", "bad-config"]
    with s.client() as c:
        for name in names:
            for scene in ("arch", "tower"):
                assert c.post("/observe", json={"cell": name, "objects": SCENES[scene]}).status_code == 200
        good = memory_of(c, "good")
    assert s.stop() in (0, -15)  # a clean stop checkpoints every cell: the bad rows come after the checkpoints

    db = sqlite3.connect(data / "artgrid.sqlite3")
    with db:
        ids = {}
        for name, objects in BAD_ROWS.items():
            cur = db.execute("INSERT INTO observations (cell, ts, source, mode, objects, sequence) "
                             "VALUES (?, 0, 'test', 'learn', ?, NULL)", (name, objects))
            ids[name] = cur.lastrowid
        db.execute("UPDATE checkpoints SET event_id = event_id + 1000 WHERE cell = 'ahead'")
        db.execute("UPDATE cells SET config = ? WHERE name = 'bad-config'", ('{"shape": [100000, 100000]}',))
    db.close()

    s = spawn(data_dir=data)  # on a bad row the whole server used to refuse to start
    with s.client() as c:
        assert memory_of(c, "good") == good
        assert c.post("/observe", json={"cell": "good", "objects": SCENES["row"]}).status_code == 200
        for name in names[1:]:
            for r in (c.get(f"/cells/{name}"), c.post("/observe", json={"cell": name, "objects": SCENES["arch"]}),
                      c.get(f"/cells/{name}/export")):
                assert r.status_code == 503 and r.json()["error"] == "cell_quarantined", (name, r.text)
        for name, row_id in ids.items():
            assert f"log row {row_id}" in c.get(f"/cells/{name}").json()["message"], name
        assert "checkpoint includes log row" in c.get("/cells/ahead").json()["message"]
        assert "max-grid-side" in c.get("/cells/bad-config").json()["message"]
        held = _store_check(data)
        assert held.returncode == 4 and "in use" in held.stderr, held.stderr
        # The remedy: delete it (or import a good snapshot over it).
        assert c.delete("/cells/bad-type").status_code == 204
        assert c.get("/cells/bad-type").status_code == 404
    assert "Traceback" not in s.log()
    s.stop()

    checked = _store_check(data)
    assert checked.returncode == 1, checked.stdout + checked.stderr
    lines = {line.split(":", 1)[0]: line for line in checked.stdout.splitlines()}
    assert lines["good"].startswith("good: ok")
    for name in names[1:]:
        if name != "bad-type":
            assert "QUARANTINED" in lines[name], checked.stdout
    assert f"log row {ids['bad-json']}" in lines["bad-json"]
