"""The PostgreSQL store against a real server: the store contract, schema versions, passwords, leases."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from pgserver import PASSWORD, PostgresServer

from service.artgrid import ARTgrid, ARTgridConfig
from service.core.replay import load, replay, same_state
from service.perception import Catalog, random_scene
from service.store import LeaseConflict, LeaseLost, LogRow, SQLiteStore, Store, StoreError, encode, open_store
from service.store.postgres import SCHEMA_VERSION, PostgresStore

OBJ = (1, 1.0, 2.0, 0.0, 1.0)


@pytest.fixture(params=["sqlite", "postgresql"])
def store(request: pytest.FixtureRequest, tmp_path: Path) -> Store:
    if request.param == "sqlite":
        s: Store = SQLiteStore(tmp_path)
    else:
        s = open_store(request.getfixturevalue("pg_url"))
    request.addfinalizer(s.close)
    return s


def test_both_stores_keep_the_same_contract(store: Store) -> None:
    assert store.cells() == []
    assert store.create_cell("a", {"k": 1}) and not store.create_cell("a", {"k": 2})
    assert store.cells() == [("a", {"k": 1})]
    ids = [store.append("a", [OBJ], [0] if i % 2 else None, source="t", events=i + 1) for i in range(5)]
    assert ids == sorted(ids) and len(set(ids)) == 5
    assert len(list(store.log("a"))) == 5 and store.last_id("a") == ids[-1] and store.checkpoint("a") is None
    oid = store.append("a", [OBJ, (2, 3.0, 4.0, 90.0, 0.5)], [1, 0], source="t", events=6, checkpoint=b"\x00state\xff")
    cp = store.checkpoint("a")
    assert cp is not None and (cp.event_id, cp.events, cp.state) == (oid, 6, b"\x00state\xff")
    rows = list(store.log("a", after=ids[2]))
    assert [r.id for r in rows] == [ids[3], ids[4], oid]
    assert rows[-1].objects == (OBJ, (2, 3.0, 4.0, 90.0, 0.5)) and rows[-1].sequence == (1, 0)
    assert rows[0].sequence == (0,) and rows[1].sequence is None and rows[0].mode == "learn"
    store.write_checkpoint("a", ids[4], 5, b"older")
    cp = store.checkpoint("a")
    assert cp is not None and (cp.event_id, cp.state) == (ids[4], b"older")
    log = [LogRow(0, "", 1.5, "import", "learn", (OBJ,), None)] * 3
    last = store.replace_cell("b", {"k": 3}, log, b"imported")
    assert len(list(store.log("b"))) == 3 and store.last_id("b") == last
    assert store.checkpoint("b") == type(cp)(last, 3, b"imported")
    store.reset_cell("a")
    assert len(list(store.log("a"))) == 0 and store.checkpoint("a") is None and dict(store.cells())["a"] == {"k": 1}
    store.delete_cell("b")
    assert [name for name, _ in store.cells()] == ["a"] and len(list(store.log("b"))) == 0


def test_a_paged_log_reads_every_row_in_order(store: Store) -> None:
    store.create_cell("big", {})
    ids = [store.append("big", [OBJ], None, source="t", events=i + 1) for i in range(1203)]
    assert [r.id for r in store.log("big")] == ids


def test_the_password_comes_from_a_file_or_libpq(postgres: PostgresServer, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    url = postgres.database()
    monkeypatch.delenv("PGPASSWORD", raising=False)
    monkeypatch.setenv("PGPASSFILE", str(tmp_path / "none"))
    with pytest.raises(StoreError, match=r"cannot use the PostgreSQL store postgresql://artgrid@.*password") as no:
        PostgresStore(url)
    assert "\n" not in str(no.value)
    secret = tmp_path / "pw"
    secret.write_text(PASSWORD + "\n")
    PostgresStore(url, password_file=secret).close()
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(StoreError, match=r"password file .* is empty"):
        PostgresStore(url, password_file=tmp_path / "empty")
    pgpass = tmp_path / "pgpass"
    pgpass.write_text(f"127.0.0.1:{postgres.port}:*:artgrid:{PASSWORD}\n")
    pgpass.chmod(0o600)
    monkeypatch.setenv("PGPASSFILE", str(pgpass))
    PostgresStore(url).close()
    monkeypatch.setenv("PGPASSWORD", PASSWORD)
    monkeypatch.setenv("PGPASSFILE", str(tmp_path / "none"))
    store = PostgresStore(postgres.url(url.rsplit("/", 1)[1], password=True))
    assert PASSWORD not in store.location and ":***@" in store.location
    store.close()


def test_schema_versions_newer_refused_older_migrated(pg_url: str, postgres: PostgresServer) -> None:
    PostgresStore(pg_url).close()
    db = pg_url.rsplit("/", 1)[1]
    assert postgres.psql("SELECT version FROM artgrid_schema", db) == str(SCHEMA_VERSION)
    postgres.psql(f"UPDATE artgrid_schema SET version = {SCHEMA_VERSION + 1}", db)
    with pytest.raises(StoreError, match=f"schema version {SCHEMA_VERSION + 1}, newer than this ARTgrid's") as newer:
        PostgresStore(pg_url)
    assert "\n" not in str(newer.value)
    # An older database: the first version had no lease table (every step after it runs).
    postgres.psql("DROP TABLE leases; UPDATE artgrid_schema SET version = 1", db)
    with pytest.raises(StoreError, match=r"older than this ARTgrid's .*'artgrid store migrate"):
        PostgresStore(pg_url)
    run = subprocess.run([sys.executable, "-m", "client.cli", "store", "migrate", "--store", pg_url],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert f"from version 1 to {SCHEMA_VERSION}" in run.stdout
    assert postgres.psql("SELECT count(*) FROM leases", db) == "0"
    store = PostgresStore(pg_url)
    store.claim("x", ["*"])
    store.close()
    again = subprocess.run([sys.executable, "-m", "client.cli", "store", "migrate", "--store", pg_url],
                           capture_output=True, text=True, timeout=60)  # fmt: skip
    assert again.returncode == 0 and "up to date" in again.stdout


def test_a_foreign_database_is_refused(pg_url: str, postgres: PostgresServer) -> None:
    postgres.psql("CREATE TABLE cells (id int)", pg_url.rsplit("/", 1)[1])
    with pytest.raises(StoreError, match="not an ARTgrid database"):
        PostgresStore(pg_url)


def test_leases_refuse_overlaps_and_let_an_expired_one_go(pg_url: str) -> None:
    a = PostgresStore(pg_url, lease_seconds=1.0)
    b = PostgresStore(pg_url, lease_seconds=1.0)
    try:
        a.claim("host-a", ["line1-*"])
        a.create_cell("line1-x", {})
        assert a.append("line1-x", [OBJ], None, source="t", events=1) > 0
        with pytest.raises(LeaseConflict, match=r"'line1-\*' leased in the database to the live instance 'host-a'"):
            b.claim("host-b", ["line1-x"])
        assert b.conflict(["line1-*"]) is not None and b.conflict(["line2-*"]) is None
        b.claim("host-b", ["line2-*"])  # no overlap: both hold leases at once
        # a stops renewing (as a killed process would) and its lease expires on the database's clock.
        a._stop.set()
        assert a._renewer is not None
        a._renewer.join()
        c = PostgresStore(pg_url, lease_seconds=1.0)
        try:
            c.claim("host-c", ["line1-*", "line3-*"], wait=30.0)  # waits for the lease to run out
            with pytest.raises(LeaseLost, match=r"'host-a'.* expired or was taken over"):
                a.append("line1-x", [OBJ], None, source="t", events=2)
            assert c.append("line1-x", [OBJ], None, source="t", events=2) > 0
            assert len(list(c.log("line1-x"))) == 2
        finally:
            c.close()
    finally:
        a.close()
        b.close()


def test_a_renewed_lease_lives_on_and_a_release_frees_it_at_once(pg_url: str) -> None:
    a = PostgresStore(pg_url, lease_seconds=0.6)
    b = PostgresStore(pg_url, lease_seconds=0.6)
    lost: list[str] = []
    try:
        a.on_lost = lost.append
        a.claim("host-a", ["*"])
        with pytest.raises(LeaseConflict):
            b.claim("host-b", ["x"], wait=1.5)  # three lease times: renewals keep a's lease alive
        a.release()
        b.claim("host-b", ["x"], wait=0.0)
        assert lost == [] and not a.lost
    finally:
        a.close()
        b.close()


def _fill(store: Store, cell: str, n: int, checkpoint_every: int, config: ARTgridConfig) -> ARTgrid:
    net = ARTgrid(config)
    store.create_cell(cell, config.to_dict())
    for seed in range(n):
        objs = tuple((o.type, o.x, o.y, o.rotation, o.scale) for o in random_scene(seed + 100 * len(cell), 3))
        replay(net, [LogRow(0, cell, 0.0, "test", "learn", objs, (2, 0, 1))], Catalog.default())
        blob = encode(net.state_dict()) if (seed + 1) % checkpoint_every == 0 else None
        store.append(cell, objs, (2, 0, 1), source="test", events=seed + 1, checkpoint=blob, ts=1000.0 + seed)
    return net


def _copy(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "client.cli", "store", "copy", *args],
                          capture_output=True, text=True, timeout=120)  # fmt: skip


def test_store_copy_moves_every_cell_and_checks_it_by_replay(pg_url: str, tmp_path: Path) -> None:
    sqlite = SQLiteStore(tmp_path / "data")
    try:
        nets = {
            "line-a": _fill(sqlite, "line-a", 9, 4, ARTgridConfig()),
            "line-b": _fill(sqlite, "line-b", 5, 100, ARTgridConfig().with_overrides({"rho2": 0.5})),
        }
        sqlite.create_cell("empty", ARTgridConfig().to_dict())
    finally:
        sqlite.close()
    done = _copy("--from", f"sqlite:{tmp_path / 'data'}", "--to", pg_url)
    assert done.returncode == 0, done.stderr
    assert "copied 3 cells (14 learning events)" in done.stdout and "each equals a replay of its log" in done.stdout
    pg = PostgresStore(pg_url)
    try:
        assert [name for name, _ in pg.cells()] == ["empty", "line-a", "line-b"]
        assert dict(pg.cells())["line-b"] == nets["line-b"].config.to_dict()
        for name, net in nets.items():
            loaded, events, _ = load(pg, name, dict(pg.cells())[name], Catalog.default())
            assert events == net.n_events and same_state(loaded.state_dict(), net.state_dict())
            assert [r.ts for r in pg.log(name)] == [1000.0 + i for i in range(net.n_events)]
    finally:
        pg.close()
    # Again: the cells exist in the target now, and nothing is overwritten.
    again = _copy("--from", f"sqlite:{tmp_path / 'data'}", "--to", pg_url)
    assert again.returncode != 0 and "has the cells ['empty', 'line-a', 'line-b'] already" in again.stderr
    # And back into a fresh SQLite folder.
    back = _copy("--from", pg_url, "--to", f"sqlite:{tmp_path / 'back'}")
    assert back.returncode == 0, back.stderr
    copied = SQLiteStore(tmp_path / "back")
    try:
        loaded, _, _ = load(copied, "line-a", dict(copied.cells())["line-a"], Catalog.default())
        assert same_state(loaded.state_dict(), nets["line-a"].state_dict())
    finally:
        copied.close()


def test_store_copy_refuses_a_source_whose_memory_is_not_its_log(pg_url: str, tmp_path: Path) -> None:
    sqlite = SQLiteStore(tmp_path / "data")
    try:
        _fill(sqlite, "bad", 4, 2, ARTgridConfig())
        other = ARTgrid(ARTgridConfig())
        sqlite.write_checkpoint("bad", sqlite.last_id("bad"), 4, encode(other.state_dict()))  # a memory that forgot
    finally:
        sqlite.close()
    done = _copy("--from", f"sqlite:{tmp_path / 'data'}", "--to", pg_url)
    assert done.returncode != 0 and "differs from a replay of its log" in done.stderr
    pg = PostgresStore(pg_url)
    try:
        assert pg.cells() == []
    finally:
        pg.close()


def test_a_followed_memory_equals_a_fresh_load_whatever_the_writer_did(store: Store) -> None:
    from service.core.replay import follow

    catalog, config = Catalog.default(), ARTgridConfig()
    _fill(store, "c", 3, 2, config)
    cfg = dict(store.cells())["c"]

    def fresh() -> dict[str, Any]:
        net, _, _ = load(store, "c", cfg, catalog)
        return net.state_dict()

    known = follow(store, "c", cfg, catalog, None)
    net_before = known.net
    for seed in range(3, 6):  # the writer appends: followed in place, row by row
        objs = tuple((o.type, o.x, o.y, o.rotation, o.scale) for o in random_scene(seed, 3))
        store.append("c", objs, None, source="t", events=seed + 1)
    known = follow(store, "c", cfg, catalog, known)
    assert known.net is net_before and known.events == 6 and same_state(known.net.state_dict(), fresh())
    # Reset and relearn as many rows: the last known row is gone, so the memory is loaded afresh.
    store.reset_cell("c")
    for seed in range(10, 16):
        objs = tuple((o.type, o.x, o.y, o.rotation, o.scale) for o in random_scene(seed, 2))
        store.append("c", objs, None, source="t", events=seed - 9)
    known = follow(store, "c", cfg, catalog, known)
    assert known.net is not net_before and known.events == 6 and same_state(known.net.state_dict(), fresh())
    # An import with another configuration replaces the rows and the configuration.
    other = ARTgridConfig().with_overrides({"rho2": 0.4})
    rows = list(store.log("c"))
    net = ARTgrid(other)
    replay(net, rows, catalog)
    store.replace_cell("c", other.to_dict(), rows, encode(net.state_dict()))
    cfg = dict(store.cells())["c"]
    known = follow(store, "c", cfg, catalog, known)
    assert known.net.config.to_dict() == other.to_dict() and same_state(known.net.state_dict(), fresh())


def test_a_group_commit_and_the_camera_on_both_stores(store: Store) -> None:
    from service.store import Append

    store.create_cell("a", {})
    store.create_cell("b", {})
    ids = store.append_many([Append("a", [OBJ], None, "t", 1), Append("b", [OBJ], (0,), "t", 1, b"cp-b"),
                             Append("a", [OBJ], None, "t", 2, b"cp-a")])  # fmt: skip
    assert ids == sorted(ids) and [r.id for r in store.log("a")] == [ids[0], ids[2]]
    assert store.checkpoint("a") == type(store.checkpoint("a"))(ids[2], 2, b"cp-a")
    assert store.checkpoint("b") is not None and store.checkpoint("b").event_id == ids[1]  # type: ignore[union-attr]
    assert store.camera("a") is None
    store.set_camera("a", b"\x00setup")
    store.set_camera("a", b"\x01setup")
    store.reset_cell("a")
    assert store.camera("a") == b"\x01setup"  # the camera is not memory: a reset keeps it
    store.delete_cell("a")
    assert store.camera("a") is None
