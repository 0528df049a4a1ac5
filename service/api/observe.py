"""``POST /observe`` and ``POST /demonstrations``: JSON bodies or multipart uploads of images.

Both routes read the body themselves (one handler, two content types) and document both in the OpenAPI
schema. Learn mode needs the token when one is configured; recognize only with ``--protect-reads``.
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator
from typing import Any, TypeVar

from fastapi import APIRouter, Request, Response
from pydantic import BaseModel, ValidationError
from starlette.datastructures import FormData, UploadFile
from starlette.requests import ClientDisconnect

import schemas
from schemas import CELL_PATTERN, MAX_FRAMES
from schemas.errors import CELL_LIMIT, CELL_NOT_FOUND, PAYLOAD_TOO_LARGE, RATE_LIMITED, UNAUTHORIZED
from service.api.deps import BEARER_SECURITY, bearer, check_token, client_of, errors, forwarded, hub_for
from service.core import BadInput

_Body = TypeVar("_Body", bound=BaseModel)

__all__ = ["router"]

router = APIRouter(tags=["observe"])

_FORM_COMMON: dict[str, Any] = {
    "cell": {"type": "string", "pattern": CELL_PATTERN, "default": "default"},
    "mode": {"type": "string", "enum": ["learn", "recognize"], "default": "learn"},
}


def _body_doc(model: str, files: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {
        "security": BEARER_SECURITY,
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": f"#/components/schemas/{model}"}},
                "multipart/form-data": {
                    "schema": {
                        "type": "object",
                        "properties": {**_FORM_COMMON, **files},
                        "required": required,
                    }
                },
            },
        }
    }


def _validation_message(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors()[:20]:
        loc = ".".join(str(p) for p in err.get("loc", ()))
        parts.append(f"{loc}: {err.get('msg')}" if loc else str(err.get("msg")))
    return "; ".join(parts)


def _bad(exc: ValidationError) -> BadInput:
    return BadInput(_validation_message(exc)[:3900])


async def _upload_bytes(value: Any, field: str) -> tuple[bytes, str]:
    if not isinstance(value, UploadFile):
        raise BadInput(f"'{field}' must be a file upload")
    data = await value.read()
    kind = "image/jpeg" if (value.content_type or "").lower() in ("image/jpeg", "image/jpg") else "image/png"
    return data, kind


def _image(data: bytes, kind: str) -> schemas.ImageData:
    # model_construct: the bytes are raw, not base64; ImageData's own validation is for JSON bodies.
    return schemas.ImageData.model_construct(encoding=kind, data=data)


@contextlib.asynccontextmanager
async def _form(request: Request) -> AsyncIterator[FormData]:
    """The request's multipart form; its uploads' spooled files are closed when the block ends, whatever happens
    (their bytes are read by then)."""
    try:
        form = await request.form(max_files=MAX_FRAMES, max_fields=16)
    except ClientDisconnect:
        raise  # the client went away: not a malformed body (see service.api.app)
    except Exception as exc:  # multipart parse errors come in several classes
        raise BadInput(f"malformed multipart body: {exc}") from None
    try:
        yield form
    finally:
        await form.close()


def _json(reply: schemas.ObserveReply) -> Response:
    # The hub built and validated the reply already; serialising it here skips a second validation pass.
    return Response(reply.model_dump_json(), media_type="application/json")


def _is_multipart(request: Request) -> bool:
    return request.headers.get("content-type", "").lower().startswith("multipart/form-data")


def _check_json(request: Request) -> None:
    ctype = request.headers.get("content-type", "application/json").split(";")[0].strip().lower()
    if ctype not in ("application/json", ""):
        raise BadInput(f"unsupported content type {ctype!r}: send application/json or multipart/form-data")


async def _json_body(request: Request, model: type[_Body]) -> _Body:
    """The request's JSON body validated as ``model`` (a 422 naming the problem otherwise)."""
    _check_json(request)
    try:
        return model.model_validate_json(await request.body())
    except ValidationError as exc:
        raise _bad(exc) from None


@router.post(
    "/observe",
    response_model=schemas.ObserveReply,
    responses=errors(UNAUTHORIZED, CELL_NOT_FOUND, CELL_LIMIT, RATE_LIMITED, PAYLOAD_TOO_LARGE),
    summary="Learn from or recognize one scene (object list or image)",
    openapi_extra=_body_doc("Observation", {"image": {"type": "string", "format": "binary"}}, ["image"]),
)
async def observe(request: Request) -> Response:
    """One observation of a cell.

    JSON: a ``schemas.Observation``. Multipart: fields ``cell`` and ``mode`` and a file ``image`` (PNG or JPEG).
    The reply carries both levels' outcome, the objects seen, the offset to the registered frame and the
    assembly sequence stored with the Ga2 category. Learn mode replies only after the event is committed.
    """
    credentials = bearer(request)
    if _is_multipart(request):
        async with _form(request) as form:
            if "image" not in form:
                raise BadInput("multipart observation needs a file field 'image'")
            data, kind = await _upload_bytes(form["image"], "image")
            try:
                obs = schemas.Observation(
                    cell=str(form.get("cell", "default")), mode=str(form.get("mode", "learn")),  # type: ignore[arg-type]
                    image=_image(data, kind),
                )
            except ValidationError as exc:
                raise _bad(exc) from None
    else:
        obs = await _json_body(request, schemas.Observation)
    if (obs.mode == "learn" or request.app.state.protect_reads) and not forwarded(request, obs.cell):
        check_token(request, credentials)  # a forwarded one: the owner checks it, as its own REST API would
    return _json(await hub_for(request, obs.cell, credentials).observe(obs, source="rest", client=client_of(request)))


@router.post(
    "/demonstrations",
    response_model=schemas.ObserveReply,
    responses=errors(UNAUTHORIZED, CELL_NOT_FOUND, CELL_LIMIT, RATE_LIMITED, PAYLOAD_TOO_LARGE),
    summary="Learn an assembly shown frame by frame (the order of appearance becomes the sequence)",
    openapi_extra=_body_doc(
        "Demonstration",
        {"frames": {"type": "array", "items": {"type": "string", "format": "binary"}, "minItems": 1}},
        ["frames"],
    ),
)
async def demonstrate(request: Request) -> Response:
    """A demonstration: JSON ``schemas.Demonstration``, or multipart ``cell``, ``mode`` and files ``frames``."""
    credentials = bearer(request)
    if _is_multipart(request):
        async with _form(request) as form:
            uploads = form.getlist("frames")
            if not uploads:
                raise BadInput("multipart demonstration needs one or more file fields 'frames', in order")
            frames = []
            for i, item in enumerate(uploads):
                data, kind = await _upload_bytes(item, f"frames[{i}]")
                frames.append(schemas.Frame.model_construct(objects=None, image=_image(data, kind)))
            try:
                demo = schemas.Demonstration(
                    cell=str(form.get("cell", "default")), mode=str(form.get("mode", "learn")),  # type: ignore[arg-type]
                    frames=frames,
                )
            except ValidationError as exc:
                raise _bad(exc) from None
    else:
        demo = await _json_body(request, schemas.Demonstration)
    if (demo.mode == "learn" or request.app.state.protect_reads) and not forwarded(request, demo.cell):
        check_token(request, credentials)
    return _json(
        await hub_for(request, demo.cell, credentials).demonstrate(demo, source="rest", client=client_of(request))
    )
