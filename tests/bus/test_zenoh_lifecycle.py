"""Starting and stopping the Zenoh endpoint, tokens and cell ownership (in-process hub + bus, and a subprocess)."""

from __future__ import annotations

import json
import signal
import threading
from pathlib import Path
from typing import Any

import pytest
import zenoh

from client import ARTgridError, ConnectionFailed, NotFound, ServerError, Unauthorized
from client._zenoh_client import ZenohClient
from service.bus import zenoh_bus
from service.bus.zenoh_bus import MAX_PENDING, ZenohBus
from service.core.hub import CellHub
from service.settings import Settings

SCENE = [{"type": "cube", "x": 90.0, "y": 90.0}, {"type": "beam", "x": 100.0, "y": 110.0}]


def in_process(loop_thread: Any, kit: Any, tmp_path: Path, **settings: Any) -> tuple[CellHub, ZenohBus, str]:
    settings.setdefault("zenoh_listen", [f"tcp/127.0.0.1:{kit.free_port()}"])
    endpoint = settings["zenoh_listen"][0]
    s = Settings(data_dir=tmp_path / "data", port=0, **settings)
    hub = CellHub(s)
    bus = ZenohBus(hub, s)
    loop_thread.run(hub.start())
    loop_thread.run(bus.start())
    return hub, bus, endpoint


def stop(loop_thread: Any, hub: CellHub, bus: ZenohBus) -> None:
    loop_thread.run(bus.close())
    loop_thread.run(hub.close())


def test_close_leaves_no_thread_behind_even_with_work_queued(loop_thread: Any, kit: Any, tmp_path: Path) -> None:
    hub, bus, endpoint = in_process(loop_thread, kit, tmp_path)
    before = {t.name for t in threading.enumerate()}
    assert "artgrid-zenoh-publish" in before
    with ZenohClient(endpoint, timeout=20) as zc:
        zc.learn(SCENE, cell="busy")
        for _ in range(300):
            zc.publish(SCENE, cell="busy", mode="recognize")
    stop(loop_thread, hub, bus)
    assert not bus.running
    assert "artgrid-zenoh-publish" not in {t.name for t in threading.enumerate()}
    loop_thread.run(bus.close())  # closing twice is harmless


def test_the_listen_port_is_free_again_after_close(loop_thread: Any, kit: Any, tmp_path: Path) -> None:
    hub, bus, endpoint = in_process(loop_thread, kit, tmp_path / "a")
    stop(loop_thread, hub, bus)
    port = int(endpoint.rsplit(":", 1)[1])
    hub2, bus2, _ = in_process(loop_thread, kit, tmp_path / "b", zenoh_listen=[f"tcp/127.0.0.1:{port}"])
    try:
        assert bus2.running
    finally:
        stop(loop_thread, hub2, bus2)


def test_a_taken_port_is_a_clear_start_error(loop_thread: Any, kit: Any, tmp_path: Path) -> None:
    hub, bus, endpoint = in_process(loop_thread, kit, tmp_path / "a")
    try:
        s = Settings(data_dir=tmp_path / "b", port=0, zenoh_listen=[endpoint])
        other = ZenohBus(hub, s)
        with pytest.raises(RuntimeError, match="cannot open the Zenoh session"):
            loop_thread.run(other.start())
    finally:
        stop(loop_thread, hub, bus)


def test_learning_needs_the_token_when_the_service_has_one(loop_thread: Any, kit: Any, tmp_path: Path) -> None:
    hub, bus, endpoint = in_process(loop_thread, kit, tmp_path, api_token="s3cret")
    try:
        with ZenohClient(endpoint, timeout=20) as anonymous:
            with pytest.raises(Unauthorized) as info:
                anonymous.learn(SCENE, cell="guarded")
            assert "token" in info.value.message
        with ZenohClient(endpoint, timeout=20, token="s3cret") as zc:
            assert zc.learn(SCENE, cell="guarded").observation_id is not None
        with ZenohClient(endpoint, timeout=20, token="wrong") as zc, pytest.raises(Unauthorized):
            zc.learn(SCENE, cell="guarded")
        with ZenohClient(endpoint, timeout=20) as anonymous:  # reads stay open unless protect_reads
            assert anonymous.recognize(SCENE, cell="guarded").recognized
    finally:
        stop(loop_thread, hub, bus)


