"""Every path that turns stored rows into a memory checks each row first and names the one it cannot use.

Loading at start, a standby following the log and ``artgrid replay`` all go through ``service.core.replay``; a row
out of the bounds of an observation raises ``Unloadable`` naming its id, wherever it is met.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from service.artgrid import ARTgrid, ARTgridConfig
from service.core.replay import Unloadable, follow, load, replay, same_state
from service.perception import Catalog, random_scene
from service.store import LogRow, SQLiteStore, encode

BAD = {
    "x far off the table": (100, 1e300, 90.0, 0.0, 1.0),
    "scale zero": (100, 90.0, 90.0, 0.0, 0.0),
    "unknown type": (999, 90.0, 90.0, 0.0, 1.0),
    "rotation beyond bounds": (100, 90.0, 90.0, 1e9, 1.0),
}


def _objects(seed: int) -> tuple[tuple[int, float, float, float, float], ...]:
    return tuple((o.type, o.x, o.y, o.rotation, o.scale) for o in random_scene(seed, 3))


def _filled(tmp_path: Path, n: int = 4) -> tuple[SQLiteStore, ARTgrid]:
    store = SQLiteStore(tmp_path)
    config = ARTgridConfig()
    store.create_cell("c", config.to_dict())
    net = ARTgrid(config)
    for seed in range(n):
        replay(net, [LogRow(0, "c", 0.0, "t", "learn", _objects(seed), None)], Catalog.default())
        blob = encode(net.state_dict()) if seed == 1 else None
        store.append("c", _objects(seed), None, source="t", events=seed + 1, checkpoint=blob)
    return store, net


def test_a_good_log_loads_exactly_its_replay(tmp_path: Path) -> None:
    store, net = _filled(tmp_path)
    try:
        loaded, events, last = load(store, "c", dict(store.cells())["c"], Catalog.default())
        assert (events, last) == (4, store.last_id("c"))
        assert same_state(loaded.state_dict(), net.state_dict())
    finally:
        store.close()


@pytest.mark.parametrize("bad", sorted(BAD))
def test_load_follow_and_replay_name_the_bad_row(tmp_path: Path, bad: str) -> None:
    store, _ = _filled(tmp_path)
    try:
        config = dict(store.cells())["c"]
        known = follow(store, "c", config, Catalog.default(), None)  # a standby's warm copy, up to date
        row_id = store.append("c", [BAD[bad]], None, source="t", events=5)
        with pytest.raises(Unloadable, match=f"log row {row_id}"):
            load(store, "c", config, Catalog.default())
        with pytest.raises(Unloadable, match=f"log row {row_id}"):
            follow(store, "c", config, Catalog.default(), known)  # following the tail meets the row too
        with pytest.raises(Unloadable, match=f"log row {row_id}"):
            replay(ARTgrid(ARTgridConfig()), store.log("c"), Catalog.default())  # as `artgrid replay` reads it
    finally:
        store.close()


def test_a_grid_over_the_limit_is_named(tmp_path: Path) -> None:
    store, _ = _filled(tmp_path, n=1)
    try:
        with pytest.raises(Unloadable, match="max-grid-side 64"):
            load(store, "c", dict(store.cells())["c"], Catalog.default(), max_grid_side=64)
    finally:
        store.close()
