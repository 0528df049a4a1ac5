"""Fixtures of the memory page tests: a real ``artgrid serve`` subprocess and Debian's headless chromium.

One server and one browser serve the whole module set (the machine is small); tests keep apart by using
their own cell names. The browser tests are skipped, not failed, where ``/usr/bin/chromium`` is missing.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from servers import ServiceProcess as Server

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A running service with an empty memory."""
    root = tmp_path_factory.mktemp("page-server")
    with Server(data_dir=root / "data", log=root / "serve.log").running() as srv:
        yield srv


@pytest.fixture(scope="module")
def api(server: Server) -> Iterator[httpx.Client]:
    """An HTTP client on the server."""
    with httpx.Client(base_url=server.url, timeout=60.0) as client:
        yield client


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """Debian's chromium, headless, driven by Playwright."""
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} is not installed")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@dataclass
class PageUnderTest:
    """A browser page on the service, with every console error and uncaught exception it produced."""

    page: Any
    errors: list[str]


@pytest.fixture()
def page(browser: Any, server: Server) -> Iterator[PageUnderTest]:
    """A fresh browser context and page; closed after the test so its event stream ends."""
    context = browser.new_context(viewport={"width": 1360, "height": 900})
    p = context.new_page()
    p.set_default_timeout(30_000)
    errors: list[str] = []
    p.on("console", lambda msg: errors.append(f"console {msg.type}: {msg.text}") if msg.type == "error" else None)
    p.on("pageerror", lambda exc: errors.append(f"page error: {exc}"))
    try:
        yield PageUnderTest(p, errors)
    finally:
        context.close()


@pytest.fixture(scope="session")
def artifacts() -> Path:
    """The folder test artifacts (screenshots) go to."""
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS
