"""The transport-free core in process: listeners, recent replies, errors, and the cells' independence."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

import schemas
from service.core import BadInput, CategoryNotFound, CellExists, CellHub, CellNotFound, NotReady, ServiceError
from service.settings import Settings

ARCH = [
    schemas.ObjectPose(type="cube", x=80.0, y=110.0),
    schemas.ObjectPose(type="cube", x=120.0, y=110.0),
    schemas.ObjectPose(type="beam", x=100.0, y=90.0),
]


def test_listeners_recent_and_errors(tmp_path: Path) -> None:
    async def scenario() -> None:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False, cells=["c*"]))
        with pytest.raises(NotReady):
            await hub.cells()
        await hub.start()
        got: list[schemas.ObserveReply] = []

        def broken(reply: schemas.ObserveReply) -> None:
            raise RuntimeError("listener bug")

        remove = hub.add_listener(got.append)
        hub.add_listener(broken)  # its exception is logged, never propagated
        try:
            learned = await hub.observe(schemas.Observation(cell="c1", objects=ARCH, sequence=[2, 0, 1]), source="test")
            rec = await hub.observe(schemas.Observation(cell="c1", mode="recognize", objects=ARCH))
            assert [r.mode for r in got] == ["learn", "recognize"] and got[0] == learned
            assert [r.mode for r in hub.recent("c1")] == ["recognize", "learn"]
            assert hub.recent("c1", limit=1) == [rec]
            remove()
            await hub.observe(schemas.Observation(cell="c2", objects=ARCH))
            assert len(got) == 2
            # Cells are independent memories.
            assert (await hub.cell("c2")).observations == 1 and (await hub.cell("c1")).observations == 1
            assert [s.mto_index for s in rec.assembly_sequence] == [2, 0, 1]
            with pytest.raises(CellNotFound, match="not served by instance"):
                await hub.observe(schemas.Observation(cell="other", objects=ARCH))
            with pytest.raises(CellNotFound):
                hub.recent("c9")
            with pytest.raises(CategoryNotFound):
                await hub.category("c1", 77)
            with pytest.raises(CellExists):
                await hub.create_cell("c1", schemas.CellConfig())
            with pytest.raises(BadInput, match="cone"):
                await hub.observe(schemas.Observation(cell="c1", objects=[schemas.ObjectPose(type="cone", x=1, y=1)]))
            with pytest.raises(BadInput, match="bad cell name"):
                await hub.cell("../x")
        finally:
            await hub.close()

    asyncio.run(scenario())


def test_cancelled_learn_still_commits_consistently(tmp_path: Path) -> None:
    async def scenario() -> tuple[int, int]:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False))
        await hub.start()
        try:
            task = asyncio.ensure_future(hub.observe(schemas.Observation(cell="c", objects=ARCH)))
            await asyncio.sleep(0)
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task
            # The shielded learn finishes on its own; memory and log agree.
            for _ in range(200):
                info = await hub.cell("c") if "c" in {i.name for i in await hub.cells()} else None
                if info is not None and info.observations == 1:
                    break
                await asyncio.sleep(0.01)
            assert info is not None
            return info.observations, info.ga2_categories
        finally:
            await hub.close()

    assert asyncio.run(scenario()) == (1, 1)

    async def reload() -> int:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False))
        await hub.start()
        try:
            return (await hub.cell("c")).observations
        finally:
            await hub.close()

    assert asyncio.run(reload()) == 1


def test_full_disk_is_a_clear_error_and_memory_stays_with_the_store(tmp_path: Path) -> None:
    async def scenario() -> None:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False, checkpoint_every=2))
        await hub.start()
        try:
            await hub.observe(schemas.Observation(cell="c", objects=ARCH))
            store = hub._store
            assert store is not None
            pages = store._db.execute("PRAGMA page_count").fetchone()[0]
            store._db.execute(f"PRAGMA max_page_count={pages}")  # the file cannot grow: a full disk
            # A log row longer than a page (it needs a new overflow page): neither it nor the checkpoint due with
            # it fits, so nothing is committed, not even the row alone.
            moved = [schemas.ObjectPose(type="cube", x=10.0 + 12 * (i % 15), y=10.0 + 12 * (i // 15))
                     for i in range(150)]
            with pytest.raises(ServiceError, match="disk is full") as caught:
                await hub.observe(schemas.Observation(cell="c", objects=moved))
            assert (caught.value.status, caught.value.code) == (503, "store_unavailable")
            assert (await hub.cell("c")).observations == 1
            store._db.execute("PRAGMA max_page_count=1073741823")
            await hub.observe(schemas.Observation(cell="c", objects=moved))
            live = await hub.categories("c")
        finally:
            await hub.close()
        again = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False))
        await again.start()
        try:
            assert (await again.cell("c")).observations == 2
            assert await again.categories("c") == live
        finally:
            await again.close()

    asyncio.run(scenario())


def test_reset_queued_behind_a_delete_answers_cell_not_found(tmp_path: Path) -> None:
    async def scenario() -> None:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False))
        await hub.start()
        try:
            await hub.observe(schemas.Observation(cell="c", objects=ARCH))
            deleted, reset = await asyncio.gather(hub.delete_cell("c"), hub.reset_cell("c"), return_exceptions=True)
            assert deleted is None and isinstance(reset, CellNotFound)
            assert await hub.cells() == []
        finally:
            await hub.close()

    asyncio.run(scenario())


def test_a_checkpoint_refused_at_shutdown_still_closes_the_store_and_loses_nothing(tmp_path: Path) -> None:
    async def scenario() -> None:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False))
        await hub.start()
        await hub.observe(schemas.Observation(cell="c", objects=ARCH))
        store = hub._store
        assert store is not None
        pages = store._db.execute("PRAGMA page_count").fetchone()[0]
        store._db.execute(f"PRAGMA max_page_count={pages}")  # the file cannot grow: a full disk
        await hub.close()
        assert hub._store is None
        again = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False))
        await again.start()
        try:
            assert (await again.cell("c")).observations == 1  # the log has it all
        finally:
            await again.close()

    asyncio.run(scenario())


def test_exports_racing_resets_are_always_importable(tmp_path: Path) -> None:
    """An export taken while the cell is reset holds a log that matches its memory (before or after the reset)."""

    async def scenario() -> None:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False))
        await hub.start()
        try:
            for round_ in range(6):
                for k in range(3):
                    moved = [o.model_copy(update={"x": o.x + k}) for o in ARCH]
                    await hub.observe(schemas.Observation(cell="race", objects=moved))
                snapshot, _ = await asyncio.gather(hub.export_cell("race"), hub.reset_cell("race"))
                info = await hub.import_cell(f"copy-{round_}", snapshot)
                assert info.observations in (0, 3)
        finally:
            await hub.close()

    asyncio.run(scenario())
