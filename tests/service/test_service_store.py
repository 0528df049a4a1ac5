"""The SQLite store, the state archive and ``artgrid replay`` on a real data folder."""

from __future__ import annotations

import io
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from service.artgrid import ARTgrid, ARTgridConfig
from service.core.replay import replay
from service.perception import Catalog, random_scene
from service.store import LogRow, SnapshotError, SQLiteStore, StoreError, StoreUnavailableError, decode, encode


def _fill(store: SQLiteStore, cell: str, n: int, checkpoint_every: int = 0) -> ARTgrid:
    net = ARTgrid(ARTgridConfig())
    store.create_cell(cell, net.config.to_dict())
    for seed in range(n):
        objs = [(o.type, o.x, o.y, o.rotation, o.scale) for o in random_scene(seed, 3)]
        row = LogRow(0, cell, 0.0, "test", "learn", tuple(objs), (2, 0, 1))
        replay(net, [row], Catalog.default())
        blob = encode(net.state_dict()) if checkpoint_every and (seed + 1) % checkpoint_every == 0 else None
        store.append(cell, objs, (2, 0, 1), source="test", events=seed + 1, checkpoint=blob)
    return net


def test_store_is_wal_with_full_sync_and_keeps_the_log(tmp_path: Path) -> None:
    store = SQLiteStore(tmp_path)
    try:
        assert store.create_cell("a", {"x": 1}) and not store.create_cell("a", {"x": 2})
        net = _fill(store, "a", 5, checkpoint_every=2)
        rows = list(store.log("a"))
        assert [r.sequence for r in rows] == [(2, 0, 1)] * 5 and len(list(store.log("a"))) == 5
        cp = store.checkpoint("a")
        assert cp is not None and cp.events == 4 and cp.event_id == rows[3].id
        # Checkpoint + the tail of the log == the live network.
        again = ARTgrid.from_state(decode(cp.state).state)
        replay(again, store.log("a", after=cp.event_id), Catalog.default())
        assert np.array_equal(again.state_dict()["ga2.weights"], net.state_dict()["ga2.weights"])
        store.reset_cell("a")
        assert list(store.log("a")) == [] and store.checkpoint("a") is None and dict(store.cells()) == {"a": {"x": 1}}
    finally:
        store.close()
    db = sqlite3.connect(tmp_path / "artgrid.sqlite3")
    try:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    finally:
        db.close()
    store = SQLiteStore(tmp_path)
    try:
        assert store._db.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    finally:
        store.close()


def test_archive_round_trip_and_refusals() -> None:
    state = {"w": np.arange(6, dtype=np.float32).reshape(2, 3), "a/b.c": np.zeros(0, np.int64), "n": 3, "s": [None]}
    snap = decode(encode(state, {"cell": "x"}, compress=True))
    assert snap.extra == {"cell": "x"} and snap.state["n"] == 3 and snap.state["s"] == [None]
    assert np.array_equal(snap.state["w"], state["w"]) and snap.state["w"].dtype == np.float32
    assert "a/b.c" in snap.state
    with pytest.raises(SnapshotError, match="object array"):
        encode({"bad": np.array([{}], dtype=object)})
    buf = io.BytesIO()
    np.savez(buf, __meta__=np.array([1, 2], dtype=object))
    with pytest.raises(SnapshotError, match="unreadable"):
        decode(buf.getvalue())
    for junk, text in ((b"", "empty"), (b"PK\x03\x04 broken", "not an .npz")):
        with pytest.raises(SnapshotError, match=text):
            decode(junk)


def test_replay_command_rebuilds_with_other_parameters(tmp_path: Path) -> None:
    store = SQLiteStore(tmp_path)
    try:
        net = _fill(store, "src", 12)
    finally:
        store.close()

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "client.cli", "replay", *args, "--data-dir", str(tmp_path)],
                              capture_output=True, text=True, timeout=120)

    same = run("src", "--into", "copy")
    assert same.returncode == 0, same.stderr
    loose = run("src", "--set", "rho2=0.05", "--set", "ga1.vigilance=0.05", "--into", "loose")
    assert loose.returncode == 0, loose.stderr
    assert "12 learning events" in loose.stdout
    store = SQLiteStore(tmp_path)
    try:
        copy = ARTgrid.from_state(decode(store.checkpoint("copy").state).state)  # type: ignore[union-attr]
        loose = ARTgrid.from_state(decode(store.checkpoint("loose").state).state)  # type: ignore[union-attr]
        assert len(list(store.log("loose"))) == 12
        configs = dict(store.cells())
    finally:
        store.close()
    assert np.array_equal(copy.state_dict()["ga2.weights"], net.state_dict()["ga2.weights"])
    assert configs["loose"]["ga2"]["vigilance"] == 0.05 and configs["loose"]["ga1"]["vigilance"] == 0.05
    # Every scene of the log is different: the default vigilance gives each its own category, a very low one
    # merges them.
    assert net.n_ga1 == 12 and loose.n_ga1 < net.n_ga1 and loose.n_ga2 < net.n_ga2
    cases = ((("nope",), "no cell named", 1), (("src", "--set", "rho9=1"), "unknown config override", 2),
             (("src", "--into", "copy"), "exists already", 1), (("src", "--set", "novalue"), "KEY=VALUE", 2))
    for args, text, code in cases:
        bad = run(*args)
        assert bad.returncode == code and text in bad.stderr and len(bad.stderr.splitlines()) == 1, bad.stderr
    assert run("--help").returncode == 0


