"""Build orders planned by a real ``artgrid serve``: REST and Zenoh, publication for the bridge, progress back.

The bridge is played here by a raw Zenoh session (it receives the order and publishes events by hand); the end
to end test with the real bridge and simulated arm is in tests/robot_bridge. Expected poses are worked out by
hand from the structure taught.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import httpx
import pytest
import zenoh

if TYPE_CHECKING:
    from tests.bus.conftest import Kit, Service

# The arch: a beam under two cubes. Its centroid is (100, 96.67); taught with this assembly order.
ARCH = [
    {"type": "beam", "x": 100.0, "y": 110.0, "rotation": 0.0},
    {"type": "cube", "x": 90.0, "y": 90.0, "rotation": 0.0},
    {"type": "cube", "x": 110.0, "y": 90.0, "rotation": 0.0},
]
PARTS = [
    {"type": "cube", "x": 20.0, "y": 20.0, "rotation": 10.0},
    {"type": "prism", "x": 60.0, "y": 20.0, "rotation": 0.0},
    {"type": "beam", "x": 20.0, "y": 180.0, "rotation": 30.0},
    {"type": "cube", "x": 180.0, "y": 180.0, "rotation": 0.0},
    {"type": "cube", "x": 180.0, "y": 20.0, "rotation": 45.0},
]


def learn(api: httpx.Client, cell: str, objects: list[dict[str, Any]], sequence: list[int] | None) -> dict[str, Any]:
    body: dict[str, Any] = {"cell": cell, "mode": "learn", "objects": objects}
    if sequence is not None:
        body["sequence"] = sequence
    r = api.post("/observe", json=body)
    assert r.status_code == 200, r.text
    reply: dict[str, Any] = r.json()
    return reply


@pytest.fixture
def api(service: Service) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=service.url, timeout=30.0) as client:
        yield client


@pytest.fixture
def arch_cell(api: httpx.Client, request: pytest.FixtureRequest) -> tuple[str, int]:
    cell = "b-" + request.node.name.removeprefix("test_")[:40].replace("_", "-")
    reply = learn(api, cell, ARCH, [0, 1, 2])
    return cell, int(reply["ga2"]["category"])


def send_when_bridged(api: httpx.Client, cell: str, body: dict[str, Any], kit: Kit) -> httpx.Response:
    """POST a build order, again while the service answers 503 ``no_bridge``, and return the first other answer.

    A liveliness token declared by the test reaches the service a moment later; until then the service rightly
    refuses the order, and a refused order sends nothing, so asking again is safe.
    """
    replies: list[httpx.Response] = []

    def answered() -> bool:
        replies.append(api.post(f"/cells/{cell}/build", json=body))
        return not (replies[-1].status_code == 503 and replies[-1].json()["error"] == "no_bridge")

    kit.wait_for(answered, 30, f"the service to see a bridge of cell {cell}")
    return replies[-1]


def memory(api: httpx.Client, cell: str) -> tuple[Any, Any]:
    return api.get(f"/cells/{cell}/categories").json(), api.get(f"/cells/{cell}").json()["observations"]


class Collector:
    """Samples of one key expression, received on Zenoh's threads."""

    def __init__(self, session: zenoh.Session, keyexpr: str) -> None:
        self.samples: list[tuple[str, bytes, str | None]] = []
        self._lock = threading.Lock()

        def on_sample(s: zenoh.Sample) -> None:
            with self._lock:
                att = s.attachment
                self.samples.append((str(s.key_expr), s.payload.to_bytes(), att.to_string() if att else None))

        self.sub = session.declare_subscriber(keyexpr, on_sample)

    def wait(self, kit: Kit, n: int = 1) -> list[tuple[str, bytes, str | None]]:
        kit.wait_for(lambda: len(self.samples) >= n, 30, f"{n} samples")
        with self._lock:
            return list(self.samples)


