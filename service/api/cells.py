"""Cells and their memories: list, create, read, delete, reset, categories, prototypes, export and import."""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import APIRouter, Body, Path, Query, Request, Response
from pydantic import BeforeValidator

import schemas
from schemas import CATEGORY_ID_PATTERN, CELL_PATTERN
from schemas.errors import (
    CATEGORY_NOT_FOUND,
    CELL_EXISTS,
    CELL_LIMIT,
    CELL_NOT_FOUND,
    PAYLOAD_TOO_LARGE,
    RATE_LIMITED,
    UNAUTHORIZED,
)
from service.api.deps import CellHubFor, Hub, ReadAccess, WriteAccess, client_of, errors

__all__ = ["router"]

router = APIRouter(prefix="/cells", tags=["cells"])

CellPath = Annotated[str, Path(pattern=CELL_PATTERN, description="Cell name", max_length=64)]


def _category_id(value: object) -> object:
    # Before int parsing, which would take '+1', ' 1' and '1_0' for ids.
    if isinstance(value, str) and not re.fullmatch(CATEGORY_ID_PATTERN, value):
        raise ValueError(f"a category id is 1-10 ASCII digits, got {value[:40]!r}")
    return value


CategoryPath = Annotated[int, BeforeValidator(_category_id), Path(ge=0, le=2**31 - 1, description="Category id")]
SNAPSHOT_MEDIA = "application/vnd.artgrid.cell+npz"
_LIST_ERRORS = errors(UNAUTHORIZED, forwarded=False)
_CELL_ERRORS = errors(UNAUTHORIZED, CELL_NOT_FOUND)
_CATEGORY_ERRORS = errors(UNAUTHORIZED, CELL_NOT_FOUND, CATEGORY_NOT_FOUND)


@router.get("", response_model=list[schemas.CellInfo], responses=_LIST_ERRORS, summary="List the cells")
async def list_cells(request: Request, hub: Hub, credentials: ReadAccess) -> list[schemas.CellInfo]:
    """Every cell with its category counts, log size, configuration and owner: this instance's, and with the Zenoh
    endpoint those of every other live instance too."""
    forwarder = request.app.state.forwarder
    if forwarder is None:
        return await hub.cells()
    return await forwarder.cells(await hub.cells(), credentials.credentials if credentials else None)  # type: ignore[no-any-return]


@router.post(
    "/{cell}",
    status_code=201,
    response_model=schemas.CellInfo,
    responses=errors(UNAUTHORIZED, CELL_NOT_FOUND, CELL_EXISTS, CELL_LIMIT, RATE_LIMITED),
    summary="Create a cell with a configuration",
)
async def create_cell(
    request: Request, cell: CellPath, hub: CellHubFor, _: WriteAccess,
    config: Annotated[schemas.CellConfig | None, Body()] = None,
) -> schemas.CellInfo:
    """Create an empty cell; omitted configuration fields take the network's defaults. 409 if it exists."""
    return await hub.create_cell(cell, config or schemas.CellConfig(), client=client_of(request))


@router.get("/{cell}", response_model=schemas.CellInfo, responses=_CELL_ERRORS, summary="One cell")
async def get_cell(cell: CellPath, hub: CellHubFor, _: ReadAccess) -> schemas.CellInfo:
    """The cell's category counts, number of learning events and configuration."""
    return await hub.cell(cell)


@router.delete(
    "/{cell}", status_code=204, response_class=Response, responses=_CELL_ERRORS, summary="Delete a cell"
)
async def delete_cell(cell: CellPath, hub: CellHubFor, _: WriteAccess) -> Response:
    """Delete the cell, its memory and its observation log."""
    await hub.delete_cell(cell)
    return Response(status_code=204)


@router.post(
    "/{cell}/reset", response_model=schemas.CellInfo, responses=_CELL_ERRORS, summary="Forget a cell's memory"
)
async def reset_cell(cell: CellPath, hub: CellHubFor, _: WriteAccess) -> schemas.CellInfo:
    """Empty the memory and the log; the configuration stays."""
    return await hub.reset_cell(cell)


@router.get(
    "/{cell}/categories",
    response_model=schemas.CategoryTree,
    responses=_CELL_ERRORS,
    summary="The Ga1 -> Ga2 category tree",
)
async def categories(cell: CellPath, hub: CellHubFor, _: ReadAccess) -> schemas.CategoryTree:
    """Every category with its count, MTO and (Ga2) stored assembly sequence, as a Ga1 -> Ga2 tree."""
    return await hub.categories(cell)


@router.get(
    "/{cell}/categories/{id}",
    response_model=schemas.CategoryInfo,
    responses=_CATEGORY_ERRORS,
    summary="One category",
)
async def category(
    cell: CellPath, id: CategoryPath, hub: CellHubFor, _: ReadAccess
) -> schemas.CategoryInfo:
    """One category of the cell."""
    return await hub.category(cell, id)


@router.get(
    "/{cell}/categories/{id}/prototype.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}, "description": "Grey PNG, white = activity 1"}, **_CATEGORY_ERRORS},
    summary="A category's prototype as a picture",
)
async def prototype(cell: CellPath, id: CategoryPath, hub: CellHubFor, _: ReadAccess) -> Response:
    """The category's weights as an 8-bit grey PNG of the grid's size."""
    return Response(await hub.prototype_png(cell, id), media_type="image/png")


@router.get(
    "/{cell}/export",
    response_class=Response,
    responses={200: {"content": {SNAPSHOT_MEDIA: {}}, "description": "The snapshot"}, **_CELL_ERRORS},
    summary="Export a cell as a portable snapshot",
)
async def export(cell: CellPath, hub: CellHubFor, _: ReadAccess) -> Response:
    """A numpy ``.npz`` (no pickle) with the network arrays and a JSON member: format version, configuration,
    category metadata and the observation log."""
    data = await hub.export_cell(cell)
    return Response(
        data, media_type=SNAPSHOT_MEDIA, headers={"content-disposition": f'attachment; filename="{cell}.artgrid.npz"'}
    )


@router.post(
    "/{cell}/import",
    response_model=schemas.CellInfo,
    responses=errors(UNAUTHORIZED, CELL_NOT_FOUND, CELL_EXISTS, CELL_LIMIT, RATE_LIMITED, PAYLOAD_TOO_LARGE),
    summary="Import a snapshot into a cell",
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}},
        }
    },
)
async def import_(
    cell: CellPath,
    request: Request,
    hub: CellHubFor,
    _: WriteAccess,
    replace: Annotated[bool, Query(description="Overwrite an existing cell")] = False,
) -> schemas.CellInfo:
    """Load a snapshot made by export (raw bytes as the body). It is validated fully before anything changes;
    409 if the cell exists and ``replace`` is false."""
    return await hub.import_cell(cell, await request.body(), replace=replace, client=client_of(request))
