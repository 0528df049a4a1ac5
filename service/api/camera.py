"""A cell's camera: calibration from a marker image, the empty-table image, the confidence threshold.

The images are the raw request body (``image/png`` or ``image/jpeg``), as a camera would hand them over.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Query, Request

import schemas
from schemas.errors import CELL_NOT_FOUND, PAYLOAD_TOO_LARGE, UNAUTHORIZED
from service.api.cells import CellPath
from service.api.deps import CellHubFor, ReadAccess, WriteAccess, client_of, errors
from service.core.errors import BadInput

__all__ = ["router"]

router = APIRouter(prefix="/cells", tags=["camera"])

_IMAGE_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "image/png": {"schema": {"type": "string", "format": "binary"}},
            "image/jpeg": {"schema": {"type": "string", "format": "binary"}},
        },
    }
}
_WRITE_ERRORS = errors(UNAUTHORIZED, CELL_NOT_FOUND, PAYLOAD_TOO_LARGE)


async def _image(request: Request) -> bytes:
    data = await request.body()
    if not data:
        raise BadInput("the request body must be the image (PNG or JPEG bytes); it is empty")
    return data


@router.get(
    "/{cell}/camera",
    response_model=schemas.CameraInfo,
    responses=errors(UNAUTHORIZED, CELL_NOT_FOUND),
    summary="The cell's camera setup",
)
async def camera(cell: CellPath, hub: CellHubFor, _: ReadAccess) -> schemas.CameraInfo:
    """Calibration (homography, where the workspace corners are in the image), empty-table image, threshold."""
    return await hub.camera(cell)


@router.put(
    "/{cell}/camera",
    response_model=schemas.CameraInfo,
    responses=errors(UNAUTHORIZED, CELL_NOT_FOUND),
    summary="Change the confidence threshold, or forget the calibration or the empty-table image",
)
async def set_camera(
    cell: CellPath, hub: CellHubFor, _: WriteAccess, settings: Annotated[schemas.CameraSettings, Body()]
) -> schemas.CameraInfo:
    """Objects detected below ``min_confidence`` are doubtful: an image to learn that holds one is refused."""
    return await hub.set_camera_settings(cell, settings)


@router.post(
    "/{cell}/calibration",
    response_model=schemas.CameraInfo,
    responses=_WRITE_ERRORS,
    summary="Calibrate the cell's camera from an image of its four ArUco markers",
    openapi_extra=_IMAGE_BODY,
)
async def calibrate(
    cell: CellPath,
    request: Request,
    hub: CellHubFor,
    _: WriteAccess,
    markers: Annotated[
        str | None,
        Query(max_length=2000, description="layout 'ID:X,Y ID:X,Y ...' (marker centres, workspace units)"),
    ] = None,
    marker_size: Annotated[float | None, Query(gt=0, le=10000, description="marker side, units")] = None,
    dry_run: Annotated[bool, Query(description="report the fit without storing it")] = False,
) -> schemas.CameraInfo:
    """Every later image of the cell (REST, Zenoh, demonstrations, supply images) goes through the stored fit.

    The default layout is 24-unit markers 0-3 centred at (-18, -18), (218, -18), (218, 218), (-18, 218), just
    outside the corners of the 200 x 200 workspace. A missing cell is created.
    """
    from service.perception.errors import CalibrationError
    from service.perception.markers import parse_layout

    layout = None
    if markers is not None:
        try:
            layout = parse_layout(markers)
        except CalibrationError as exc:
            raise BadInput(f"markers: {exc}") from None
    return await hub.calibrate(
        cell, await _image(request), layout, marker_size, dry_run=dry_run, client=client_of(request)
    )


@router.post(
    "/{cell}/background",
    response_model=schemas.CameraInfo,
    responses=_WRITE_ERRORS,
    summary="Store the cell's empty-table image",
    openapi_extra=_IMAGE_BODY,
)
async def background(cell: CellPath, request: Request, hub: CellHubFor, _: WriteAccess) -> schemas.CameraInfo:
    """The table as the camera sees it with no blocks on it; detection then tells blocks from this image (grain,
    mats and fixed shadows are table). Refused if it shows objects. A missing cell is created."""
    return await hub.set_background(cell, await _image(request), client=client_of(request))