def test_rest_plans_the_order_from_the_stored_sequence(api: httpx.Client, arch_cell: tuple[str, int]) -> None:
    cell, ga2 = arch_cell
    r = api.post(
        f"/cells/{cell}/build",
        json={"category": ga2, "parts": PARTS, "origin": {"x": 60, "y": 140}, "publish": False, "order_id": "p-1"},
    )
    assert r.status_code == 200, r.text
    order = r.json()
    assert order["order_id"] == "p-1" and order["cell"] == cell and order["category"] == ga2
    assert [s["type"] for s in order["assembly_sequence"]] == [101, 100, 100]
    # the arch's centroid (100, 96.67) goes to (60, 140): every pose moves by (-40, +43.33)
    targets = [(round(p["x"], 2), round(p["y"], 2), p["rotation"]) for p in order["plan"]]
    assert targets == [(60.0, 153.33, 0.0), (50.0, 133.33, 0.0), (70.0, 133.33, 0.0)]
    # only the parts used, in step order: the beam, then the cube nearest each cube target (travel is least)
    assert [p["part"] for p in order["plan"]] == [0, 1, 2]
    used = [(p["type"], p["x"], p["y"]) for p in order["parts"]]
    assert used == [(101, 20.0, 180.0), (100, 20.0, 20.0), (100, 180.0, 180.0)] or used == [
        (101, 20.0, 180.0), (100, 180.0, 180.0), (100, 20.0, 20.0)
    ]  # fmt: skip
    assert api.get(f"/cells/{cell}/builds/p-1").json()["error"] == "build_not_found"  # nothing was sent


def test_an_origin_turns_the_structure(api: httpx.Client, arch_cell: tuple[str, int]) -> None:
    cell, ga2 = arch_cell
    r = api.post(
        f"/cells/{cell}/build",
        json={"category": ga2, "parts": PARTS, "origin": {"x": 100, "y": 100, "rotation": 90}, "publish": False},
    )
    assert r.status_code == 200, r.text
    plan = r.json()["plan"]
    # +90 (counter-clockwise as seen, y down): the beam, 13.33 below the centre, ends 13.33 right of it
    assert (round(plan[0]["x"], 2), round(plan[0]["y"], 2), plan[0]["rotation"]) == (113.33, 100.0, 90.0)
    assert (round(plan[1]["x"], 2), round(plan[1]["y"], 2)) == (93.33, 110.0)


def test_a_scene_is_recognized_and_built_where_it_stands(api: httpx.Client, arch_cell: tuple[str, int]) -> None:
    cell, ga2 = arch_cell
    moved = [{**o, "x": o["x"] - 40, "y": o["y"] + 50} for o in ARCH]
    before = memory(api, cell)
    r = api.post(f"/cells/{cell}/build", json={"objects": moved, "parts": PARTS, "publish": False})
    assert r.status_code == 200, r.text
    order = r.json()
    assert order["category"] == ga2
    placed = [(round(p["x"], 2), round(p["y"], 2)) for p in order["plan"]]
    assert placed == [(60.0, 160.0), (50.0, 140.0), (70.0, 140.0)]
    assert memory(api, cell) == before


def test_refusals_name_the_problem_and_leave_memory_alone(api: httpx.Client, arch_cell: tuple[str, int]) -> None:
    cell, ga2 = arch_cell
    plain = learn(api, cell, [{"type": "cylinder", "x": 60, "y": 60}, {"type": "prism", "x": 150, "y": 150}], None)
    no_seq = int(plain["ga2"]["category"])
    before = memory(api, cell)

    def refused(body: dict[str, Any], status: int, code: str) -> str:
        r = api.post(f"/cells/{cell}/build", json=body)
        assert (r.status_code, r.json()["error"]) == (status, code), r.text
        message: str = r.json()["message"]
        return message

    assert "no category 999" in refused({"category": 999, "parts": PARTS}, 422, "unknown_category")
    assert "Ga1" in refused({"category": int(plain["ga1"]["category"]), "parts": PARTS}, 422, "unknown_category")
    stranger = [{"type": "beam", "x": 30, "y": 30, "rotation": 90}, {"type": "beam", "x": 170, "y": 170}]
    assert "not recognized" in refused({"objects": stranger, "parts": PARTS}, 422, "unknown_category")
    refused({"category": no_seq, "parts": PARTS}, 422, "no_sequence")
    short = refused({"category": ga2, "parts": PARTS[:3]}, 422, "parts_missing")
    assert short == "not enough loose parts: cube (100): 2 needed, 1 given"
    both = refused({"category": ga2, "parts": []}, 422, "parts_missing")
    assert "beam (101): 1 needed, 0 given" in both and "cube (100): 2 needed, 0 given" in both
    far = refused({"category": ga2, "parts": PARTS, "origin": {"x": 195, "y": 100}}, 422, "out_of_workspace")
    assert "step 1 (beam)" in far and "step 3 (cube)" in far and "step 2" not in far and "0..200 x 0..200" in far
    refused({"category": ga2, "objects": ARCH, "parts": PARTS}, 422, "bad_input")
    refused({"category": ga2, "parts": [{"type": "sphere", "x": 1, "y": 1}]}, 422, "bad_input")
    assert api.post("/cells/no-such-cell/build", json={"category": 1, "parts": PARTS}).json()["error"] == (
        "cell_not_found"
    )
    assert memory(api, cell) == before


