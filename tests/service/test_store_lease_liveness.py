"""A lease whose holder's process is gone is ended at once; one whose holder is frozen, cut off, or merely lost its
connection to a restarting database is not.

The owner is a separate process holding a lease of ten minutes, so that another instance taking it over within the
generous waits below can only have done so because the owner's lease connection closed, never by expiry.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest
from pgserver import PostgresServer

from service.store import LeaseConflict, LeaseLost, StoreUnavailableError
from service.store.postgres import PostgresStore

OBJ = (1, 1.0, 2.0, 0.0, 1.0)
LEASE = 600.0

OWNER = """
import sys, time
from service.store.base import StoreUnavailableError
from service.store.postgres import PostgresStore
store = PostgresStore(sys.argv[1], lease_seconds=float(sys.argv[2]))
store.claim("host-a", ["line-*"])
store.create_cell("line-1", {})
store.append("line-1", [(1, 1.0, 2.0, 0.0, 1.0)], None, source="t", events=1)
print("owner ready", flush=True)
while True:  # renew often, so that a database restart is followed by a fresh lock within a moment
    time.sleep(0.2)
    try:
        store.renew()
    except StoreUnavailableError:
        pass
"""


@pytest.fixture
def owner(pg_url: str) -> Iterator[subprocess.Popen[str]]:
    proc = subprocess.Popen([sys.executable, "-c", OWNER, pg_url, str(LEASE)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()  # a hang detector is the test's own timeout; a dead child gives ""
        assert line.strip() == "owner ready", f"the owner did not start (exit {proc.poll()})"
        yield proc
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)
            proc.kill()
        proc.wait(timeout=60)
        if proc.stdout is not None:
            proc.stdout.close()


def _kill(proc: subprocess.Popen[str]) -> None:
    proc.kill()
    proc.wait(timeout=60)


def _holder(store: PostgresStore) -> list[str]:
    return sorted({instance for _, instance, _ in store.holders()})


def _locked_on_this_run(postgres: PostgresServer, url: str) -> int:
    """Lease rows recorded as locked on the server's current run."""
    return int(postgres.psql(
        "SELECT count(*) FROM leases WHERE locked_on = pg_postmaster_start_time()", url.rsplit("/", 1)[1]
    ))  # fmt: skip


def test_a_killed_owner_is_taken_over_long_before_its_lease_ends(
    owner: subprocess.Popen[str], pg_url: str, caplog: pytest.LogCaptureFixture
) -> None:
    standby = PostgresStore(pg_url, lease_seconds=LEASE)
    try:
        with pytest.raises(LeaseConflict, match="'host-a'"):
            standby.claim("host-b", ["line-*"], wait=0.5)  # alive: refused
        # Frozen (a paused or cut-off host): its connection stays open, so only the expiry would free the cells.
        os.kill(owner.pid, signal.SIGSTOP)
        with pytest.raises(LeaseConflict, match="'host-a'"):
            standby.claim("host-b", ["line-*"], wait=1.0)
        assert standby.conflict(["line-1"]) is not None
        os.kill(owner.pid, signal.SIGCONT)
        with caplog.at_level(logging.WARNING, logger="service.store.postgres"):
            _kill(owner)
            # 10 minutes of lease left; two minutes are a hang detector for a loaded machine, not a figure.
            standby.claim("host-b", ["line-*"], wait=120.0)
        assert "'host-a' holding cells ['line-*'] is gone from the database" in caplog.text
        assert _holder(standby) == ["host-b"]
        assert standby.append("line-1", [OBJ], None, source="t", events=2) > 0
        assert len(list(standby.log("line-1"))) == 2
    finally:
        standby.close()


def test_an_instance_started_after_the_kill_is_not_refused(owner: subprocess.Popen[str], pg_url: str) -> None:
    first = PostgresStore(pg_url, lease_seconds=LEASE)
    try:
        assert first.conflict(["line-1"]) is not None
    finally:
        first.close()
    _kill(owner)
    late = PostgresStore(pg_url, lease_seconds=LEASE)
    try:
        deadline = time.monotonic() + 120  # the server ends the killed owner's backend by itself; no figure
        while late.conflict(["line-1"]) is not None:
            assert time.monotonic() < deadline, "the killed owner's lease still counts as live"
            time.sleep(0.05)
        late.claim("host-c", ["line-1"])  # no wait: the lease of a gone holder is no lease
        assert _holder(late) == ["host-c"]
        assert late.append("line-1", [OBJ], None, source="t", events=2) > 0
    finally:
        late.close()


def test_a_database_restart_is_not_taken_for_a_dead_owner(
    owner: subprocess.Popen[str], pg_url: str, postgres: PostgresServer, caplog: pytest.LogCaptureFixture
) -> None:
    standby = PostgresStore(pg_url, lease_seconds=LEASE)
    try:
        with pytest.raises(LeaseConflict):
            standby.claim("host-b", ["line-*"], wait=0.5)
        # The owner is frozen while the server restarts: every connection and advisory lock is gone, its own
        # included, and it cannot take its lock again yet. Nobody may mistake that for a dead owner.
        os.kill(owner.pid, signal.SIGSTOP)
        try:
            postgres.restart()
            deadline = time.monotonic() + 120
            while True:  # the standby's connections come back by themselves; until then the claim cannot look
                try:
                    with pytest.raises(LeaseConflict, match="'host-a'"):
                        standby.claim("host-b", ["line-*"], wait=1.0)
                    break
                except StoreUnavailableError:
                    assert time.monotonic() < deadline, "the standby never reached the restarted database"
                    time.sleep(0.2)
            assert standby.conflict(["line-1"]) is not None
        finally:
            os.kill(owner.pid, signal.SIGCONT)
        assert _holder(standby) == ["host-a"]
        # Running again, the owner renews over a new connection and takes its lock again on this run of the server;
        # a kill is then a hand-over at once.
        deadline = time.monotonic() + 120
        while _locked_on_this_run(postgres, pg_url) < 1:
            assert time.monotonic() < deadline, "the owner never took its lock again after the restart"
            time.sleep(0.1)
        with pytest.raises(LeaseConflict):
            standby.claim("host-b", ["line-*"], wait=0.3)
        with caplog.at_level(logging.WARNING, logger="service.store.postgres"):
            _kill(owner)
            standby.claim("host-b", ["line-*"], wait=120.0)
        assert "is gone from the database" in caplog.text
        assert _holder(standby) == ["host-b"]
    finally:
        standby.close()


def test_an_owner_whose_lease_connection_closed_can_no_longer_write(pg_url: str, postgres: PostgresServer) -> None:
    a = PostgresStore(pg_url, lease_seconds=LEASE)
    b = PostgresStore(pg_url, lease_seconds=LEASE)
    try:
        a.claim("host-a", ["line-*"])
        a.create_cell("line-1", {})
        with pytest.raises(LeaseConflict):
            b.claim("host-b", ["line-*"], wait=0.3)
        # The server ends its lease connection (a network cut, a server-side timeout, an operator) while the rest
        # of it lives on: the standby takes over, and the fence keeps the old owner's writes out.
        postgres.psql(f"SELECT pg_terminate_backend({a.lease_backend})")
        b.claim("host-b", ["line-*"], wait=120.0)
        with pytest.raises(LeaseLost, match="'host-a'"):
            a.append("line-1", [OBJ], None, source="t", events=1)
        assert a.renew() is False  # its next renewal finds the lease gone: it stops serving
        assert b.append("line-1", [OBJ], None, source="t", events=1) > 0
    finally:
        a.close()
        b.close()
