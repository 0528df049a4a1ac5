"""Operations endpoints: liveness, readiness and Prometheus metrics (always open, no token)."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from fastapi.responses import JSONResponse
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from schemas.errors import NOT_READY, openapi_responses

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
    responses={200: {"content": {"text/plain": {}}, "description": "Prometheus text format"}},
    summary="Prometheus metrics",
)
async def metrics(request: Request) -> Response:
    """Request counts and latencies by route template, observations by cell and mode, categories per level."""
    return Response(generate_latest(request.app.state.metrics.registry), media_type=CONTENT_TYPE_LATEST)