def test_without_a_bridge_nothing_is_sent(
    api: httpx.Client, raw: zenoh.Session, kit: Kit, arch_cell: tuple[str, int]
) -> None:
    cell, ga2 = arch_cell
    orders = Collector(raw, f"artgrid/{cell}/build")
    errors = Collector(raw, f"artgrid/{cell}/error")
    r = api.post(f"/cells/{cell}/build", json={"category": ga2, "parts": PARTS, "order_id": "lost-1"})
    assert (r.status_code, r.json()["error"]) == (503, "no_bridge"), r.text
    assert f"artgrid bridge --cell {cell}" in r.json()["message"]
    raw.put(f"artgrid/{cell}/build/request", json.dumps({"category": ga2, "parts": PARTS}), attachment="id=q")
    assert json.loads(errors.wait(kit)[0][1])["error"] == "no_bridge"
    # a bridge for every cell serves this one; a bridge for another cell does not
    other = raw.liveliness().declare_token("artgrid/@bridges/another-cell/x")
    anywhere = raw.liveliness().declare_token("artgrid/@bridges/*/y")
    order = {"category": ga2, "parts": PARTS}
    assert send_when_bridged(api, cell, order, kit).status_code == 200
    # `other` was declared before `anywhere` on this session, so the service knows it by now: once the
    # wildcard's end reaches the service, the other cell's bridge alone is left, and the order is refused
    anywhere.undeclare()
    sent, refused = 1, []

    def refused_again() -> bool:
        r = api.post(f"/cells/{cell}/build", json=order)
        if r.status_code == 200:  # the wildcard's end is still on its way
            nonlocal sent
            sent += 1
            return False
        refused.append(r)
        return True

    kit.wait_for(refused_again, 30, "the wildcard bridge's end to reach the service")
    assert (refused[0].status_code, refused[0].json()["error"]) == (503, "no_bridge"), refused[0].text
    other.undeclare()
    assert api.get(f"/cells/{cell}/builds/lost-1").status_code == 404
    assert len(orders.wait(kit, sent)) == sent
    orders.sub.undeclare()
    errors.sub.undeclare()


