"""Group commit: learning events queued behind a cell's writer (or several cells' writers) are learned in order
and committed together, each answered only after its commit, and the memory is exactly the log replayed."""

from __future__ import annotations

import asyncio
from contextlib import closing
from pathlib import Path

import pytest
from states import assert_same_network, assert_same_state

import schemas
from service.artgrid import ARTgrid, ARTgridConfig
from service.core import BadInput, CellHub
from service.core.replay import apply_row
from service.perception import Catalog
from service.settings import Settings
from service.store import Append, SQLiteStore, StoreUnavailableError

BASE = [(80.0, 110.0, "cube"), (120.0, 110.0, "cube"), (100.0, 90.0, "beam"), (100.0, 70.0, "prism")]


def _scene(k: int) -> list[schemas.ObjectPose]:
    # Variants that learn into shared categories (weights change every event) and now and then found new ones.
    return [
        schemas.ObjectPose(type=t, x=x + (k % 5 - 2) * 3.0 * (i == k % 4) + 30.0 * (k % 7 == 3),
                           y=y, rotation=float(k % 3) * 4.0)
        for i, (x, y, t) in enumerate(BASE)
    ]


def _same_memory(a: ARTgrid, b: ARTgrid) -> None:
    assert_same_state(a.state_dict(), b.state_dict())


def _replayed(store: SQLiteStore, cell: str, config: ARTgridConfig, catalog: Catalog) -> tuple[ARTgrid, list[int]]:
    net = ARTgrid(config)
    ids = []
    for row in store.log(cell):
        apply_row(net, row, catalog)
        ids.append(row.id)
    return net, ids


@pytest.mark.parametrize("cells", [1, 8])
def test_concurrent_learns_commit_in_groups_and_replay_exactly(tmp_path: Path, cells: int) -> None:
    n = 24

    async def scenario() -> tuple[dict[str, ARTgrid], list[schemas.ObserveReply], tuple[int, int]]:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False, checkpoint_every=5))
        await hub.start()
        try:
            replies = await asyncio.gather(*(
                hub.observe(schemas.Observation(cell=f"g{k % cells}", objects=_scene(k)), source="test")
                for k in range(n)
            ))
            for c in range(cells):  # the back copy, levelled with the front by copying what changed, equals it
                cell = hub._get(f"g{c}")
                await cell.settle()
                assert_same_network(cell._back.net, cell._front.net)
            return {f"g{c}": hub._get(f"g{c}").front.copy() for c in range(cells)}, list(replies), hub.commits
        finally:
            await hub.close()

    live, replies, (transactions, rows) = asyncio.run(scenario())
    assert rows == n
    assert transactions < n  # queued events shared transactions
    catalog = Catalog.default()
    with closing(SQLiteStore(tmp_path)) as store:
        for name, net in live.items():
            replayed, ids = _replayed(store, name, net.config, catalog)
            _same_memory(net, replayed)  # the log, replayed one event at a time, is the memory, array for array
            assert_same_network(net, replayed)  # and every array the search reads
            mine = [r for r in replies if r.cell == name]
            # every reply carries its own committed row, in the order of the log
            assert sorted(r.observation_id for r in mine) == ids
    # Each reply is the answer of its event at its place in the log: replaying up to it gives the same result.
    for name in live:
        with closing(SQLiteStore(tmp_path)) as store:
            rows_ = list(store.log(name))
        net = ARTgrid(live[name].config)
        by_id = {r.observation_id: r for r in replies if r.cell == name}
        for row in rows_:
            result = apply_row(net, row, catalog)
            assert by_id[row.id].ga2.category == result.ga2.category
            assert by_id[row.id].ga2.resonance == pytest.approx(result.ga2.resonance, abs=0)

    async def reload() -> dict[str, ARTgrid]:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False))
        await hub.start()
        try:
            return {name: hub._get(name).front.copy() for name in live}
        finally:
            await hub.close()

    for name, net in asyncio.run(reload()).items():  # checkpoint + log tail give the same memory
        _same_memory(live[name], net)


def test_a_refused_event_is_answered_alone_and_its_batch_goes_on(tmp_path: Path) -> None:
    # Valid objects, but their centroid lies so far off that registration moves the grid off the workspace.
    far = [schemas.ObjectPose(type="cube", x=100.0, y=100.0), schemas.ObjectPose(type="cube", x=9000.0, y=100.0)]

    async def scenario() -> list[object]:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False))
        await hub.start()
        try:
            await hub.observe(schemas.Observation(cell="r", objects=_scene(0)))
            obs = [schemas.Observation(cell="r", objects=_scene(1)), schemas.Observation(cell="r", objects=far),
                   schemas.Observation(cell="r", objects=_scene(2))]
            return list(await asyncio.gather(*(hub.observe(o) for o in obs), return_exceptions=True))
        finally:
            await hub.close()

    first, refused, last = asyncio.run(scenario())
    assert isinstance(refused, BadInput) and "registration" in str(refused)
    assert isinstance(first, schemas.ObserveReply) and isinstance(last, schemas.ObserveReply)
    assert first.observation_id is not None and last.observation_id is not None
    assert first.observation_id < last.observation_id
    with closing(SQLiteStore(tmp_path)) as store:
        assert [r.id for r in store.log("r")][1:] == [first.observation_id, last.observation_id]


def test_append_many_is_one_transaction_all_or_nothing(tmp_path: Path) -> None:
    with closing(SQLiteStore(tmp_path)) as store:
        store.create_cell("a", ARTgridConfig().to_dict())
        store.create_cell("b", ARTgridConfig().to_dict())
        obj = ((100, 10.0, 10.0, 0.0, 1.0),)
        ids = store.append_many([Append("a", obj, None, "t", 1), Append("b", obj, (0,), "t", 1),
                                 Append("a", obj, None, "t", 2, checkpoint=b"state")])
        assert ids == sorted(ids) and len(set(ids)) == 3
        assert [r.id for r in store.log("a")] == [ids[0], ids[2]]
        assert [r.sequence for r in store.log("b")] == [(0,)]
        cp = store.checkpoint("a")
        assert cp is not None and (cp.event_id, cp.events, cp.state) == (ids[2], 2, b"state")
        # A row that cannot be written (objects that are not JSON: NaN) takes the whole group back.
        with pytest.raises((StoreUnavailableError, ValueError)):
            store.append_many([Append("a", obj, None, "t", 3), Append("b", ((100, float("nan"), 0.0, 0.0, 1.0),),
                                                                       None, "t", 2)])
        assert len(list(store.log("a"))) == 2 and len(list(store.log("b"))) == 1
