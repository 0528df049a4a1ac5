"""Checkpoints: compressed, written after the learning events they cover, and never of a memory the log forgot.

The hub writes a cell's checkpoint in the background once its events are committed and answered; the store keeps
it only while the log row it covers is still the cell's (``Store.offer_checkpoint``). Checked here on real SQLite
files and a real PostgreSQL server: what a checkpoint holds, what survives a reset, import or delete that comes
between a learn and its checkpoint, a full disk.
"""

from __future__ import annotations

import asyncio
import threading
from pathlib import Path

import pytest

import schemas
from service.artgrid import ARTgrid, ARTgridConfig
from service.core import CellHub
from service.core.replay import load, same_state
from service.settings import Settings
from service.store import LogRow, SQLiteStore, Store, decode, encode, open_store

from .checkpoint_kit import CATALOG, fill, lz4_framed, objects_of, replayed


def _observation(cell: str, seed: int) -> schemas.Observation:
    objects = [{"type": t, "x": x, "y": y, "rotation": r} for t, x, y, r, _ in objects_of(seed)]
    return schemas.Observation(cell=cell, mode="learn", objects=objects)  # type: ignore[arg-type]


@pytest.fixture(params=["sqlite", "postgresql"])
def store(request: pytest.FixtureRequest, tmp_path: Path) -> Store:
    if request.param == "sqlite":
        s: Store = SQLiteStore(tmp_path / "store")
    else:
        s = open_store(request.getfixturevalue("pg_url"))
    request.addfinalizer(s.close)
    return s


# -- the hub writes them after the learns -----------------------------------------------------------------------


def test_a_background_checkpoint_loads_to_the_memory_of_a_full_replay(tmp_path: Path) -> None:
    async def scenario() -> None:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False, checkpoint_every=3))
        await hub.start()
        try:
            for seed in range(7):
                await hub.observe(_observation("c", seed))
            await asyncio.gather(*hub._checkpointers)
            store = hub._store
            assert store is not None
            cp = store.checkpoint("c")
            # Of the front copy when the background write took it: at the 3rd event or later.
            assert cp is not None and 3 <= cp.events <= 7
            assert lz4_framed(cp.state)
            ids = [r.id for r in store.log("c")]
            assert cp.event_id == ids[cp.events - 1]
            stored = ARTgrid.from_state(decode(cp.state).state)
            assert same_state(stored.state_dict(), replayed(store, "c", upto=cp.event_id).state_dict())
            loaded, events, last = load(store, "c", ARTgridConfig().to_dict(), CATALOG)
            assert (events, last) == (7, ids[-1])
            assert same_state(loaded.state_dict(), replayed(store, "c").state_dict())
        finally:
            await hub.close()
        reader = SQLiteStore(tmp_path, reader=True)
        try:
            cp = reader.checkpoint("c")  # the clean stop checkpointed the 7th event too
            assert cp is not None and cp.events == 7 and lz4_framed(cp.state)
            stored = ARTgrid.from_state(decode(cp.state).state)
            assert same_state(stored.state_dict(), replayed(reader, "c").state_dict())
        finally:
            reader.close()

    asyncio.run(scenario())


def _held(store: Store) -> tuple[threading.Event, threading.Event, list[bool]]:
    """Hold the store's next checkpoint offers until ``go`` is set (``waiting`` says one waits); their answers
    are collected. The real store writes them: only the moment is chosen."""
    waiting, go, answers = threading.Event(), threading.Event(), []
    offer = store.offer_checkpoint

    def held(cell: str, event_id: int, events: int, state: bytes) -> bool:
        waiting.set()
        assert go.wait(60)
        answers.append(offer(cell, event_id, events, state))
        return answers[-1]

    store.offer_checkpoint = held  # type: ignore[method-assign]
    return waiting, go, answers


async def _until(event: threading.Event) -> None:
    assert await asyncio.to_thread(event.wait, 60)


