"""Fixtures every test folder may use: a throwaway PostgreSQL server (see :mod:`pgserver`)."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
from pgserver import PostgresServer, find_binaries, running


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """``-n auto``: one worker per core, at most four (each worker starts its own servers and database)."""
    return max(1, min(4, len(os.sched_getaffinity(0))))


@pytest.fixture(scope="session")
def postgres() -> Iterator[PostgresServer]:
    """One PostgreSQL server for the whole run, started on first use.

    Missing binaries skip the PostgreSQL tests on a developer's machine; under CI (``CI=true``, where ``.ci/run``
    installs Debian's ``postgresql``) they fail instead, so a broken install cannot pass unnoticed.
    """
    bindir = find_binaries()
    if bindir is None:
        if os.environ.get("CI"):
            pytest.fail("PostgreSQL binaries (initdb, pg_ctl, postgres) not found on PATH or in /usr/lib/postgresql")
        pytest.skip("PostgreSQL is not installed (initdb, pg_ctl, postgres)")
    with running(bindir) as server:
        yield server


@pytest.fixture
def pg_url(postgres: PostgresServer, monkeypatch: pytest.MonkeyPatch) -> str:
    """The address of a fresh, empty database; its password is in ``PGPASSWORD`` (libpq's variable)."""
    from pgserver import PASSWORD

    monkeypatch.setenv("PGPASSWORD", PASSWORD)
    return postgres.database()
