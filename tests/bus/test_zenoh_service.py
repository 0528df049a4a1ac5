"""The Zenoh endpoint of a real ``artgrid serve`` process, reached over loopback sessions."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from typing import Any

import httpx
import pytest
import zenoh

from client import InvalidInput, NotFound, PayloadTooLarge
from client._zenoh_client import ZenohClient
from schemas import CategoryInfo, CategoryTree, ErrorReply, ObserveReply

Service = Any  # conftest.Service, which a test module cannot import

SCENE = [
    {"type": "beam", "x": 100.0, "y": 110.0, "rotation": 0.0},
    {"type": "cube", "x": 90.0, "y": 90.0, "rotation": 0.0},
    {"type": "cube", "x": 110.0, "y": 90.0, "rotation": 0.0},
]
OTHER_SCENE = [
    {"type": "cylinder", "x": 60.0, "y": 60.0, "rotation": 0.0},
    {"type": "prism", "x": 140.0, "y": 150.0, "rotation": 30.0},
]


def wait_for(predicate: Callable[[], object], timeout: float = 30.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


class Recorder:
    """Collects the samples of one subscription (called on Zenoh's threads)."""

    def __init__(self) -> None:
        self.samples: list[tuple[str, bytes, str | None]] = []
        self._lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        attachment = sample.attachment.to_string() if sample.attachment is not None else None
        with self._lock:
            self.samples.append((str(sample.key_expr), sample.payload.to_bytes(), attachment))

    def on(self, key: str) -> list[tuple[bytes, str | None]]:
        """Samples on ``key``, without the errors of :func:`wait_subscribed`'s probes."""
        with self._lock:
            return [(p, a) for k, p, a in self.samples if k == key and a != "id=probe"]

    def count(self, key: str) -> Callable[[], int]:
        return lambda: len(self.on(key))


def subscribe(session: zenoh.Session, key: str) -> tuple[Recorder, zenoh.Subscriber[None]]:
    rec = Recorder()
    sub = session.declare_subscriber(key, rec)
    return rec, sub


def wait_subscribed(session: zenoh.Session, rec: Recorder, cell: str) -> None:
    """Declarations travel asynchronously: probe until the service's results reach this subscriber."""

    def probe() -> bool:
        for reply in session.get(f"artgrid/{cell}/categories", timeout=5):
            assert reply.ok is not None or reply.err is not None
        put(session, f"artgrid/{cell}/observe", b"probe", attachment="id=probe")
        return any(a == "id=probe" for k, _, a in rec.samples if k == f"artgrid/{cell}/error")

    wait_for(probe, 20.0, "the subscription to be in place")


def put(session: zenoh.Session, key: str, payload: bytes | str, **kw: Any) -> None:
    """A put that waits rather than drops when queues are full (the default for puts is to drop)."""
    session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK, **kw)


def get_one(session: zenoh.Session, selector: str, payload: bytes | None = None, **kw: object) -> zenoh.Reply:
    replies = list(session.get(selector, payload=payload, timeout=20, **kw))  # type: ignore[call-overload]
    assert len(replies) == 1, f"expected one reply on {selector}, got {len(replies)}"
    return replies[0]


def test_put_on_observe_publishes_the_result(service: Service, raw: zenoh.Session) -> None:
    rec, sub = subscribe(raw, "artgrid/put-cell/*")
    wait_subscribed(raw, rec, "put-cell")
    put(
        raw,
        "artgrid/put-cell/observe",
        json.dumps({"objects": SCENE}),
        encoding="application/json",
        attachment="id=first",
    )
    wait_for(rec.count("artgrid/put-cell/result"), 20.0, "a result")
    payload, attachment = rec.on("artgrid/put-cell/result")[0]
    reply = ObserveReply.model_validate_json(payload)
    assert reply.cell == "put-cell"
    assert reply.mode == "learn"
    assert reply.cell_created is True
    assert reply.observation_id is not None
    assert attachment is not None and "id=first" in attachment.split(";")
    assert "source=zenoh" in attachment.split(";")
    sub.undeclare()


