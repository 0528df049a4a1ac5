"""Build orders: ``POST /cells/{cell}/build`` plans one and sends it to the bridge; ``GET .../builds/{id}``
follows it.

The planning is the hub's (:meth:`service.core.CellHub.plan_build`); the order goes to the bridge as a put on
``artgrid/<cell>/build`` through the Zenoh endpoint, and the bridge's events (``artgrid/<cell>/arm/events``) come
back into the status. A request that sends an order to the bridge needs the token (it moves a robot); one that
only plans (``"publish": false``) is a read.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Path, Request

import schemas
from schemas import CELL_PATTERN
from schemas import errors as codes
from service.api.deps import CellHubFor, Credentials, ReadAccess, check_token, errors, forwarded
from service.api.forward import resolved

__all__ = ["router"]

router = APIRouter(prefix="/cells", tags=["build"])

CellPath = Annotated[str, Path(pattern=CELL_PATTERN, description="Cell name", max_length=64)]
OrderPath = Annotated[str, Path(pattern=schemas.build.ORDER_ID_PATTERN, description="Build order id")]


@router.post(
    "/{cell}/build",
    response_model=schemas.BuildOrder,
    responses=errors(
        codes.UNAUTHORIZED,
        codes.CELL_NOT_FOUND,
        codes.UNKNOWN_CATEGORY,
        codes.NO_SEQUENCE,
        codes.PARTS_MISSING,
        codes.OUT_OF_WORKSPACE,
        codes.PAYLOAD_TOO_LARGE,
        codes.NO_BRIDGE_LINK,
    ),
    summary="Plan a build order and send it to the robot bridge",
)
async def build(
    cell: CellPath,
    request: Request,
    hub: CellHubFor,
    credentials: Credentials,
    body: Annotated[schemas.BuildRequest, Body()],
) -> schemas.BuildOrder:
    """Plan how to build a learned structure from loose parts, publish the order on ``artgrid/<cell>/build`` for
    the bridge (unless ``publish`` is false) and return it; follow it at ``GET /cells/{cell}/builds/{order_id}``.

    The structure is a Ga2 ``category`` or a scene (``objects``/``image``) recognized first; the parts an object
    list or an image of the supply area. Refused, with memory unchanged: ``unknown_category``, ``no_sequence``,
    ``parts_missing`` (the message names the short types), ``out_of_workspace``.
    """
    if (body.publish or request.app.state.protect_reads) and not forwarded(request, cell):
        check_token(request, credentials)
    return await hub.plan_build(cell, body)


@router.get(
    "/{cell}/builds/{order_id}",
    response_model=schemas.BuildStatus,
    responses=errors(codes.UNAUTHORIZED, codes.CELL_NOT_FOUND, codes.BUILD_NOT_FOUND),
    summary="How far a build order got",
)
async def build_status(
    cell: CellPath, order_id: OrderPath, hub: CellHubFor, _: ReadAccess
) -> schemas.BuildStatus:
    """State (``sent``, ``accepted``, ``running``, ``done``, ``failed``, ``aborted``), steps done, the error and
    the bridge's latest events for an order planned by this service."""
    return await resolved(hub.build_status(cell, order_id))
