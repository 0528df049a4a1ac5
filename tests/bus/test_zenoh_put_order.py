"""Puts on ``observe`` served by recognize worker processes: recognitions run side by side, yet every put sees the
memory the puts before it left and its publication leaves in arrival order (results and errors alike)."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from schemas import ErrorReply, ObserveReply


@pytest.fixture(scope="module")
def pooled(tmp_path_factory: pytest.TempPathFactory, kit: Any) -> Iterator[Any]:
    svc = kit.start_service(tmp_path_factory.mktemp("pooled"), "--recognize-workers", "2")
    try:
        yield svc
    finally:
        svc.stop()


def test_puts_are_answered_in_arrival_order_around_a_learn(pooled: Any, kit: Any) -> None:
    cell = "order"
    session = kit.peer_session(pooled.endpoint)
    seen: list[tuple[str, bytes, str]] = []
    lock = threading.Lock()

    def record(sample: zenoh.Sample) -> None:
        attachment = sample.attachment.to_string() if sample.attachment is not None else ""
        if str(sample.key_expr).endswith("/observe"):
            return  # the puts themselves
        with lock:
            seen.append((str(sample.key_expr).rsplit("/", 1)[1], sample.payload.to_bytes(), attachment))

    def ids() -> list[str]:
        with lock:
            return [dict(p.split("=", 1) for p in a.split(";") if "=" in p).get("id", "") for _, _, a in seen]

    sub = session.declare_subscriber(f"artgrid/{cell}/*", record)
    try:
        replies = list(session.get(f"artgrid/{cell}/learn", payload=json.dumps({"objects": kit.SCENE}), timeout=30))
        assert replies and replies[0].ok is not None

        def probe() -> bool:
            session.put(f"artgrid/{cell}/observe", b"not json", attachment="id=probe")
            return "probe" in ids()

        kit.wait_for(probe, 20.0, "the subscription")
        with lock:
            seen.clear()
        recognize = json.dumps({"objects": kit.OTHER_SCENE, "mode": "recognize"})
        plan = [("r", recognize)] * 12 + [("l", json.dumps({"objects": kit.OTHER_SCENE}))] + [("r", recognize)] * 12
        plan.insert(5, ("bad", json.dumps({"objects": [], "mode": "recognize"})))
        for i, (_, body) in enumerate(plan):
            session.put(f"artgrid/{cell}/observe", body, attachment=f"id={i}",
                        congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
        kit.wait_for(lambda: len([i for i in ids() if i.isdigit()]) >= len(plan), 60.0, "every publication")
        got = [(topic, payload, i) for (topic, payload, _), i in zip(seen, ids(), strict=True) if i.isdigit()]
        assert [int(i) for _, _, i in got] == list(range(len(plan)))  # one each, in arrival order
        learned_at = next(k for k, (kind, _) in enumerate(plan) if kind == "l")
        learned = ObserveReply.model_validate_json(got[learned_at][1])
        assert learned.mode == "learn" and learned.ga2.created
        for k, (kind, _) in enumerate(plan):
            topic, payload, _ = got[k]
            if kind == "bad":
                assert topic == "error" and ErrorReply.model_validate_json(payload).error == "bad_input"
            elif kind == "r":
                reply = ObserveReply.model_validate_json(payload)
                assert topic == "result" and reply.mode == "recognize"
                # Before the learn the structure is unknown; every recognition after it sees it.
                if k > learned_at:
                    assert reply.recognized and reply.ga2.category == learned.ga2.category
                else:
                    assert reply.ga2.category != learned.ga2.category
    finally:
        sub.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]