def test_get_learn_recognize_and_categories(service: Service, raw: zenoh.Session) -> None:
    body = json.dumps({"objects": SCENE}).encode()
    learned = ObserveReply.model_validate_json(get_one(raw, "artgrid/get-cell/learn", body).ok.payload.to_bytes())
    assert learned.mode == "learn" and learned.ga1.created and learned.ga2.created

    ok = get_one(raw, "artgrid/get-cell/recognize", body).ok
    assert ok is not None
    seen = ObserveReply.model_validate_json(ok.payload.to_bytes())
    assert seen.mode == "recognize" and seen.observation_id is None
    assert seen.recognized is True
    assert (seen.ga1.category, seen.ga2.category) == (learned.ga1.category, learned.ga2.category)

    tree = CategoryTree.model_validate_json(get_one(raw, "artgrid/get-cell/categories").ok.payload.to_bytes())
    assert (tree.cell, tree.ga1_count, tree.ga2_count) == ("get-cell", 1, 1)
    assert tree.tree[0].children[0].id == learned.ga2.category

    one = get_one(raw, f"artgrid/get-cell/categories?id={learned.ga2.category}").ok
    assert one is not None
    info = CategoryInfo.model_validate_json(one.payload.to_bytes())
    assert info.level == 2 and info.parent == learned.ga1.category


def test_wildcard_categories_answers_every_cell(service: Service, raw: zenoh.Session) -> None:
    for cell in ("wild-a", "wild-b"):
        assert get_one(raw, f"artgrid/{cell}/learn", json.dumps({"objects": SCENE}).encode()).ok is not None
    keys = {str(r.ok.key_expr) for r in raw.get("artgrid/wild-$*/categories", timeout=20) if r.ok is not None}
    assert keys == {"artgrid/wild-a/categories", "artgrid/wild-b/categories"}


def test_subscriber_on_everything_sees_the_conversation(service: Service, raw: zenoh.Session) -> None:
    rec, sub = subscribe(raw, "artgrid/**")
    wait_subscribed(raw, rec, "talk")
    with ZenohClient(service.endpoint, timeout=20) as zc:
        zc.publish(SCENE, cell="talk", request_id="t1")
        wait_for(rec.count("artgrid/talk/result"), 20.0, "the result")
    assert rec.on("artgrid/talk/observe"), "the observation itself was not seen"
    assert ObserveReply.model_validate_json(rec.on("artgrid/talk/result")[0][0]).cell == "talk"
    sub.undeclare()
    # Arm events appear once the robot bridge publishes them; that is the bridge's own test.


def test_client_mirrors_the_rest_client(service: Service) -> None:
    with ZenohClient(service.endpoint, timeout=20) as zc:
        first = zc.learn(SCENE, cell="mirror", sequence=[1, 2, 0])
        assert first.observation_id is not None
        steps = first.assembly_sequence
        assert [(s.type, round(s.x_obs), round(s.y_obs)) for s in steps] == [
            (100, 90, 90),
            (100, 110, 90),
            (101, 100, 110),
        ]
        other = zc.observe(OTHER_SCENE, cell="mirror", mode="learn")
        assert other.ga1.category != first.ga1.category
        again = zc.recognize([("beam", 100, 110), ("cube", 90, 90), ("cube", 110, 90)], cell="mirror")
        assert again.ga2.category == first.ga2.category
        assert zc.categories("mirror").ga1_count == 2
        assert zc.category("mirror", first.ga2.category).id == first.ga2.category
    with httpx.Client(base_url=service.url) as http:
        rest = http.get("/cells/mirror/categories").json()
    assert rest["ga1_count"] == 2


def test_client_raises_the_servers_errors(service: Service) -> None:
    with ZenohClient(service.endpoint, timeout=20) as zc:
        with pytest.raises(NotFound) as info:
            zc.recognize(SCENE, cell="never-made")
        assert info.value.error == "cell_not_found"
        assert "never-made" in info.value.message
        with pytest.raises(NotFound):
            zc.categories("never-made")
        with pytest.raises(InvalidInput):
            zc.learn(SCENE, cell="bad name")  # refused before sending
        with pytest.raises(InvalidInput, match="non-negative integer"):
            zc.category("never-made", True)  # type: ignore[arg-type]  # a bool is not a category id


