"""``artgrid router``: a real router process that routes between two sessions, and refuses what it must."""

from __future__ import annotations

import os
import queue
import subprocess
import sys
import time

import zenoh
from servers import Router, free_port

from schemas.keys import Topic, cell_key
from schemas.session import zenoh_config


def _router(*args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ARTGRID_")}
    return subprocess.run([sys.executable, "-m", "client.cli", "router", *args],
                          capture_output=True, text=True, timeout=60, env=env)  # fmt: skip


def test_the_router_carries_puts_and_queries_between_two_sessions() -> None:
    router = Router()
    sessions: list[zenoh.Session] = []
    try:
        zenoh.init_log_from_env_or("error")
        a, b = (zenoh.open(zenoh_config("client", [router.endpoint])) for _ in range(2))
        sessions += [a, b]
        key = cell_key("routed", Topic.OBSERVE)
        got: queue.Queue[bytes] = queue.Queue()
        b.declare_subscriber(key, lambda s: got.put(s.payload.to_bytes()))
        a.declare_queryable(cell_key("routed", Topic.INFO), lambda q: q.reply(q.key_expr, b"from a"))
        received = None
        deadline = time.monotonic() + 60  # a hang detector: the subscription takes a moment to reach the router
        while received is None and time.monotonic() < deadline:
            a.put(key, b"over the router")
            try:
                received = got.get(timeout=0.5)
            except queue.Empty:
                continue
        assert received == b"over the router"
        replies = list(b.get(cell_key("routed", Topic.INFO), timeout=30))
        assert [r.ok.payload.to_bytes() for r in replies if r.ok is not None] == [b"from a"]
    finally:
        for s in sessions:
            s.close()  # type: ignore[no-untyped-call]
        router.stop()
    assert router.proc.returncode == 0  # SIGTERM is a clean stop


def test_a_router_beyond_this_host_needs_insecure() -> None:
    for args in (["--listen", "tcp/0.0.0.0:7447"], ["--listen", f"tcp/127.0.0.1:{free_port()}", "--connect",
                                                     "tcp/192.0.2.1:7447"]):
        done = _router(*args)
        assert done.returncode == 2, done.stderr
        (line,) = done.stderr.strip().splitlines()
        assert line.startswith("artgrid router: refusing to") and "--insecure" in line and "token" in line, line
        assert done.stdout == ""


def test_a_bad_locator_is_one_line_and_usage() -> None:
    done = _router("--listen", "nonsense")
    assert done.returncode == 2, done.stderr
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith("artgrid router: bad Zenoh locator") and "--listen" in line, line