def test_only_owned_cells_are_answered(loop_thread: Any, kit: Any, tmp_path: Path) -> None:
    hub, bus, endpoint = in_process(loop_thread, kit, tmp_path, cells=["line-*"])
    try:
        with ZenohClient(endpoint, timeout=3) as zc:
            assert zc.learn(SCENE, cell="line-1").cell == "line-1"
            with pytest.raises(ConnectionFailed, match="no ARTgrid service answered"):
                zc.learn(SCENE, cell="other")  # not this instance's: it stays silent, another may answer
            with pytest.raises(NotFound):
                zc.categories("line-2")
        assert [c.name for c in loop_thread.run(hub.cells())] == ["line-1"]
    finally:
        stop(loop_thread, hub, bus)


def test_client_without_a_service_fails_clearly(kit: Any) -> None:
    with pytest.raises(ConnectionFailed, match="cannot open a Zenoh session"):
        ZenohClient(f"tcp/127.0.0.1:{kit.free_port()}", timeout=2)


def test_sigterm_stops_a_busy_service_promptly(kit: Any, tmp_path: Path) -> None:
    svc = kit.start_service(tmp_path)
    session = kit.peer_session(svc.endpoint)
    try:
        replies = list(session.get("artgrid/term/learn", payload=json.dumps({"objects": SCENE}), timeout=20))
        assert replies and replies[0].ok is not None
        for i in range(200):
            session.put(
                "artgrid/term/observe",
                json.dumps({"objects": SCENE}),
                attachment=f"mode=recognize;id={i}",
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
    finally:
        session.close()
    # A hang detector, not a benchmark: zenoh sessions left open keep a process alive forever (the bound is
    # generous so a loaded machine cannot fail it; the time taken is printed).
    elapsed = svc.stop(timeout=30.0)
    log = svc.log.read_text(errors="replace")
    # uvicorn runs the lifespan shutdown, then re-raises the signal it caught: -SIGTERM is a clean stop here.
    assert svc.proc.returncode in (0, -signal.SIGTERM), log
    assert "Traceback" not in log, log
    print(f"exit {elapsed:.2f} s after SIGTERM")


def test_a_learn_in_flight_at_close_is_not_reported_as_refused(loop_thread: Any, kit: Any, tmp_path: Path) -> None:
    """Closing while learns are being served: a learn the hub commits is acknowledged, not refused as "stopping".

    A refusal tells the sender the observation was not learned, so it would send it again and it would be
    learned twice; only a reply that never came (TimedOut) leaves the outcome open.
    """
    hub, bus, endpoint = in_process(loop_thread, kit, tmp_path)
    cells = [f"closing-{i}" for i in range(4)]
    acknowledged = dict.fromkeys(cells, 0)
    failures: dict[str, BaseException] = {}
    started = threading.Barrier(len(cells) + 1)

    def learn_until_it_fails(zc: ZenohClient, cell: str) -> None:
        for _ in range(3):
            zc.learn(SCENE, cell=cell)
            acknowledged[cell] += 1
        started.wait()
        while True:
            try:
                zc.learn(SCENE, cell=cell)
            except ARTgridError as exc:
                failures[cell] = exc
                return
            acknowledged[cell] += 1

    try:
        with ZenohClient(endpoint, timeout=10) as zc:
            threads = [threading.Thread(target=learn_until_it_fails, args=(zc, c)) for c in cells]
            for t in threads:
                t.start()
            started.wait()
            loop_thread.run(bus.close())
            for t in threads:
                t.join(30)
        committed = {c.name: c.observations for c in loop_thread.run(hub.cells())}
        for cell in cells:
            exc = failures[cell]
            if isinstance(exc, ServerError):
                assert committed[cell] == acknowledged[cell], (cell, exc)
            else:
                assert isinstance(exc, ConnectionFailed), (cell, exc)
                assert committed[cell] in (acknowledged[cell], acknowledged[cell] + 1), cell
    finally:
        stop(loop_thread, hub, bus)


def count_handed(bus: ZenohBus, handed: list[int]) -> None:
    """Append to ``handed`` whenever the bus hands a put to its loop.

    Once every put is there, releasing a blocked loop runs all their enqueues before the drain task's first
    step, so a queue really fills up.
    """
    call_soon = bus._call_soon

    def counting(fn: Any, *args: Any) -> bool:
        ok = call_soon(fn, *args)
        handed.append(1)
        return ok

    bus._call_soon = counting  # type: ignore[method-assign]


def test_a_put_refused_as_queue_full_keeps_its_id(loop_thread: Any, kit: Any, tmp_path: Path) -> None:
    hub, bus, endpoint = in_process(loop_thread, kit, tmp_path)
    release = threading.Event()
    errors: list[tuple[str, str | None]] = []
    delivered: list[int] = []
    count_handed(bus, delivered)
    session = kit.peer_session(endpoint)
    try:

        def on_error(sample: zenoh.Sample) -> None:
            att = sample.attachment
            errors.append((json.loads(sample.payload.to_bytes())["error"], att.to_string() if att else None))

        sub = session.declare_subscriber("artgrid/full/error", on_error)
        loop_thread.loop.call_soon_threadsafe(release.wait)  # the loop is busy, so the cell's queue fills up
        try:
            for i in [*range(MAX_PENDING + 1), "fence"]:
                block = zenoh.CongestionControl.BLOCK
                session.put("artgrid/full/observe", b"{}", attachment=f"id={i}", congestion_control=block)
            kit.wait_for(lambda: len(delivered) == MAX_PENDING + 2, what="every put delivered")
        finally:
            release.set()
        kit.wait_for(lambda: len(errors) == MAX_PENDING + 2, what="an error for every put")
        sub.undeclare()
        assert ("queue_full", f"id={MAX_PENDING}") in errors
    finally:
        session.close()
        stop(loop_thread, hub, bus)


def test_puts_over_the_byte_budget_are_refused(
    loop_thread: Any, kit: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The queues hold at most MAX_PENDING_BYTES of payload in all, not only MAX_PENDING observations per cell."""
    monkeypatch.setattr(zenoh_bus, "MAX_PENDING_BYTES", 1000)
    hub, bus, endpoint = in_process(loop_thread, kit, tmp_path)
    release = threading.Event()
    errors: list[tuple[str, str, str | None]] = []
    delivered: list[int] = []
    count_handed(bus, delivered)
    session = kit.peer_session(endpoint)
    try:

        def on_error(sample: zenoh.Sample) -> None:
            body = json.loads(sample.payload.to_bytes())
            att = sample.attachment
            errors.append((body["error"], body["message"], att.to_string() if att else None))

        sub = session.declare_subscriber("artgrid/bytes/error", on_error)
        loop_thread.loop.call_soon_threadsafe(release.wait)
        try:
            for i in range(3):  # 600 bytes each: the first fits the budget, the next two do not
                session.put("artgrid/bytes/observe", b" " * 598 + b"{}", attachment=f"id={i}",
                            congestion_control=zenoh.CongestionControl.BLOCK)
            kit.wait_for(lambda: len(delivered) == 3, what="every put delivered")
        finally:
            release.set()
        kit.wait_for(lambda: len(errors) == 3, what="an error for every put")
        sub.undeclare()
        full = sorted(att for code, message, att in errors if code == "queue_full" and "bytes" in message)
        assert full == ["id=1", "id=2"]
        assert bus._pending_bytes == 0  # what was queued has been taken out again
    finally:
        session.close()
        stop(loop_thread, hub, bus)
