"""The error codes of the service: one table of (code, HTTP status, retryable) that every process reads.

An error crosses a process boundary as ``schemas.ErrorReply(error=<code>, message=...)``. The service core raises
it with its code, the REST layer answers with the code's status, forwarding maps an owner's Zenoh error reply back
to that status, both clients pick their exception from it and retry only codes marked ``retryable``, and the
OpenAPI document lists the statuses a route may give from here. Nothing outside ``schemas`` spells a code or its
status (a test holds every module to that); a new code is one line in :data:`ERRORS`.

>>> ERRORS["cell_not_found"].status, ERRORS["cell_not_found"].retryable
(404, False)
>>> status_of("queue_full"), status_of("a code from a newer service")
(503, 500)
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from types import MappingProxyType
from typing import Final, NamedTuple

from schemas._types import MAX_MESSAGE
from schemas.observe import ErrorReply

__all__ = [
    "AMBIGUOUS_SCENE",
    "BAD_INPUT",
    "BAD_OWNER_REPLY",
    "BUILD_NOT_FOUND",
    "CATEGORY_NOT_FOUND",
    "CELL_EXISTS",
    "CELL_LIMIT",
    "CELL_NOT_FOUND",
    "CELL_QUARANTINED",
    "CLIENT_DISCONNECTED",
    "ERRORS",
    "HOST_REFUSED",
    "HTTP_ERROR",
    "IMAGES_BUSY",
    "INTERNAL",
    "INVALID_TOKEN_FILE",
    "INVALID_URL",
    "MAX_MESSAGE",
    "METHOD_NOT_ALLOWED",
    "NOT_FOUND",
    "NOT_READY",
    "NO_BRIDGE",
    "NO_BRIDGE_LINK",
    "NO_OWNER",
    "NO_SEQUENCE",
    "ORIGIN_REFUSED",
    "OUT_OF_WORKSPACE",
    "OWNER_UNAVAILABLE",
    "PARTS_MISSING",
    "PAYLOAD_TOO_LARGE",
    "QUEUE_FULL",
    "RATE_LIMITED",
    "REQUEST_TIMEOUT",
    "STORE_UNAVAILABLE",
    "UNAUTHORIZED",
    "UNKNOWN_CATEGORY",
    "VALIDATION_ERROR",
    "ErrorSpec",
    "openapi_responses",
    "retryable",
    "spec_of",
    "status_of",
]


class ErrorSpec(NamedTuple):
    """One error code of the wire contract.

    Attributes
    ----------
    code : str
        The ``ErrorReply.error`` value (machine-readable, stable).
    status : int
        The HTTP status REST answers it with (and forwarding and the Zenoh client map it to).
    retryable : bool
        Whether the same request may succeed if sent again unchanged (the instance is busy, starting or
        its owner is away); the clients retry only these, and only for calls that leave memory unchanged.
    summary : str
        One line for the OpenAPI document.
    """

    code: str
    status: int
    retryable: bool
    summary: str

    def reply(self, message: str, detail: list[dict[str, str]] | None = None) -> ErrorReply:
        """The ErrorReply of this code (``message`` cut to the reply's limit)."""
        return ErrorReply(error=self.code, message=message[:MAX_MESSAGE], detail=detail)

    def body(self, message: str, detail: list[dict[str, str]] | None = None) -> bytes:
        """The ErrorReply of this code as the JSON bytes every transport sends."""
        return self.reply(message, detail).model_dump_json(exclude_none=True).encode()


BAD_INPUT: Final = ErrorSpec("bad_input", 422, False, "Bad input (the message names the problem)")
# The client's own refusals, raised before anything is sent (the exception's status is then 0).
VALIDATION_ERROR: Final = ErrorSpec(
    "validation_error", 422, False, "The client refused the input before sending it"
)
INVALID_URL: Final = ErrorSpec("invalid_url", 422, False, "The client was given a service URL it cannot use")
INVALID_TOKEN_FILE: Final = ErrorSpec("invalid_token_file", 422, False, "The client cannot read its token file")
UNAUTHORIZED: Final = ErrorSpec("unauthorized", 401, False, "Missing or wrong bearer token")
CELL_NOT_FOUND: Final = ErrorSpec("cell_not_found", 404, False, "Unknown cell")
CATEGORY_NOT_FOUND: Final = ErrorSpec("category_not_found", 404, False, "Unknown category")
NOT_FOUND: Final = ErrorSpec("not_found", 404, False, "No such route or page asset")
METHOD_NOT_ALLOWED: Final = ErrorSpec(
    "method_not_allowed", 405, False, "The route does not take this method"
)
#: Any other refusal of the HTTP layer; REST answers with the status that layer chose, this is the fallback.
HTTP_ERROR: Final = ErrorSpec("http_error", 400, False, "The HTTP request itself was refused")
CELL_EXISTS: Final = ErrorSpec("cell_exists", 409, False, "The cell exists already")
PAYLOAD_TOO_LARGE: Final = ErrorSpec(
    "payload_too_large", 413, False, "Body or image over the limit"
)
NOT_READY: Final = ErrorSpec("not_ready", 503, True, "The instance is starting or stopping")
QUEUE_FULL: Final = ErrorSpec(
    "queue_full", 503, True, "Too many observations of the cell are waiting"
)
STORE_UNAVAILABLE: Final = ErrorSpec(
    "store_unavailable", 503, True,
    "The store refused a write (disk full) or could not answer (database down); nothing changed",
)
NO_OWNER: Final = ErrorSpec("no_owner", 503, True, "No live instance owns the cell")
OWNER_UNAVAILABLE: Final = ErrorSpec(
    "owner_unavailable", 503, True, "The instance owning the cell did not answer"
)
BAD_OWNER_REPLY: Final = ErrorSpec(
    "bad_owner_reply", 502, True, "The instance owning the cell sent an unreadable reply"
)
INTERNAL: Final = ErrorSpec("internal", 500, False, "Unexpected error (logged)")
# The boundary: requests from web pages elsewhere and host names this service does not answer to.
ORIGIN_REFUSED: Final = ErrorSpec(
    "origin_refused", 403, False, "A web page of another origin may not change memory (see --allowed-origin)"
)
REQUEST_TIMEOUT: Final = ErrorSpec(
    "request_timeout", 408, False, "The request body did not arrive in time (see --body-timeout)"
)
CELL_LIMIT: Final = ErrorSpec(
    "cell_limit", 409, False, "The instance holds as many cells as it may (see --max-cells)"
)
RATE_LIMITED: Final = ErrorSpec(
    "rate_limited", 429, True, "Too many new cells from this client in a short time (see --cell-creations-per-minute)"
)
#: Never sent (nobody is left to read it): the outcome /metrics counts for a client that went away mid-request.
CLIENT_DISCONNECTED: Final = ErrorSpec(
    "client_disconnected", 499, False, "The client went away before its request was read (counted, not answered)"
)
CELL_QUARANTINED: Final = ErrorSpec(
    "cell_quarantined", 503, False, "The cell's stored memory could not be loaded (the message names the row)"
)
IMAGES_BUSY: Final = ErrorSpec(
    "images_busy", 429, True, "Too many images are waiting to be decoded; try again shortly"
)
HOST_REFUSED: Final = ErrorSpec("host_refused", 421, False, "The Host header names no host this service answers to")
AMBIGUOUS_SCENE: Final = ErrorSpec(
    "ambiguous_scene", 422, False, "Some objects of the image are doubtful, so it is not learned (detail names them)"
)
# Build orders (POST /cells/{cell}/build, artgrid/<cell>/plan and artgrid/<cell>/build/request).
UNKNOWN_CATEGORY: Final = ErrorSpec(
    "unknown_category", 422, False, "The structure to build is no Ga2 category of the cell"
)
NO_SEQUENCE: Final = ErrorSpec("no_sequence", 422, False, "The Ga2 category has no stored assembly sequence")
PARTS_MISSING: Final = ErrorSpec("parts_missing", 422, False, "Not enough loose parts (the message names the types)")
OUT_OF_WORKSPACE: Final = ErrorSpec(
    "out_of_workspace", 422, False, "At that origin the structure would leave the workspace"
)
BUILD_NOT_FOUND: Final = ErrorSpec("build_not_found", 404, False, "No build order of that id for the cell")
NO_BRIDGE: Final = ErrorSpec(
    "no_bridge", 503, True, "No robot bridge serves the cell (nothing was sent; start one and retry)"
)
NO_BRIDGE_LINK: Final = ErrorSpec(
    "no_bridge_link", 503, False, "The Zenoh endpoint is off, so no order can reach the bridge"
)


def _table(specs: Iterable[ErrorSpec]) -> Mapping[str, ErrorSpec]:
    table: dict[str, ErrorSpec] = {}
    for spec in specs:
        if spec.code in table:
            raise ValueError(f"error code {spec.code!r} is tabled twice")
        table[spec.code] = spec
    return MappingProxyType(table)


#: Every error code, by code.
ERRORS: Final[Mapping[str, ErrorSpec]] = _table(
    (
        BAD_INPUT, VALIDATION_ERROR, INVALID_URL, INVALID_TOKEN_FILE, UNAUTHORIZED, CELL_NOT_FOUND,
        CATEGORY_NOT_FOUND, NOT_FOUND, METHOD_NOT_ALLOWED, HTTP_ERROR, CELL_EXISTS, PAYLOAD_TOO_LARGE,
        NOT_READY, QUEUE_FULL,
        STORE_UNAVAILABLE, NO_OWNER, OWNER_UNAVAILABLE, BAD_OWNER_REPLY, INTERNAL,
        UNKNOWN_CATEGORY, NO_SEQUENCE, PARTS_MISSING, OUT_OF_WORKSPACE, BUILD_NOT_FOUND, NO_BRIDGE, NO_BRIDGE_LINK,
        ORIGIN_REFUSED, HOST_REFUSED, REQUEST_TIMEOUT, CELL_LIMIT, RATE_LIMITED, IMAGES_BUSY, CELL_QUARANTINED,
        AMBIGUOUS_SCENE, CLIENT_DISCONNECTED,
    )
)


def spec_of(code: str) -> ErrorSpec:
    """The table's entry for ``code``; a code this table does not know (a newer peer's) is :data:`INTERNAL`."""
    return ERRORS.get(code, INTERNAL)


def status_of(code: str) -> int:
    """The HTTP status of ``code`` (500 for a code the table does not know)."""
    return spec_of(code).status


def retryable(code: str | None, status: int) -> bool:
    """Whether a reply with ``code`` (None: not an ErrorReply, e.g. from a proxy) and ``status`` may be retried.

    A known code answers from the table; anything else is retryable only when the status says "unavailable".
    """
    if code is not None and code in ERRORS:
        return ERRORS[code].retryable
    return status == NOT_READY.status


def openapi_responses(*specs: ErrorSpec) -> dict[int | str, dict[str, object]]:
    """OpenAPI ``responses`` for a route that may answer with ``specs``.

    One entry per status, its description joining the summaries of the codes sharing it; the body is an
    ``ErrorReply``.
    """
    chosen = set(specs)
    by_status: dict[int, list[ErrorSpec]] = {}
    for spec in ERRORS.values():  # table order keeps the descriptions stable
        if spec in chosen:
            by_status.setdefault(spec.status, []).append(spec)
    return {
        status: {
            "model": ErrorReply,
            "description": "; ".join(f"{s.summary} (`{s.code}`)" for s in group),
        }
        for status, group in sorted(by_status.items())
    }
