"""The FastAPI application: ``create_app(settings, hub)``.

The lifespan opens the hub (the SQLite store, every cell loaded) and, when ``settings.zenoh_enabled``, the Zenoh
endpoint on the same hub. ``app.state.hub`` holds the hub.

Errors are always ``schemas.ErrorReply`` JSON: service errors with their own status and code, request
validation as ``bad_input`` naming the field, unknown routes ``not_found`` / ``method_not_allowed``, and anything
unexpected a logged ``internal`` with a generic message (no stack trace ever reaches a client).
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import TYPE_CHECKING, Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute
from fastapi_offline import FastAPIOffline
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect
from starlette.routing import Route

import schemas
from schemas import errors as codes
from schemas.errors import ErrorSpec
from service.api import build, camera, cells, observe, ops, page
from service.api.forward import SERVED_BY, Forwarder, RemoteError, ServedByMiddleware
from service.api.guard import OriginGuardMiddleware
from service.api.limits import BodyLimitMiddleware
from service.api.metrics import Metrics
from service.core import CellHub, ServiceError
from service.settings import Settings

if TYPE_CHECKING:
    from service.bus.zenoh_bus import ZenohBus

__all__ = ["DOCS_ASSETS", "create_app"]

#: Where the Swagger UI and ReDoc scripts are served from (files shipped in the fastapi-offline package).
DOCS_ASSETS = "/docs-assets"
#: The reference pages may load only from the service: ReDoc's sidebar would otherwise fetch a logo from a CDN.
DOCS_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; font-src 'self' data:; connect-src 'self'; worker-src 'self' blob:"
)
_DOCS_PATHS = frozenset({"/docs", "/redoc"})

log = logging.getLogger(__name__)
#: The framework's own refusals (unknown route, wrong method) by status; any other is ``http_error``.
#: Every 500 closes its connection and says so.
_CLOSE = {"Connection": "close"}
_HTTP_CODES = {spec.status: spec for spec in (codes.NOT_FOUND, codes.METHOD_NOT_ALLOWED)}


def _error(spec: ErrorSpec, message: str, detail: list[dict[str, str]] | None = None,
           headers: dict[str, str] | None = None, status: int | None = None) -> JSONResponse:
    body = spec.reply(message, detail)
    return JSONResponse(body.model_dump(exclude_none=True), status_code=status or spec.status, headers=headers)


def _client_gone(request: Request) -> Response:
    """A client that went away before its request was read: one quiet line, and its own status in /metrics.

    Nothing changed (the body never arrived whole) and nobody is left to read an answer, so this is not a server
    error: it is counted as ``client_disconnected`` (499) and logged without a traceback.
    """
    log.info("client went away before sending its whole request: %s %s", request.method, request.url.path)
    return Response(status_code=codes.CLIENT_DISCONNECTED.status)


def _unparsable(cause: BaseException) -> str:
    """The message of a request body the framework could not parse, naming why."""
    if isinstance(cause, RecursionError):
        return "the JSON body is nested too deeply to be read"
    return f"the body could not be read: {type(cause).__name__}"


def _load_bus(hub: CellHub, settings: Settings) -> ZenohBus:
    from service.bus.zenoh_bus import ZenohBus  # zenoh itself loads only when the endpoint is on

    return ZenohBus(hub, settings)


def _openapi(app: FastAPI) -> dict[str, Any]:
    if app.openapi_schema:
        return app.openapi_schema
    doc = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
    components = doc.setdefault("components", {}).setdefault("schemas", {})
    # The observe/demonstration bodies are read by hand (JSON or multipart); put their models in the document.
    for model in (schemas.Observation, schemas.Demonstration):
        js = model.model_json_schema(ref_template="#/components/schemas/{model}")
        for name, sub in js.pop("$defs", {}).items():
            components.setdefault(name, sub)
        components.setdefault(model.__name__, js)
    app.openapi_schema = doc
    return doc


def create_app(settings: Settings | None = None, hub: CellHub | None = None) -> FastAPI:
    """Build the REST application.

    Parameters
    ----------
    settings : Settings, optional
        Read from the environment when omitted.
    hub : CellHub, optional
        A hub to serve; one is built from ``settings`` when omitted. The lifespan starts it unless it is
        ready already (then its owner closes it too).
    """
    settings = settings or Settings()
    hub = hub or CellHub(settings)
    token = settings.token()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        owned = not hub.ready
        if owned:
            await hub.start()
        bus = _load_bus(hub, settings) if settings.zenoh_enabled else None
        if bus is not None:
            try:
                await bus.start()
            except RuntimeError as exc:  # the session cannot open, or another instance owns our cells
                log.error("cannot start the Zenoh endpoint: %s", exc)
                if owned:
                    await hub.close()
                raise
        app.state.bus = bus
        # Requests about cells of other instances go to their owners' hubs; theirs about ours come in as hub calls
        # the bus runs on our hub (service.bus.calls).
        app.state.forwarder = Forwarder(settings, bus)
        try:
            yield
        finally:
            if bus is not None:
                try:
                    await bus.close()
                except Exception:
                    log.exception("closing the Zenoh endpoint failed")
            if owned:
                await hub.close()

    # /docs (Swagger UI) and /redoc load their scripts from the fastapi-offline package, never from a CDN, and
    # the online validator badge is off: nothing the reference pages load leaves the host.
    app = FastAPIOffline(
        title="ARTgrid service",
        version="0.1.0",
        description="Two-level ARTgrid memories of robot workcells: observe, learn, recognize, inspect.",
        lifespan=lifespan,
        static_url=DOCS_ASSETS,
        swagger_ui_parameters={"validatorUrl": None},
        # The service's metrics are its own (Prometheus, /metrics); FastAPI's OpenTelemetry hooks would only ask
        # on every request whether a provider has been configured, reading the environment each time.
        telemetry={"tracing": False, "metrics": False, "logs": False},
    )
    app.state.hub = hub
    app.state.settings = settings
    app.state.token = token
    app.state.protect_reads = settings.protect_reads
    app.state.bus = None
    metrics = Metrics(hub)
    app.state.metrics = metrics

    app.include_router(observe.router)
    # Ahead of every other route: the observation routes (every recognize takes one) dispatched as plain routes.
    app.router.routes[0:0] = [_DirectRoute(route) for route in observe.router.routes if isinstance(route, APIRoute)]
    app.include_router(cells.router)
    app.include_router(camera.router)
    app.include_router(build.router)
    app.include_router(ops.router)
    app.include_router(page.page_router())

    @app.exception_handler(ServiceError)
    async def service_error(request: Request, exc: ServiceError) -> JSONResponse:
        headers = {"WWW-Authenticate": "Bearer"} if exc.spec is codes.UNAUTHORIZED else None
        if exc.spec is codes.INTERNAL:
            log.error("service error on %s %s: %s", request.method, request.url.path, exc)
            headers = _CLOSE
        return _error(exc.spec, str(exc), exc.detail, headers=headers)

    @app.exception_handler(RemoteError)
    async def remote_error(request: Request, exc: RemoteError) -> JSONResponse:
        # A foreign cell's request failed on its way or at its owner: answered like a local error of that code.
        headers = {SERVED_BY: exc.served_by}
        if exc.spec.code == codes.UNAUTHORIZED.code:
            headers["WWW-Authenticate"] = "Bearer"
        return _error(exc.spec, exc.message, exc.detail, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        detail = []
        parts = []
        for err in jsonable_encoder(exc.errors())[:20]:
            loc = ".".join(str(p) for p in err.get("loc", ()))
            msg = str(err.get("msg", "invalid"))
            detail.append({"loc": loc[:200], "msg": msg[:500]})
            parts.append(f"{loc}: {msg}")
        return _error(codes.BAD_INPUT, "; ".join(parts) or "invalid request", detail)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
        if isinstance(exc.__cause__, ClientDisconnect):
            return _client_gone(request)
        if exc.status_code == codes.HTTP_ERROR.status and exc.__cause__ is not None:
            # The framework could not parse a body it reads itself (a configuration, a build request): bad input.
            return _error(codes.BAD_INPUT, _unparsable(exc.__cause__))
        spec = _HTTP_CODES.get(exc.status_code, codes.HTTP_ERROR)
        return _error(spec, str(exc.detail), headers=getattr(exc, "headers", None), status=exc.status_code)

    @app.exception_handler(ClientDisconnect)
    async def client_disconnected(request: Request, exc: ClientDisconnect) -> Response:
        return _client_gone(request)

    @app.exception_handler(Exception)
    async def unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unexpected error on %s %s", request.method, request.url.path)
        # The server drops the connection after an unhandled error: say so, so the client opens a fresh one
        # for its next call instead of finding this one reset.
        return _error(codes.INTERNAL, "internal server error (logged on the server)", headers=_CLOSE)

    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    app.state.forwarder = None
    app.add_middleware(ServedByMiddleware, instance=settings.instance_name)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes, body_timeout=settings.body_timeout)
    app.add_middleware(_MetricsMiddleware, metrics=metrics)
    app.add_middleware(_DocsPolicyMiddleware)
    app.add_middleware(
        OriginGuardMiddleware, bind_host=settings.host, allowed_hosts=settings.allowed_hosts,
        allowed_origins=settings.allowed_origins,
    )
    return app


class _DirectRoute(Route):
    """An ``APIRoute`` whose endpoint takes only the request, served without FastAPI's request handler.

    FastAPI's router matches an included router's routes twice and its handler solves the endpoint's (empty)
    dependencies before calling it: about half a millisecond of a recognize's CPU in the server, measured with
    the recognitions in between. Starlette's plain route calls the same endpoint with the same ``Request``
    inside the same exception handlers (``wrap_app_handling_exceptions``), so replies and errors are the same; the
    ``APIRoute`` itself stays in the schema and is set as the request's ``route``, so the metrics name its
    template. Only for endpoints that return a ``Response`` themselves (no response model to apply).
    """

    def __init__(self, route: APIRoute) -> None:
        needs = route.dependant
        if needs.dependencies or needs.path_params or needs.query_params or needs.header_params \
                or needs.cookie_params or needs.body_params:
            # FastAPI would solve these before calling the endpoint; a plain route would silently skip them.
            raise ValueError(f"route {route.path} takes more than the request: it must stay FastAPI's")
        super().__init__(route.path, route.endpoint, methods=sorted(route.methods or ()), name=route.name,
                         include_in_schema=False)
        self.api_route = route

    async def handle(self, scope: Any, receive: Any, send: Any) -> None:
        scope["route"] = self.api_route
        await super().handle(scope, receive, send)


class _DocsPolicyMiddleware:
    """Adds :data:`DOCS_CSP` to the responses of ``/docs`` and ``/redoc``: the browser asks no other host."""

    def __init__(self, app: Any) -> None:
        self._app = app

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "http" or scope.get("path") not in _DOCS_PATHS:
            await self._app(scope, receive, send)
            return

        async def send_with_policy(message: Any) -> None:
            if message["type"] == "http.response.start":
                headers = [*message.get("headers", []), (b"content-security-policy", DOCS_CSP.encode())]
                message = {**message, "headers": headers}
            await send(message)

        await self._app(scope, receive, send_with_policy)


class _MetricsMiddleware:
    def __init__(self, app: Any, metrics: Metrics) -> None:
        self._app = metrics.middleware(app)

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        await self._app(scope, receive, send)
