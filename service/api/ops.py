"""Operations endpoints: liveness, readiness and Prometheus metrics (always open, no token)."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from fastapi.responses import JSONResponse
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from schemas import ErrorReply

__all__ = ["router"]

router = APIRouter(tags=["operations"])


@router.get("/healthz", summary="Liveness")
async def healthz() -> dict[str, str]:
    """200 while the process serves HTTP."""
    return {"status": "ok"}


@router.get(
    "/readyz",
    summary="Readiness",
    responses={503: {"model": ErrorReply, "description": "Starting or stopping"}},
)
async def readyz(request: Request) -> Response:
    """200 once every cell is loaded, 503 while starting or stopping."""
    if request.app.state.hub.ready:
        return JSONResponse({"status": "ready"})
    return JSONResponse(
        ErrorReply(error="not_ready", message="the service is starting or stopping").model_dump(exclude_none=True),
        status_code=503,
    )


@router.get(
    "/metrics",
    response_class=Response,
    responses={200: {"content": {"text/plain": {}}, "description": "Prometheus text format"}},
    summary="Prometheus metrics",
)
async def metrics(request: Request) -> Response:
    """Request counts and latencies by route template, observations by cell and mode, categories per level."""
    return Response(generate_latest(request.app.state.metrics.registry), media_type=CONTENT_TYPE_LATEST)
