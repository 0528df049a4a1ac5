"""Operations endpoints: liveness and readiness (always open, no token) and Prometheus metrics.

The metrics name the cells (their observations and categories), so under ``--protect-reads`` they are a read like
any other and need the token (a Prometheus scrape job sends it with ``authorization: credentials_file``); without
``--protect-reads`` they are open.
"""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from fastapi.responses import JSONResponse
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from schemas.errors import NOT_READY, UNAUTHORIZED, openapi_responses
from service.api.deps import ReadAccess

__all__ = ["router"]

router = APIRouter(tags=["operations"])


@router.get("/healthz", summary="Liveness")
async def healthz() -> dict[str, str]:
    """200 while the process serves HTTP."""
    return {"status": "ok"}


@router.get(
    "/readyz",
    summary="Readiness",
    responses=openapi_responses(NOT_READY),
)
async def readyz(request: Request) -> Response:
    """200 once every cell is loaded, ``not_ready`` while starting or stopping."""
    if request.app.state.hub.ready:
        return JSONResponse({"status": "ready"})
    body = NOT_READY.reply("the service is starting or stopping")
    return JSONResponse(body.model_dump(exclude_none=True), status_code=NOT_READY.status)


@router.get(
    "/metrics",
    response_class=Response,
    responses={200: {"content": {"text/plain": {}}, "description": "Prometheus text format"},
               **openapi_responses(UNAUTHORIZED)},
    summary="Prometheus metrics",
)
async def metrics(request: Request, _: ReadAccess) -> Response:
    """Request counts and latencies by route template, observations by cell and mode, categories per level."""
    return Response(generate_latest(request.app.state.metrics.registry), media_type=CONTENT_TYPE_LATEST)
