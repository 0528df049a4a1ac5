"""The shortcuts of the recognize path answer exactly as the longer ways they skip.

- A recognition that is the only observation being answered runs on the event loop; one answered beside others
  runs in a worker thread (``CellHub._recognize``): both give the same reply.
- ``POST /observe`` and ``POST /demonstrations`` are dispatched as plain routes ahead of FastAPI's router
  (``service.api.app._DirectRoute``): status, headers, body and the metrics' route are those of the FastAPI route.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi import Depends, FastAPI, Request
from fastapi.routing import APIRoute

import schemas
from service.api import app as app_module
from service.core import CellHub
from service.settings import Settings

ARCH = [
    schemas.ObjectPose(type="cube", x=80.0, y=110.0),
    schemas.ObjectPose(type="cube", x=120.0, y=110.0),
    schemas.ObjectPose(type="beam", x=100.0, y=90.0),
]
TOWER = [schemas.ObjectPose(type="cube", x=60.0, y=60.0), schemas.ObjectPose(type="prism", x=60.0, y=40.0)]


def test_recognize_alone_and_beside_a_learn_give_the_same_reply(tmp_path: Path, monkeypatch: Any) -> None:
    async def scenario() -> None:
        hub = CellHub(Settings(data_dir=tmp_path, zenoh_enabled=False))
        await hub.start()
        try:
            await hub.observe(schemas.Observation(cell="c", objects=ARCH))
            await hub.observe(schemas.Observation(cell="c", objects=TOWER))
            probe = schemas.Observation(cell="c", mode="recognize", objects=ARCH)
            cell = hub._cells["c"]
            in_threads: list[int] = []
            threaded: Callable[..., Awaitable[Any]] = cell.read

            async def counted(fn: Any) -> Any:
                in_threads.append(1)
                return await threaded(fn)

            monkeypatch.setattr(cell, "read", counted)
            alone = await hub.observe(probe)
            assert in_threads == []  # answered on the event loop
            # A learn on another cell is in flight (it waits for its render and commit): the recognition takes a thread.
            learned, beside = await asyncio.gather(
                hub.observe(schemas.Observation(cell="other", objects=TOWER)), hub.observe(probe)
            )
            assert in_threads == [1]
            assert learned.mode == "learn" and beside.model_dump_json() == alone.model_dump_json()
            assert alone.recognized and alone.ga2.category is not None
        finally:
            await hub.close()

    asyncio.run(scenario())


def _without_direct_routes(app: Any) -> Any:
    app.router.routes[:] = [r for r in app.router.routes if not isinstance(r, app_module._DirectRoute)]
    return app


def _metric_lines(text: str) -> list[str]:
    return sorted(line for line in text.splitlines() if line.startswith("artgrid_http_requests_total"))


@pytest.mark.parametrize("token", [None, "sekret"])
def test_direct_observation_routes_answer_as_the_fastapi_routes(tmp_path: Path, token: str | None) -> None:
    ok = json.dumps({"cell": "c", "mode": "recognize", "objects": [o.model_dump() for o in ARCH]})
    demo = json.dumps({"cell": "c", "mode": "recognize", "frames": [{"objects": [ARCH[0].model_dump()]},
                                                                     {"objects": [o.model_dump() for o in ARCH]}]})
    form = {"cell": "c", "mode": "recognize"}
    requests: list[tuple[str, str, dict[str, Any]]] = [
        ("POST", "/observe", {"content": ok, "headers": {"content-type": "application/json"}}),
        ("POST", "/demonstrations", {"content": demo, "headers": {"content-type": "application/json"}}),
        ("POST", "/observe", {"content": "{not json", "headers": {"content-type": "application/json"}}),
        ("POST", "/observe", {"content": ok.replace('"c"', '"nope"'), "headers": {"content-type": "application/json"}}),
        ("POST", "/observe", {"content": ok, "headers": {"content-type": "text/plain"}}),
        ("POST", "/observe", {"data": form, "files": {"other": ("a.png", b"x", "image/png")}}),
        ("POST", "/demonstrations", {"data": form}),
        ("GET", "/observe", {}),
        ("PUT", "/demonstrations", {}),
    ]

    if token is not None:  # refused, so memory stays as it was for the second app
        requests.append(("POST", "/observe", {"content": ok.replace("recognize", "learn"),
                                              "headers": {"authorization": "Bearer no"}}))

    async def scenario() -> None:
        settings = Settings(data_dir=tmp_path, zenoh_enabled=False, api_token=token)
        hub = CellHub(settings)
        await hub.start()
        try:
            await hub.observe(schemas.Observation(cell="c", objects=ARCH))
            direct = app_module.create_app(settings, hub)
            assert any(isinstance(r, app_module._DirectRoute) for r in direct.router.routes)
            plain = _without_direct_routes(app_module.create_app(settings, hub))
            answers: dict[str, list[tuple[int, list[tuple[str, str]], bytes]]] = {"direct": [], "plain": []}
            for name, app in (("direct", direct), ("plain", plain)):
                transport = httpx.ASGITransport(app=app)
                async with httpx.AsyncClient(transport=transport, base_url="http://127.0.0.1:8000") as client:
                    for method, path, kwargs in requests:
                        r = await client.request(method, path, **kwargs)
                        answers[name].append((r.status_code, sorted(r.headers.items()), r.content))
                    metrics = (await client.get("/metrics", headers={"authorization": f"Bearer {token}"})).text
                    answers[name].append((0, [], "\n".join(_metric_lines(metrics)).encode()))
            statuses = [a[0] for a in answers["direct"]]
            assert statuses[:2] == [200, 200] and 405 in statuses and 422 in statuses and 404 in statuses
            assert answers["direct"] == answers["plain"]
            assert b'route="/observe",status="200"' in answers["direct"][-1][2]
        finally:
            await hub.close()

    asyncio.run(scenario())


def test_a_route_that_needs_more_than_the_request_is_never_served_directly() -> None:
    # A plain route would skip what FastAPI solves before the endpoint (a dependency, a parameter): refused.
    async def token(request: Request) -> str:
        return "t"

    api = FastAPI()

    @api.post("/with-dependency")
    async def needs_dependency(request: Request, got: str = Depends(token)) -> dict[str, str]:
        return {"got": got}

    @api.post("/with-query")
    async def needs_query(request: Request, limit: int = 3) -> dict[str, int]:
        return {"limit": limit}

    @api.post("/request-only")
    async def request_only(request: Request) -> dict[str, str]:
        return {}

    routes = {r.path: r for r in api.routes if isinstance(r, APIRoute)}
    for path in ("/with-dependency", "/with-query"):
        with pytest.raises(ValueError, match="must stay FastAPI's"):
            app_module._DirectRoute(routes[path])
    assert app_module._DirectRoute(routes["/request-only"]).api_route is routes["/request-only"]
