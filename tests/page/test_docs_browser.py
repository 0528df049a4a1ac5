"""``/docs`` and ``/redoc`` render in a real headless chromium with every request off the host refused.

Plant networks are usually offline, so the reference pages must load everything from the service itself. The
browser context intercepts every request: one to the service's own address goes through, any other is aborted
and recorded, and the test fails if there was any. The operations shown must be those of ``/openapi.json``.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

import httpx
import pytest

if TYPE_CHECKING:  # test modules cannot import conftest at run time
    from tests.page.conftest import Server

pytestmark = pytest.mark.browser

LOCAL_HOSTS = {"127.0.0.1", "localhost", "[::1]", "::1"}


@pytest.fixture()
def offline(browser: Any) -> Iterator[tuple[Any, list[str]]]:
    """A page whose requests to anything but loopback fail, and the list of those it tried."""
    context = browser.new_context(viewport={"width": 1360, "height": 900})
    refused: list[str] = []

    def route(r: Any) -> None:
        url = r.request.url
        scheme = urlsplit(url).scheme
        if scheme in ("data", "blob") or urlsplit(url).hostname in LOCAL_HOSTS:
            r.continue_()
        else:
            refused.append(url)
            r.abort("internetdisconnected")

    context.route("**/*", route)
    page = context.new_page()
    page.set_default_timeout(30_000)
    try:
        yield page, refused
    finally:
        context.close()


def _operations(api: httpx.Client) -> list[tuple[str, str]]:
    spec = api.get("/openapi.json").json()
    return [(method.upper(), path) for path, item in spec["paths"].items() for method in item]


def test_swagger_ui_renders_every_operation_offline(
    server: Server, api: httpx.Client, offline: tuple[Any, list[str]]
) -> None:
    page, refused = offline
    ops = _operations(api)
    assert len(ops) >= 10
    page.goto(f"{server.url}/docs")
    page.wait_for_selector(".opblock")
    shown = page.locator(".opblock").count()
    assert shown == len(ops)
    for method, path in (("POST", "/observe"), ("GET", "/cells/{cell}/categories")):
        block = page.locator(f'.opblock-{method.lower()} .opblock-summary-path[data-path="{path}"]')
        assert block.count() == 1, f"{method} {path} not shown"
    assert page.title() == "ARTgrid service - Swagger UI"
    assert refused == []


def test_redoc_renders_offline(server: Server, api: httpx.Client, offline: tuple[Any, list[str]]) -> None:
    page, refused = offline
    page.goto(f"{server.url}/redoc")
    page.wait_for_selector("h1:has-text('ARTgrid service')")
    page.get_by_text("/cells/{cell}/categories").first.wait_for(state="attached")
    assert refused == []


def test_docs_assets_come_from_the_service(api: httpx.Client) -> None:
    for page in ("/docs", "/redoc"):
        r = api.get(page)
        assert "https://" not in r.text, page
        assert "default-src 'self'" in r.headers["content-security-policy"], page
    for asset in ("swagger-ui-bundle.js", "swagger-ui.css", "redoc.standalone.js"):
        r = api.get(f"/docs-assets/{asset}")
        assert r.status_code == 200 and len(r.content) > 10_000, asset