def test_bad_payloads_on_queryables_get_error_replies(service: Service, raw: zenoh.Session) -> None:
    cases = {
        b"{not json": "payload is not JSON",
        json.dumps({"objects": [{"type": "cube", "x": "far", "y": 1}]}).encode(): "objects.0.x",
        json.dumps({"cell": "elsewhere", "objects": SCENE}).encode(): "names cell 'elsewhere'",
        json.dumps({"objects": [{"type": "teapot", "x": 1, "y": 1}]}).encode(): "teapot",
        b"": "empty payload",
    }
    for payload, expected in cases.items():
        reply = get_one(raw, "artgrid/bad-q/learn", payload or None)
        assert reply.err is not None, payload
        err = ErrorReply.model_validate_json(reply.err.payload.to_bytes())
        assert err.error == "bad_input", err
        assert expected in err.message, err
    huge = get_one(raw, "artgrid/bad-q/learn", b" " * 100_000).err
    assert huge is not None
    assert ErrorReply.model_validate_json(huge.payload.to_bytes()).error == "payload_too_large"
    with ZenohClient(service.endpoint, timeout=20) as zc, pytest.raises(PayloadTooLarge):
        zc.session  # noqa: B018 - the session exists; the oversize image is refused by the service
        zc.learn(image=b"\x89PNG\r\n\x1a\n" + bytes(100_000), cell="bad-q")
    # Nothing of that was learned, and the service still answers.
    assert get_one(raw, "artgrid/bad-q/learn", json.dumps({"objects": SCENE}).encode()).ok is not None


def test_bad_puts_publish_errors_and_the_service_keeps_going(service: Service, raw: zenoh.Session) -> None:
    rec, sub = subscribe(raw, "artgrid/bad-put/*")
    wait_subscribed(raw, rec, "bad-put")
    put(raw, "artgrid/bad-put/observe", b"\x00\x01 garbage", attachment="id=g1")
    put(raw, "artgrid/bad-put/observe", json.dumps({"objects": SCENE}), attachment="mode=sideways")
    put(raw, "artgrid/bad-put/observe", b"x" * 100_000)
    put(raw, "artgrid/bad-put/observe", json.dumps({"objects": SCENE}), attachment="id=good")
    wait_for(lambda: len(rec.on("artgrid/bad-put/error")) >= 3, 20.0, "three errors")
    wait_for(rec.count("artgrid/bad-put/result"), 20.0, "the good observation's result")
    errors = [(ErrorReply.model_validate_json(p), a) for p, a in rec.on("artgrid/bad-put/error")]
    assert [e.error for e, _ in errors] == ["bad_input", "bad_input", "payload_too_large"]
    assert errors[0][1] == "id=g1"
    assert "sideways" in errors[1][0].message
    result, attachment = rec.on("artgrid/bad-put/result")[0]
    assert attachment is not None and "id=good" in attachment
    assert ObserveReply.model_validate_json(result).observation_id is not None
    sub.undeclare()


def test_a_burst_of_1000_recognitions_is_answered_in_order(service: Service, raw: zenoh.Session) -> None:
    assert get_one(raw, "artgrid/burst/learn", json.dumps({"objects": SCENE}).encode()).ok is not None
    rec, sub = subscribe(raw, "artgrid/burst/result")
    wait_for(
        lambda: (
            (put(raw, "artgrid/burst/observe", json.dumps({"objects": SCENE}), attachment="mode=recognize;id=w"))
            or bool(rec.on("artgrid/burst/result"))
        ),
        20.0,
        "the result subscription",
    )
    body = json.dumps({"objects": SCENE, "mode": "recognize"})
    n = 1000
    for i in range(n):
        put(raw, "artgrid/burst/observe", body, attachment=f"id={i}")

    def numbered() -> list[tuple[int, bytes]]:
        # The burst's own results, by their ids. Not the warm-up puts' (id=w), nor the learn's: its result is
        # published after the learn was answered, so this subscription, declared after that answer, may see it too.
        out = []
        for payload, attachment in rec.on("artgrid/burst/result"):
            params = dict(part.split("=", 1) for part in (attachment or "").split(";") if "=" in part)
            if params.get("id", "w").isdigit():
                out.append((int(params["id"]), payload))
        return out

    wait_for(lambda: len(numbered()) >= n, 120.0, f"{n} results")
    got = numbered()
    assert [i for i, _ in got] == list(range(n))  # none lost, none doubled, and a cell's puts are handled in order
    replies = [ObserveReply.model_validate_json(p) for _, p in got]
    assert all(r.recognized and r.mode == "recognize" for r in replies)
    sub.undeclare()


def test_a_burst_of_learn_puts_is_all_committed(service: Service, raw: zenoh.Session) -> None:
    rec, sub = subscribe(raw, "artgrid/burst-learn/*")
    wait_subscribed(raw, rec, "burst-learn")
    n = 150
    scenes = [SCENE, OTHER_SCENE]
    for i in range(n):
        put(raw, "artgrid/burst-learn/observe", json.dumps({"objects": scenes[i % 2]}), attachment=f"id={i}")
    wait_for(lambda: len(rec.on("artgrid/burst-learn/result")) >= n, 120.0, f"{n} learn results")
    oids = [ObserveReply.model_validate_json(p).observation_id for p, _ in rec.on("artgrid/burst-learn/result")]
    assert all(o is not None for o in oids)
    assert oids == sorted(oids) and len(set(oids)) == n
    with httpx.Client(base_url=service.url) as http:
        assert http.get("/cells/burst-learn").json()["observations"] == n
    sub.undeclare()


def test_rest_and_zenoh_learning_interleave_on_one_cell(service: Service, raw: zenoh.Session) -> None:
    rec, sub = subscribe(raw, "artgrid/mixed/result")
    n = 40
    rest_ids: list[int] = []
    zenoh_ids: list[int] = []

    def over_rest() -> None:
        with httpx.Client(base_url=service.url, timeout=30) as http:
            for i in range(n):
                r = http.post("/observe", json={"cell": "mixed", "objects": SCENE if i % 2 else OTHER_SCENE})
                assert r.status_code == 200, r.text
                rest_ids.append(r.json()["observation_id"])

    def over_zenoh() -> None:
        with ZenohClient(service.endpoint, timeout=30) as zc:
            for i in range(n):
                zenoh_ids.append(zc.learn(SCENE if i % 2 == 0 else OTHER_SCENE, cell="mixed").observation_id or -1)

    threads = [threading.Thread(target=over_rest), threading.Thread(target=over_zenoh)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert len(rest_ids) == n and len(zenoh_ids) == n
    # Each sender sees its own ids strictly increasing; together they are distinct (one writer per cell).
    assert rest_ids == sorted(rest_ids) and len(set(rest_ids)) == n
    assert zenoh_ids == sorted(zenoh_ids) and len(set(zenoh_ids)) == n
    assert not set(rest_ids) & set(zenoh_ids)
    with httpx.Client(base_url=service.url) as http:
        assert http.get("/cells/mixed").json()["observations"] == 2 * n
    # Every reply, REST ones too, went out on the result key, marked with its source, in commit order.
    wait_for(lambda: len(rec.on("artgrid/mixed/result")) >= 2 * n, 30.0, "all results")
    published = rec.on("artgrid/mixed/result")
    oids = [ObserveReply.model_validate_json(p).observation_id for p, _ in published]
    assert oids == sorted(rest_ids + zenoh_ids)
    sources = [dict(x.split("=", 1) for x in (a or "").split(";"))["source"] for _, a in published]
    assert sources.count("rest") == n and sources.count("zenoh") == n
    sub.undeclare()


def test_a_second_session_sees_results_of_rest_requests(service: Service, kit: Any) -> None:
    session = kit.peer_session(service.endpoint)
    try:
        rec, sub = subscribe(session, "artgrid/rest-only/result")
        with httpx.Client(base_url=service.url) as http:

            def posted() -> bool:
                r = http.post("/observe", json={"cell": "rest-only", "mode": "learn", "objects": SCENE})
                assert r.status_code == 200
                return bool(rec.on("artgrid/rest-only/result"))

            wait_for(posted, 20.0, "a REST result on Zenoh")
        _, attachment = rec.on("artgrid/rest-only/result")[0]
        assert attachment == "source=rest"
        sub.undeclare()
    finally:
        session.close()
