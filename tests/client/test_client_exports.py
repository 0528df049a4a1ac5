"""The public surface of the ``client`` package, and checks the client makes before anything is sent."""

from __future__ import annotations

import inspect
import subprocess
import sys

import pytest

import client
from client import ARTgridClient, AsyncARTgridClient, InvalidInput, ServerError

EXPECTED = {
    "DEFAULT_TIMEOUT",
    "DEFAULT_URL",
    "ARTgridClient",
    "ARTgridError",
    "AsyncARTgridClient",
    "Conflict",
    "ConnectionFailed",
    "InvalidInput",
    "NotFound",
    "PayloadTooLarge",
    "ProtocolError",
    "RetryPolicy",
    "ServerError",
    "TimedOut",
    "Unauthorized",
    "Unavailable",
    "ZenohClient",
}

API = {
    "observe",
    "learn",
    "recognize",
    "demonstrate",
    "cells",
    "cell",
    "create_cell",
    "categories",
    "category",
    "prototype_png",
    "export_cell",
    "import_cell",
    "delete_cell",
    "reset_cell",
    "health",
}


def test_exported_names_are_exactly_the_intended_ones() -> None:
    assert set(client.__all__) == EXPECTED
    assert len(client.__all__) == len(EXPECTED)


def test_importing_client_does_not_import_zenoh() -> None:
    code = "import sys, client; print('zenoh' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_zenoh_client_is_resolved_on_first_use() -> None:
    pytest.importorskip("zenoh")
    from client._zenoh_client import ZenohClient

    assert client.ZenohClient is ZenohClient


def test_unknown_attribute_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError):
        _ = client.NoSuchThing


def test_exception_tree() -> None:
    for name in ("ConnectionFailed", "ProtocolError", "ServerError"):
        assert issubclass(getattr(client, name), client.ARTgridError)
    assert issubclass(client.TimedOut, client.ConnectionFailed)
    for name in ("InvalidInput", "Unauthorized", "NotFound", "Conflict", "PayloadTooLarge", "Unavailable"):
        assert issubclass(getattr(client, name), ServerError)
    assert issubclass(InvalidInput, ValueError)


def test_both_clients_have_the_same_methods_with_examples() -> None:
    for name in API:
        sync, asyn = getattr(ARTgridClient, name), getattr(AsyncARTgridClient, name)
        assert not inspect.iscoroutinefunction(sync), name
        assert inspect.iscoroutinefunction(asyn), name
        assert inspect.signature(sync) == inspect.signature(asyn), name
        for method in (sync, asyn):
            assert method.__doc__ and "Examples" in method.__doc__, name
    public = {n for n in dir(ARTgridClient) if not n.startswith("_")}
    assert public >= API


# Nothing listens on this port: an InvalidInput (not ConnectionFailed) proves the check happened before sending.
DEAD = "http://127.0.0.1:9"


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"objects": [("cube", 1.0)]}, "objects[0]"),
        ({"objects": [("cube", float("nan"), 1.0)]}, "objects[0]"),
        ({"objects": [{"type": "cube", "x": 1, "y": 2, "colour": "red"}]}, "objects[0]"),
        ({"objects": [("cube", 1, 2)], "image": b"\x89PNG\r\n\x1a\n"}, "exactly one"),
        ({}, "exactly one"),
        ({"image": b"GIF89a"}, "PNG"),
        ({"objects": [("cube", 1, 2)], "sequence": [3]}, "sequence"),
        ({"objects": [("cube", 1, 2)], "cell": "no/slash"}, "cell name"),
        ({"image": b"\x89PNG\r\n\x1a\n", "sequence": [0]}, "sequence"),
    ],
)
def test_bad_observations_are_refused_before_sending(kwargs: dict[str, object], fragment: str) -> None:
    with ARTgridClient(DEAD, token="", retries=0) as art, pytest.raises(InvalidInput) as info:
        art.observe(**kwargs)  # type: ignore[arg-type]
    assert info.value.status == 0
    assert fragment in info.value.message


def test_other_bad_arguments_are_refused_before_sending() -> None:
    with ARTgridClient(DEAD, token="", retries=0) as art:
        with pytest.raises(InvalidInput, match="frames"):
            art.demonstrate([])
        with pytest.raises(InvalidInput, match="category id"):
            art.category("c", -1)
        with pytest.raises(InvalidInput, match="config"):
            art.create_cell("c", {"ga1": {"vigilance": 2.0}})
        with pytest.raises(InvalidInput, match="cannot read"):
            art.import_cell("c", "/nonexistent/snapshot.npz")


def test_url_and_token_come_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ARTGRID_URL", "http://127.0.0.1:8123/")
    monkeypatch.setenv("ARTGRID_API_TOKEN", "from-env")
    with ARTgridClient() as art:
        assert art.url == "http://127.0.0.1:8123"
        assert art._http.headers["authorization"] == "Bearer from-env"
    with ARTgridClient("http://127.0.0.1:1", token="") as art:
        assert art.url == "http://127.0.0.1:1"
        assert "authorization" not in art._http.headers
    monkeypatch.delenv("ARTGRID_URL")
    with ARTgridClient() as art:
        assert art.url == "http://127.0.0.1:8000"


def test_a_url_without_scheme_is_refused() -> None:
    with pytest.raises(InvalidInput, match="URL"):
        ARTgridClient("localhost:8000")