@pytest.mark.parametrize("change", ["reset", "import", "delete"])
def test_a_change_between_a_learn_and_its_checkpoint_never_brings_the_old_memory_back(
    tmp_path: Path, change: str
) -> None:
    async def scenario() -> None:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False, checkpoint_every=3))
        await hub.start()
        try:
            await hub.observe(_observation("other", 50))
            snapshot = await hub.export_cell("other")
            store = hub._store
            assert store is not None
            waiting, go, answers = _held(store)
            for seed in range(3):
                await hub.observe(_observation("c", seed))  # the 3rd is answered with its checkpoint still due
            await _until(waiting)  # its state is taken and encoded; the write waits
            if change == "reset":
                await hub.reset_cell("c")
            elif change == "import":
                await hub.import_cell("c", snapshot, replace=True)
            else:
                await hub.delete_cell("c")
            go.set()
            await asyncio.gather(*hub._checkpointers)
            assert answers == [False]
            cp = store.checkpoint("c")
            if change == "import":
                assert cp is not None and cp.events == 1  # the imported memory's own checkpoint
            else:
                assert cp is None
            await hub.observe(_observation("c", 60))
            live = await hub.categories("c")
        finally:
            await hub.close()
        again = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False))
        await again.start()
        try:
            assert (await again.cell("c")).observations == (2 if change == "import" else 1)
            assert await again.categories("c") == live
            assert again._store is not None
            loaded, _, _ = load(again._store, "c", ARTgridConfig().to_dict(), CATALOG)
            assert same_state(loaded.state_dict(), replayed(again._store, "c").state_dict())
        finally:
            await again.close()

    asyncio.run(scenario())


def test_a_full_disk_defers_the_background_checkpoint_and_the_learns_go_on(tmp_path: Path) -> None:
    async def scenario() -> None:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False, checkpoint_every=2))
        await hub.start()
        try:
            store = hub._store
            assert isinstance(store, SQLiteStore)
            waiting, go, answers = _held(store)
            for seed in range(2):
                await hub.observe(_observation("c", seed))
            await _until(waiting)
            pages = store._db.execute("PRAGMA page_count").fetchone()[0]
            store._db.execute(f"PRAGMA max_page_count={pages}")  # the file cannot grow: a full disk
            go.set()
            await asyncio.gather(*hub._checkpointers)
            assert answers == [] and store.checkpoint("c") is None
            cell = hub._cells["c"]
            assert cell.checkpoint_deferred == 2
            store._db.execute("PRAGMA max_page_count=1073741823")
            for seed in range(2, 4):  # the next try comes --checkpoint-every events later
                await hub.observe(_observation("c", seed))
            await asyncio.gather(*hub._checkpointers)
            cp = store.checkpoint("c")
            assert cp is not None and cp.events == 4 and answers == [True]
            assert cell.checkpoint_deferred == 0
        finally:
            await hub.close()

    asyncio.run(scenario())


# -- the store's check -------------------------------------------------------------------------------------------


def test_the_store_keeps_a_checkpoint_only_while_its_row_is_the_cells(store: Store) -> None:
    net, ids = fill(store, "a", 4)
    blob = encode(net.state_dict(), compress=1)
    assert not store.offer_checkpoint("a", ids[3], 3, blob)  # the wrong count of events
    assert not store.offer_checkpoint("b", ids[3], 4, blob)  # another cell's row
    assert store.checkpoint("a") is None
    assert store.offer_checkpoint("a", ids[3], 4, blob)
    assert not store.offer_checkpoint("a", ids[1], 2, b"older")  # never back to an earlier row
    cp = store.checkpoint("a")
    assert cp is not None and (cp.event_id, cp.events, cp.state) == (ids[3], 4, blob)

    store.reset_cell("a")
    assert not store.offer_checkpoint("a", ids[3], 4, blob) and store.checkpoint("a") is None
    _, again = fill(store, "a", 4)  # the same count of events, new rows
    assert not store.offer_checkpoint("a", ids[3], 4, blob) and store.checkpoint("a") is None
    last = store.replace_cell("a", ARTgridConfig().to_dict(), [LogRow(0, "", 1.0, "import", "learn",
                                                                      objects_of(0), None)], b"imported")
    assert not store.offer_checkpoint("a", again[3], 4, blob)
    cp = store.checkpoint("a")
    assert cp is not None and (cp.event_id, cp.state) == (last, b"imported")
    store.delete_cell("a")
    fill(store, "a", 1)
    assert not store.offer_checkpoint("a", last, 1, blob) and store.checkpoint("a") is None
