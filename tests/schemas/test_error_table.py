"""The error-code table is the one every process reads: core, forwarding, both clients, OpenAPI.

The expected statuses are written out here by hand, so a change to the table shows up as a failing test.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import httpx
import pytest
from fastapi import FastAPI, Request

import client
from client._base import BaseClient, Call, server_error
from client._zenoh_client import _service_error
from schemas import ErrorReply, errors
from service.api.app import create_app
from service.api.forward import error_from_reply
from service.core import errors as core_errors
from service.settings import Settings

EXPECTED = {
    "bad_input": (422, False, client.InvalidInput),
    "validation_error": (422, False, client.InvalidInput),
    "invalid_url": (422, False, client.InvalidInput),
    "invalid_token_file": (422, False, client.InvalidInput),
    "unauthorized": (401, False, client.Unauthorized),
    "cell_not_found": (404, False, client.NotFound),
    "category_not_found": (404, False, client.NotFound),
    "not_found": (404, False, client.NotFound),
    "method_not_allowed": (405, False, client.ServerError),
    "http_error": (400, False, client.InvalidInput),
    "cell_exists": (409, False, client.Conflict),
    "payload_too_large": (413, False, client.PayloadTooLarge),
    "not_ready": (503, True, client.Unavailable),
    "queue_full": (503, True, client.Unavailable),
    "store_unavailable": (503, True, client.Unavailable),
    "no_owner": (503, True, client.Unavailable),
    "owner_unavailable": (503, True, client.Unavailable),
    "bad_owner_reply": (502, True, client.ServerError),
    "internal": (500, False, client.ServerError),
    "unknown_category": (422, False, client.InvalidInput),
    "no_sequence": (422, False, client.InvalidInput),
    "parts_missing": (422, False, client.InvalidInput),
    "out_of_workspace": (422, False, client.InvalidInput),
    "build_not_found": (404, False, client.NotFound),
    "no_bridge": (503, True, client.Unavailable),
    "no_bridge_link": (503, False, client.Unavailable),
    "origin_refused": (403, False, client.Unauthorized),
    "host_refused": (421, False, client.ServerError),
    "request_timeout": (408, False, client.ServerError),
    "cell_limit": (409, False, client.Conflict),
    "rate_limited": (429, True, client.ServerError),
    "ambiguous_scene": (422, False, client.InvalidInput),
    "images_busy": (429, True, client.ServerError),
    "cell_quarantined": (503, False, client.Unavailable),
    "client_disconnected": (499, False, client.ServerError),
}


def test_the_table_is_as_documented() -> None:
    assert {c: (s.status, s.retryable) for c, s in errors.ERRORS.items()} == {
        c: (status, retry) for c, (status, retry, _) in EXPECTED.items()
    }
    assert all(code == spec.code for code, spec in errors.ERRORS.items())
    assert errors.status_of("from-a-newer-service") == 500


def test_core_errors_take_code_and_status_from_the_table() -> None:
    found = {
        cls.code: cls.status for cls in vars(core_errors).values()
        if isinstance(cls, type) and issubclass(cls, core_errors.ServiceError)
    }
    assert found == {c: EXPECTED[c][0] for c in found}
    assert len(found) == 21


@pytest.fixture(scope="module")
def app_answering(tmp_path_factory: pytest.TempPathFactory) -> FastAPI:
    """The REST app with one extra route that fails as a forwarded request does when its owner refuses it."""
    settings = Settings(data_dir=tmp_path_factory.mktemp("data"), zenoh_enabled=False, instance_name="here")
    app = create_app(settings)

    @app.post("/owner-says")
    async def owner_says(request: Request) -> None:
        raise error_from_reply(await request.body(), "owner-1", "here")

    return app  # served without its lifespan: the route needs no hub


def _post(app: FastAPI, body: bytes) -> httpx.Response:
    async def go() -> httpx.Response:
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://127.0.0.1") as http:
            return await http.post("/owner-says", content=body)

    return asyncio.run(go())


@pytest.mark.parametrize("code", sorted(EXPECTED))
def test_a_forwarded_error_reply_keeps_its_code_and_gets_its_status(app_answering: FastAPI, code: str) -> None:
    payload = ErrorReply(error=code, message="from the owner").model_dump_json().encode()
    r = _post(app_answering, payload)
    assert r.status_code == EXPECTED[code][0]
    assert r.json() == {"error": code, "message": "from the owner"}
    assert r.headers["x-artgrid-served-by"] == "owner-1"


def test_an_unreadable_owner_error_is_a_bad_gateway(app_answering: FastAPI) -> None:
    r = _post(app_answering, b"\xff not json")
    assert (r.status_code, r.json()["error"]) == (502, "bad_owner_reply")
    assert r.headers["x-artgrid-served-by"] == "here"


@pytest.mark.parametrize("code", sorted(EXPECTED))
def test_both_clients_raise_the_same_exception_for_a_code(code: str) -> None:
    status, _, cls = EXPECTED[code]
    body = ErrorReply(error=code, message="m").model_dump_json().encode()
    over_zenoh = _service_error(body, "artgrid/c/learn")
    request = httpx.Request("GET", "http://x/cells/c")
    over_rest = server_error(httpx.Response(status, content=body, request=request))
    assert type(over_zenoh) is type(over_rest) is cls
    assert isinstance(over_zenoh, client.ServerError) and isinstance(over_rest, client.ServerError)
    assert (over_zenoh.status, over_zenoh.error) == (over_rest.status, over_rest.error) == (status, code)


@pytest.mark.parametrize("code", sorted(EXPECTED))
def test_the_rest_client_retries_reads_only_on_retryable_codes(code: str) -> None:
    status, retry, _ = EXPECTED[code]
    base = BaseClient("http://x", retries=2)
    call: Call[None] = Call("GET", "/cells/c", parse=lambda r: None, idempotent=True)
    body = ErrorReply(error=code, message="m").model_dump_json().encode()
    delay = base._retry_delay(call, 0, httpx.Response(status, content=body))
    assert (delay is not None) is retry
    # A reply that is not ours (a proxy): only "service unavailable" is retried.
    assert base._retry_delay(call, 0, httpx.Response(503, content=b"busy")) is not None
    assert base._retry_delay(call, 0, httpx.Response(502, content=b"bad gateway")) is None


def test_openapi_lists_each_routes_codes_under_their_status(tmp_path: Path) -> None:
    doc = create_app(Settings(data_dir=tmp_path, zenoh_enabled=False)).openapi()
    category = doc["paths"]["/cells/{cell}/categories/{id}"]["get"]["responses"]
    assert {"401", "404", "422", "502", "503"} <= set(category)
    assert "`category_not_found`" in category["404"]["description"]
    assert "`cell_not_found`" in category["404"]["description"]
    assert "`no_owner`" in category["503"]["description"]
    listing = doc["paths"]["/cells"]["get"]["responses"]
    assert "502" not in listing and "`no_owner`" not in listing["503"]["description"]
    ready = doc["paths"]["/readyz"]["get"]["responses"]
    assert set(ready) == {"200", "503"} and "`not_ready`" in ready["503"]["description"]