def test_a_sent_order_reaches_the_bridge_key_and_its_events_come_back(
    service: Service, api: httpx.Client, raw: zenoh.Session, kit: Kit, arch_cell: tuple[str, int]
) -> None:
    cell, ga2 = arch_cell
    token = raw.liveliness().declare_token(f"artgrid/@bridges/{cell}/test")
    orders = Collector(raw, f"artgrid/{cell}/build")
    stream: list[str] = []

    def follow() -> None:
        with httpx.stream("GET", f"{service.url}/events", timeout=30.0) as r:
            for line in r.iter_lines():
                stream.append(line)
                if '"state":"done"' in line:
                    return

    reader = threading.Thread(target=follow, daemon=True)
    reader.start()
    time.sleep(0.5)  # let the stream subscribe before the order is sent; the assertions below wait for data
    r = send_when_bridged(api, cell, {"category": ga2, "parts": PARTS, "order_id": "o-1"}, kit)
    assert r.status_code == 200, r.text
    key, payload, _ = orders.wait(kit)[0]
    assert key == f"artgrid/{cell}/build" and json.loads(payload) == r.json()
    assert api.get(f"/cells/{cell}/builds/o-1").json()["state"] == "sent"
    for kind, step in (("accepted", None), ("step_done", 1), ("step_done", 2)):
        event = {"order_id": "o-1", "cell": cell, "kind": kind, "step": step, "of": 3}
        raw.put(f"artgrid/{cell}/arm/events", json.dumps(event))
    kit.wait_for(lambda: api.get(f"/cells/{cell}/builds/o-1").json()["steps_done"] == 2, 30, "two steps done")
    status = api.get(f"/cells/{cell}/builds/o-1").json()
    assert status["state"] == "running" and status["of"] == 3 and len(status["events"]) == 3
    raw.put(f"artgrid/{cell}/arm/events", json.dumps({"order_id": "o-1", "cell": cell, "kind": "done"}))
    kit.wait_for(lambda: api.get(f"/cells/{cell}/builds/o-1").json()["state"] == "done", 30, "done")
    assert api.get(f"/cells/{cell}/builds/o-1").json()["steps_done"] == 3
    reader.join(30)
    builds = [json.loads(line[5:]) for line in stream if line.startswith("data:") and '"order_id"' in line]
    assert builds[0]["state"] == "sent" and builds[-1]["state"] == "done"
    # an event of another cell's key, or of an order never planned, changes nothing
    raw.put(f"artgrid/{cell}/arm/events", json.dumps({"order_id": "o-1", "cell": "elsewhere", "kind": "failed"}))
    raw.put(f"artgrid/{cell}/arm/events", json.dumps({"order_id": "o-2", "cell": cell, "kind": "failed"}))
    assert api.get(f"/cells/{cell}/builds/o-2").status_code == 404
    orders.sub.undeclare()
    token.undeclare()


def test_zenoh_plan_get_and_build_request_put(
    raw: zenoh.Session, kit: Kit, api: httpx.Client, arch_cell: tuple[str, int]
) -> None:
    cell, ga2 = arch_cell
    token = raw.liveliness().declare_token(f"artgrid/@bridges/{cell}/test")
    orders = Collector(raw, f"artgrid/{cell}/build")
    errors = Collector(raw, f"artgrid/{cell}/error")
    # a first order over REST, once the service sees the bridge, so the put below cannot race the token
    assert send_when_bridged(api, cell, {"category": ga2, "parts": PARTS, "order_id": "z-0"}, kit).status_code == 200
    replies = list(raw.get(f"artgrid/{cell}/plan", payload=json.dumps({"category": ga2, "parts": PARTS}), timeout=30))
    assert len(replies) == 1 and replies[0].ok is not None
    planned = json.loads(replies[0].ok.payload.to_bytes())
    assert planned["category"] == ga2 and len(planned["plan"]) == 3
    bad = list(raw.get(f"artgrid/{cell}/plan", payload=json.dumps({"category": ga2, "parts": PARTS[:1]}), timeout=30))
    assert bad[0].err is not None and json.loads(bad[0].err.payload.to_bytes())["error"] == "parts_missing"

    raw.put(f"artgrid/{cell}/build/request", json.dumps({"category": ga2, "parts": PARTS, "order_id": "z-1"}))
    assert [json.loads(payload)["order_id"] for _, payload, _ in orders.wait(kit, 2)] == ["z-0", "z-1"]
    assert api.get(f"/cells/{cell}/builds/z-1").json()["state"] == "sent"
    raw.put(f"artgrid/{cell}/build/request", json.dumps({"category": 999, "parts": PARTS}), attachment="id=r-9")
    _, body, attachment = errors.wait(kit)[0]
    assert json.loads(body)["error"] == "unknown_category" and attachment == "id=r-9"
    assert len(orders.samples) == 2
    orders.sub.undeclare()
    errors.sub.undeclare()
    token.undeclare()
