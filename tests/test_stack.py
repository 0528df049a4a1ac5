"""The deployed topology on one machine, every piece a real process: a Zenoh router, the service in client mode,
the simulated arm and the bridge (as docker/compose.yaml wires them). A teacher demonstrates over REST, a shifted
copy is recognized, a build order goes to the bridge over Zenoh, and one subscriber on ``artgrid/**`` at the router
sees the whole conversation: the observation, the results, the build order and the arm's events."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from servers import CellStack

from client import ARTgridClient
from schemas import BuildEvent, BuildOrder

ARCH = [("beam", 100.0, 110.0, 0.0), ("cube", 90.0, 90.0, 0.0), ("cube", 110.0, 90.0, 0.0)]
#: Loose parts in the supply area, in workspace units (the arm is loaded with the same ones).
PARTS = [("beam", 20.0, 180.0, 30.0), ("cube", 170.0, 20.0, 10.0), ("cube", 170.0, 180.0, 5.0)]
TYPE_IDS = {"cube": 100, "beam": 101}


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[CellStack]:
    parts = [{"type": TYPE_IDS[t], "x": x, "y": y, "rz": r} for t, x, y, r in PARTS]
    s = CellStack(tmp_path, parts, cell="*")
    try:
        yield s
    finally:
        s.stop()


def test_teach_recognize_build_over_the_router(stack: CellStack) -> None:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([stack.router]))
    seen: list[str] = []
    events: list[BuildEvent] = []
    finished = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        seen.append(key)
        if key.endswith("/arm/events"):
            event = BuildEvent.model_validate_json(sample.payload.to_bytes())
            events.append(event)
            if event.kind in ("done", "aborted", "failed"):
                finished.set()

    with zenoh.open(config) as session:
        session.declare_subscriber("artgrid/**", on_sample)
        with ARTgridClient(stack.service.url, retries=0) as art:
            taught = art.demonstrate([ARCH[:1], ARCH[:2], ARCH], cell="stack-1")
            shifted = [(t, x + 20, y + 10, r + 4) for t, x, y, r in ARCH]
            # A new subscription takes a moment to reach the service through the router; recognizing changes
            # nothing, so repeat it until its result shows up here.
            for _ in range(80):
                seen_reply = art.recognize(shifted, cell="stack-1")
                if finished.wait(0.25) or "artgrid/stack-1/result" in seen:
                    break
        assert seen_reply.recognized and seen_reply.ga2.category == taught.ga2.category
        # A robot's camera node would put its observations straight on the bus.
        results = seen.count("artgrid/stack-1/result")
        objects = [{"type": t, "x": x, "y": y, "rotation": r} for t, x, y, r in shifted]
        session.put("artgrid/stack-1/observe", json.dumps({"mode": "recognize", "objects": objects}))
        for _ in range(200):
            if seen.count("artgrid/stack-1/result") > results:
                break
            finished.wait(0.05)
        assert "artgrid/stack-1/observe" in seen and seen.count("artgrid/stack-1/result") > results
        assert [s.type for s in seen_reply.assembly_sequence] == [101, 100, 100]  # the order demonstrated
        order = BuildOrder(
            cell="stack-1", order_id="stack-build", category=seen_reply.ga2.category,
            assembly_sequence=seen_reply.assembly_sequence,
            parts=[{"type": t, "x": x, "y": y, "rotation": r} for t, x, y, r in PARTS],  # type: ignore[misc]
            origin=(100.0, 100.0),
        )
        session.put("artgrid/stack-1/build", order.model_dump_json())
        assert finished.wait(90), f"no end of build; events: {[e.kind for e in events]}"

    assert events[-1].kind == "done", events[-1]
    assert [e.step for e in events if e.kind == "step_done"] == [1, 2, 3]
    assert "artgrid/stack-1/result" in seen and "artgrid/stack-1/build" in seen
    assert "artgrid/stack-1/arm/events" in seen
    # The arm's world now holds the three parts where the structure should stand, not in the supply area.
    world = json.loads(stack.world.read_text())
    assert len(world["parts"]) == 3 and not any(p["held"] for p in world["parts"])
