"""Recognize worker processes (``--recognize-workers``): answers equal the in-process network's, a recognition
after an acknowledged learn sees it, a reset memory is seen as reset, and a dead worker costs no answer."""

from __future__ import annotations

import asyncio
import os
import signal
from pathlib import Path

import schemas
from service.core import CellHub
from service.core.replay import grid_for, net_objects
from service.perception import Catalog, SceneObject
from service.settings import Settings

CELL = "workers"


def _scene(k: int) -> list[dict[str, float | str]]:
    # Each k a structure of its own (a new category), all within the workspace.
    return [
        {"type": "cube", "x": 60.0 + 9 * k, "y": 80.0, "rotation": 0.0},
        {"type": "beam", "x": 100.0, "y": 60.0 + 7 * k, "rotation": 90.0},
        {"type": "prism", "x": 140.0 - 5 * k, "y": 120.0, "rotation": 0.0},
    ]


def _obs(k: int, mode: str) -> schemas.Observation:
    return schemas.Observation.model_validate({"cell": CELL, "mode": mode, "objects": _scene(k)})


def _in_process(hub: CellHub, k: int) -> tuple[int | None, int | None, float, float]:
    catalog = Catalog.default()
    net = hub._cells[CELL].front
    scene = [SceneObject(catalog.resolve(str(o["type"])), float(o["x"]), float(o["y"]), float(o["rotation"]))
             for o in _scene(k)]
    r = net.recognize(grid_for(scene, net.config.shape, catalog), net_objects(scene))
    return r.ga1.category, r.ga2.category, float(r.ga1.resonance), float(r.ga2.resonance)


def _outcome(reply: schemas.ObserveReply) -> tuple[int | None, int | None, float, float]:
    return reply.ga1.category, reply.ga2.category, reply.ga1.resonance, reply.ga2.resonance


def test_workers_answer_as_the_process_and_follow_every_commit(tmp_path: Path) -> None:
    async def scenario() -> None:
        for k in range(3):  # a memory on disk before the workers start: they load it
            hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False))
            await hub.start()
            await hub.observe(_obs(k, "learn"))
            await hub.close()
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False, recognize_workers=2))
        await hub.start()
        try:
            readers = hub._readers
            assert readers is not None
            for k in range(3):
                got = await hub.observe(_obs(k, "recognize"))
                assert got.recognized
                assert _outcome(got) == _in_process(hub, k)
            # Whole replies, a worker's against the hub's own process, field for field (a miss included).
            for k in (0, 1, 2, 9):
                by_worker = await hub.observe(_obs(k, "recognize"))
                hub._readers = None
                try:
                    here = await hub.observe(_obs(k, "recognize"))
                finally:
                    hub._readers = readers
                assert by_worker.model_dump() == here.model_dump()
            assert readers.failures == 0
            # Learn one more structure, then recognize it at once, from several workers: every answer sees it.
            learned = await hub.observe(_obs(5, "learn"))
            assert learned.ga2.created
            seen = await asyncio.gather(*(hub.observe(_obs(5, "recognize")) for _ in range(4)))
            assert all(r.recognized and r.ga2.category == learned.ga2.category for r in seen)
            assert _outcome(seen[0]) == _in_process(hub, 5)
            assert readers.failures == 0
            # A reset memory is seen as reset (a new generation, whatever the workers held).
            await hub.reset_cell(CELL)
            after = await hub.observe(_obs(5, "recognize"))
            assert not after.recognized and after.ga2.category is None
            again = await hub.observe(_obs(5, "learn"))
            assert (await hub.observe(_obs(5, "recognize"))).ga2.category == again.ga2.category
            assert readers.failures == 0
            # A worker that dies costs no answer: the hub answers in process, then fresh workers serve.
            pids = readers.pids()
            assert len(pids) == 2
            for pid in pids:
                os.kill(pid, signal.SIGKILL)
            await asyncio.sleep(0.5)
            reply = await hub.observe(_obs(5, "recognize"))
            assert reply.ga2.category == again.ga2.category
            assert readers.failures >= 1
            await readers.wait_ready()
            assert len(readers.pids()) == 2 and not set(readers.pids()) & set(pids)
            failures = readers.failures
            replies = await asyncio.gather(*(hub.observe(_obs(5, "recognize")) for _ in range(4)))
            assert all(r.ga2.category == again.ga2.category for r in replies)
            assert readers.failures == failures
        finally:
            await hub.close()

    asyncio.run(scenario())
