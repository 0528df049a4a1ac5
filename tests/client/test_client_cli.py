"""The ``artgrid`` client commands, run as subprocesses against a real server with ``ARTGRID_URL`` set."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from client import ARTgridClient

ARTGRID = str(Path(sys.executable).with_name("artgrid"))
TOKEN = "client-test-token"
TOWER = [
    {"type": "beam", "x": 100, "y": 120},
    {"type": "cube", "x": 100, "y": 100},
    {"type": "cube", "x": 100, "y": 80},
]
ROW = [{"type": "cylinder", "x": x, "y": 100} for x in (60, 100, 140)]


def run(
    args: list[str], url: str, token: str | None = TOKEN, cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ARTGRID_")}
    env["ARTGRID_URL"] = url
    if token is not None:
        env["ARTGRID_API_TOKEN"] = token
    return subprocess.run([ARTGRID, *args], capture_output=True, text=True, env=env, timeout=120)


def assert_one_line_error(result: subprocess.CompletedProcess[str], code: int, *fragments: str) -> None:
    assert result.returncode == code, result
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0]


@pytest.fixture()
def files(tmp_path: Path, render_png: Callable[..., bytes]) -> dict[str, Path]:
    made = {
        "tower.json": json.dumps(TOWER),  # a plain object list
        "row.json": json.dumps({"objects": ROW, "sequence": [2, 1, 0]}),  # Observation-shaped
        "frame1.json": json.dumps(TOWER[:1]),
        "frame2.json": json.dumps({"objects": TOWER[:2]}),  # Frame-shaped
        "broken.json": "[{",
    }
    paths = {}
    for name, text in made.items():
        paths[name] = tmp_path / name
        paths[name].write_text(text)
    paths["tower.png"] = tmp_path / "tower.png"
    paths["tower.png"].write_bytes(render_png([("beam", 100, 120, 0), ("cube", 100, 100, 0), ("cube", 100, 80, 0)]))
    return paths


def test_learn_many_files_as_json(server: Any, cell: str, files: dict[str, Path]) -> None:
    result = run(["learn", str(files["tower.json"]), str(files["row.json"]), "--cell", cell, "--json"], server.url)
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""  # no progress bar with --json
    replies = json.loads(result.stdout)
    assert [r["mode"] for r in replies] == ["learn", "learn"]
    assert replies[0]["ga1"]["created"] and replies[1]["ga1"]["created"]
    assert [s["type"] for s in replies[1]["assembly_sequence"]] == [102, 102, 102]
    assert [s["x_obs"] for s in replies[1]["assembly_sequence"]] == pytest.approx([140, 100, 60], abs=1)
    with ARTgridClient(server.url, token=TOKEN) as art:
        assert art.cell(cell).observations == 2


def test_learn_and_recognize_tables(server: Any, cell: str, files: dict[str, Path]) -> None:
    learned = run(["learn", str(files["tower.png"]), "--cell", cell], server.url)
    assert learned.returncode == 0, learned.stderr
    assert f"cell {cell}" in learned.stdout and "new Ga1 + Ga2" in learned.stdout
    seen = run(["recognize", str(files["tower.json"]), "--cell", cell], server.url)
    assert seen.returncode == 0, seen.stderr
    assert "recognized" in seen.stdout and "not recognized" not in seen.stdout
    observed = run(["observe", str(files["row.json"]), "--cell", cell, "--mode", "recognize", "--json"], server.url)
    assert json.loads(observed.stdout)[0]["mode"] == "recognize"
    with ARTgridClient(server.url, token=TOKEN) as art:
        assert art.cell(cell).observations == 1


def test_progress_bar_on_a_terminal_stderr(server: Any, cell: str, files: dict[str, Path]) -> None:
    # rich draws the bar only on a terminal; FORCE_COLOR makes it treat the captured stderr as one.
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FORCE_COLOR", "1")
        result = run(["learn", str(files["tower.json"]), str(files["row.json"]), "--cell", cell], server.url)
    assert result.returncode == 0, result.stderr
    assert "sending" in result.stderr
    assert "2/2" in result.stderr


def test_demonstrate(server: Any, cell: str, files: dict[str, Path]) -> None:
    frames = [str(files[n]) for n in ("frame1.json", "frame2.json", "tower.json")]
    result = run(["demonstrate", *frames, "--cell", cell, "--json"], server.url)
    assert result.returncode == 0, result.stderr
    reply = json.loads(result.stdout)
    assert [s["type"] for s in reply["assembly_sequence"]] == [101, 100, 100]
    table = run(["demonstrate", *frames, "--cell", cell, "--mode", "recognize"], server.url)
    assert table.returncode == 0 and "assembly sequence" in table.stdout


def test_categories_cells_export_import_delete(server: Any, cell: str, files: dict[str, Path], tmp_path: Path) -> None:
    learned = run(["learn", str(files["tower.json"]), str(files["row.json"]), "--cell", cell, "--json"], server.url)
    assert learned.returncode == 0, learned.stderr

    tree = json.loads(run(["categories", "--cell", cell, "--json"], server.url).stdout)
    assert (tree["ga1_count"], tree["ga2_count"]) == (2, 2)
    drawn = run(["categories", "--cell", cell, "--tree"], server.url)
    assert drawn.returncode == 0
    assert len(re.findall(r"Ga1 \d+  count", drawn.stdout)) == 2
    assert len(re.findall(r"Ga2 \d+  count", drawn.stdout)) == 2
    table = run(["categories", "--cell", cell], server.url)
    assert table.returncode == 0 and f"cell {cell}: 2 Ga1, 2 Ga2 categories" in table.stdout

    listed = json.loads(run(["cells", "--json"], server.url).stdout)
    assert cell in {c["name"] for c in listed}
    assert cell in run(["cells"], server.url).stdout

    snapshot = tmp_path / "cell.npz"
    exported = run(["export", "--cell", cell, str(snapshot)], server.url)
    assert exported.returncode == 0 and snapshot.stat().st_size > 0
    copy = f"{cell}-copy"
    imported = json.loads(run(["import", "--cell", copy, str(snapshot), "--json"], server.url).stdout)
    assert (imported["ga1_categories"], imported["ga2_categories"]) == (2, 2)
    again = run(["import", "--cell", copy, str(snapshot)], server.url)
    assert_one_line_error(again, 1, "409", "--replace")
    assert "replace=true" not in again.stderr
    assert run(["import", "--cell", copy, str(snapshot), "--replace"], server.url).returncode == 0

    deleted = run(["delete-cell", copy], server.url)
    assert deleted.returncode == 0 and f"deleted cell {copy}" in deleted.stdout
    assert_one_line_error(run(["categories", "--cell", copy], server.url), 1, copy, "404")


def test_create_cell(server: Any, cell: str, tmp_path: Path) -> None:
    made = run(["create-cell", cell, "--config", '{"ga2": {"vigilance": 0.9}}', "--json"], server.url)
    assert made.returncode == 0, made.stderr
    info = json.loads(made.stdout)
    assert info["name"] == cell and info["config"]["ga2"]["vigilance"] == pytest.approx(0.9)
    assert_one_line_error(run(["create-cell", cell], server.url), 1, "exists", "409")
    config = tmp_path / "config.json"
    config.write_text('{"ga1": {"vigilance": 0.6}}')
    assert run(["create-cell", f"{cell}-b", "--config", str(config)], server.url).returncode == 0
    assert_one_line_error(run(["create-cell", f"{cell}-c", "--config", '{"ga1": {"vigilance": 3}}'], server.url), 1)


def test_errors_are_one_line_with_exit_codes(server: Any, cell: str, files: dict[str, Path]) -> None:
    assert_one_line_error(run(["learn", str(files["tower.json"]), "--cell", cell], server.url, token=None), 1, "401")
    assert_one_line_error(run(["learn", str(files["broken.json"])], server.url), 1, "broken.json", "invalid JSON")
    assert_one_line_error(run(["learn", "no-such-file.json"], server.url), 1, "no-such-file.json")
    # Files are checked before any is sent: the good first file was not learned either.
    bad_second = run(["learn", str(files["tower.json"]), str(files["broken.json"]), "--cell", cell], server.url)
    assert bad_second.returncode == 1
    with ARTgridClient(server.url, token=TOKEN) as art:
        assert cell not in {c.name for c in art.cells()}
    assert run(["learn"], server.url).returncode == 2
    assert run(["categories", "--no-such-option"], server.url).returncode == 2


def test_a_batch_is_checked_whole_before_the_first_is_sent(server: Any, cell: str, files: dict[str, Path],
                                                            tmp_path: Path) -> None:
    """An unknown object type (name or id) or a bad cell name in any file refuses the batch; nothing is learned."""
    bad = {
        "badtype.json": [{"type": "banana", "x": 100, "y": 100}],
        "badid.json": [{"type": 999, "x": 100, "y": 100}],
        "badcell.json": {"objects": TOWER, "cell": "no/such"},
        "badpose.json": [{"type": "cube", "x": "left", "y": 100}],
    }
    for name, value in bad.items():
        path = tmp_path / name
        path.write_text(json.dumps(value))
        refused = run(["learn", str(files["tower.json"]), str(files["row.json"]), str(path), "--cell", cell]
                      if name != "badcell.json" else ["learn", str(files["tower.json"]), str(path)], server.url)
        assert_one_line_error(refused, 1, name, "nothing was sent")
    assert "unknown object type 'banana'" in run(["learn", str(tmp_path / "badtype.json")], server.url).stderr
    assert "unknown object type 999" in run(["learn", str(tmp_path / "badid.json")], server.url).stderr
    demo = run(["demonstrate", str(files["frame1.json"]), str(tmp_path / "badtype.json"), "--cell", cell], server.url)
    assert_one_line_error(demo, 1, "frame 2", "banana")
    with ARTgridClient(server.url, token=TOKEN) as art:
        assert cell not in {c.name for c in art.cells()}
        assert "default" not in {c.name for c in art.cells()}
        assert art.object_types()["cube"] == 100


def test_unreachable_service(tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    result = run(["cells", "--timeout", "2"], f"http://127.0.0.1:{port}")
    assert_one_line_error(result, 3, "cannot connect")