def test_disk_full_reports_the_real_error_and_changes_nothing(tmp_path: Path) -> None:
    store = SQLiteStore(tmp_path)
    try:
        store.create_cell("a", {})
        pages = store._db.execute("PRAGMA page_count").fetchone()[0]
        store._db.execute(f"PRAGMA max_page_count={pages}")  # the file cannot grow: a full disk
        with pytest.raises(StoreUnavailableError, match="full") as refused:
            store.append("a", [(1, 1.0, 2.0, 0.0, 1.0)], None, source="test", events=1, checkpoint=b"x" * 100_000)
        assert isinstance(refused.value.__cause__, sqlite3.OperationalError)
        store._db.execute("PRAGMA max_page_count=1073741823")
        assert len(list(store.log("a"))) == 0 and store.checkpoint("a") is None
        assert store.append("a", [(1, 1.0, 2.0, 0.0, 1.0)], None, source="test", events=1) > 0
    finally:
        store.close()


def test_a_failed_commit_is_rolled_back_and_the_store_stays_usable(tmp_path: Path) -> None:
    store = SQLiteStore(tmp_path)
    try:
        store.create_cell("a", {})
        # A deferred constraint is checked at COMMIT: this makes the COMMIT of a row of cell 'ghost' fail.
        store._db.execute("PRAGMA foreign_keys=ON")
        store._db.execute("CREATE TABLE guard (cell TEXT REFERENCES cells(name) DEFERRABLE INITIALLY DEFERRED)")
        store._db.execute(
            "CREATE TRIGGER guard_ghost AFTER INSERT ON observations WHEN NEW.cell = 'ghost' "
            "BEGIN INSERT INTO guard VALUES ('ghost'); END"
        )
        with pytest.raises(StoreUnavailableError) as refused:
            store.append("ghost", [(1, 1.0, 2.0, 0.0, 1.0)], None, source="test", events=1)
        assert isinstance(refused.value.__cause__, sqlite3.IntegrityError)
        assert len(list(store.log("ghost"))) == 0  # the refused row is not visible
        assert store.append("a", [(1, 1.0, 2.0, 0.0, 1.0)], None, source="test", events=1) > 0
        assert len(list(store.log("a"))) == 1
    finally:
        store.close()


def _garbage(folder: Path) -> Path:
    folder.mkdir()
    (folder / "artgrid.sqlite3").write_bytes(b"not a database " * 400)
    return folder


def _foreign(folder: Path) -> Path:
    folder.mkdir()
    db = sqlite3.connect(folder / "artgrid.sqlite3")
    try:
        db.execute("CREATE TABLE cells (id INTEGER PRIMARY KEY, label TEXT)")
        db.commit()
    finally:
        db.close()
    return folder


def test_a_corrupt_or_foreign_file_is_refused_with_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match=r"not an ARTgrid memory file.*file is not a database"):
        SQLiteStore(_garbage(tmp_path / "garbage"))
    with pytest.raises(StoreError, match=r"not an ARTgrid memory file.*table 'cells' lacks"):
        SQLiteStore(_foreign(tmp_path / "foreign"))
    for folder in ("garbage", "foreign"):
        for command in ("serve", "replay"):
            args = ["--no-zenoh", "--port", "1"] if command == "serve" else ["c"]
            r = subprocess.run([sys.executable, "-m", "client.cli", command, *args, "--data-dir",
                                str(tmp_path / folder)], capture_output=True, text=True, timeout=60)
            assert r.returncode == 4, (command, r.stderr)  # the data folder is unusable: cannot run here
            assert "not an ARTgrid memory file" in r.stderr and "Traceback" not in r.stderr, (command, r.stderr)
