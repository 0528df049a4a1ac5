"""What the checkpoint tests share: scenes by seed, a store filled with them, a network replayed from a log."""

from __future__ import annotations

import io
import zipfile

from service.artgrid import ARTgrid, ARTgridConfig
from service.core.replay import replay
from service.perception import Catalog, random_scene
from service.store import LogRow, Store

CATALOG = Catalog.default()


def objects_of(seed: int) -> tuple[tuple[int, float, float, float, float], ...]:
    """A random scene's objects as the log stores them: (type, x, y, rotation, scale)."""
    return tuple((o.type, o.x, o.y, o.rotation, o.scale) for o in random_scene(seed, 3 + seed % 3))


def replayed(store: Store, cell: str, upto: int | None = None) -> ARTgrid:
    """A fresh network that learned the cell's log (rows up to id ``upto``)."""
    net = ARTgrid(ARTgridConfig())
    replay(net, [r for r in store.log(cell) if upto is None or r.id <= upto], CATALOG)
    return net


def members(blob: bytes) -> set[int]:
    """The compression methods of an archive's members."""
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        return {info.compress_type for info in zf.infolist()}


def lz4_framed(blob: bytes) -> bool:
    """Whether an archive is a checkpoint as they are now written: stored members, every array an LZ4 frame."""
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        infos = zf.infolist()
    arrays = [i for i in infos if i.filename != "__meta__.npy"]
    return bool(arrays) and all(i.compress_type == zipfile.ZIP_STORED for i in infos) and all(
        i.filename.endswith(".npy.lz4") for i in arrays)


def fill(store: Store, cell: str, n: int) -> tuple[ARTgrid, list[int]]:
    """Create ``cell`` and log ``n`` learning events; returns the network that learned them and their row ids."""
    store.create_cell(cell, ARTgridConfig().to_dict())
    net = ARTgrid(ARTgridConfig())
    ids = []
    for seed in range(n):
        replay(net, [LogRow(0, cell, 0.0, "t", "learn", objects_of(seed), None)], CATALOG)
        ids.append(store.append(cell, objects_of(seed), None, source="t", events=seed + 1))
    return net, ids
