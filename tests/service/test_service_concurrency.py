"""Recognitions during learning answer from a consistent memory: always the state after some prefix of the log."""

from __future__ import annotations

import json
import threading
from typing import Any

import httpx

from service.artgrid import ARTgrid, ARTgridConfig
from service.core import convert
from service.core.replay import apply_row, grid_for, net_objects
from service.perception import Catalog, SceneObject
from service.store import LogRow, decode

PROBE = [
    {"type": "cube", "x": 80.0, "y": 110.0},
    {"type": "cube", "x": 120.0, "y": 110.0},
    {"type": "beam", "x": 100.0, "y": 90.0},
    {"type": "prism", "x": 100.0, "y": 70.0},
]


def _variant(k: int) -> list[dict[str, Any]]:
    # Small moves of one block: the probe's categories resonate and learn, so their weights change every event.
    out = [dict(o) for o in PROBE]
    out[k % 4]["x"] = float(out[k % 4]["x"]) + (k % 3 - 1) * 2.0
    out[(k + 1) % 4]["rotation"] = float(k % 5) * 3.0
    return out


def _key(reply: dict[str, Any]) -> str:
    return json.dumps({k: reply[k] for k in ("ga1", "ga2", "ga1_candidates", "ga2_candidates", "mto")},
                      sort_keys=True)


def test_recognize_during_learning_sees_whole_events_only(server) -> None:  # type: ignore[no-untyped-def]
    url = server.url
    with httpx.Client(base_url=url, timeout=60) as c:
        assert c.post("/observe", json={"cell": "cc", "objects": PROBE}).status_code == 200
    done = threading.Event()
    seen: list[dict[str, Any]] = []
    problems: list[str] = []

    def learner() -> None:
        with httpx.Client(base_url=url, timeout=60) as c:
            for k in range(14):
                r = c.post("/observe", json={"cell": "cc", "objects": _variant(k)})
                if r.status_code != 200:
                    problems.append(r.text)
        done.set()

    def reader() -> None:
        with httpx.Client(base_url=url, timeout=60) as c:
            while not done.is_set():
                r = c.post("/observe", json={"cell": "cc", "mode": "recognize", "objects": PROBE})
                if r.status_code != 200:
                    problems.append(r.text)
                    return
                seen.append(r.json())

    threads = [threading.Thread(target=learner)] + [threading.Thread(target=reader) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=240)
    assert not problems, problems
    assert len(seen) >= 5

    snap = decode(httpx.get(f"{url}/cells/cc/export", timeout=60).content)
    catalog = Catalog.default()
    net = ARTgrid(ARTgridConfig.from_dict(snap.extra["config"]))
    scene = [SceneObject(catalog.resolve(o["type"]), o["x"], o["y"]) for o in PROBE]
    possible: set[str] = set()
    for i, row in enumerate(snap.extra["log"]):
        objs = tuple((int(t), float(x), float(y), float(r), float(s)) for t, x, y, r, s in row["objects"])
        apply_row(net, LogRow(i + 1, "cc", 0.0, "rest", "learn", objs, None), catalog)
        result = net.recognize(grid_for(scene, net.config.shape, catalog), net_objects(scene))
        reply = convert.reply_from_result(
            result, cell="cc", mode="recognize", observation_id=None, cell_created=False,
            objects=convert.seen(scene, catalog), served_by=None,
        )
        possible.add(_key(reply.model_dump(mode="json")))
    assert len(possible) > 3  # learning really changed the probe's answer along the way
    stray = [r for r in seen if _key(r) not in possible]
    assert not stray, f"{len(stray)} of {len(seen)} recognitions match no state of the memory"
