"""Path, Host and Origin checks as a pure ASGI middleware: a web page elsewhere cannot use the operator's browser.

Every request's path must be canonical (:func:`schemas.paths.canonical_path`: no dot-segment, written out or
percent-encoded), else 422 ``bad_input``: routing and forwarding read the cell from the path as text.

Two attacks need no token when the service runs without one on loopback:

- *cross-site requests*: a page on any site can make the browser send "simple" requests (a POST with no body, a
  form, ``text/plain``) to ``http://127.0.0.1:8000``; the browser does not let the page read the answer, but the
  request itself resets, learns or imports;
- *DNS rebinding*: a name the attacker controls is re-pointed to 127.0.0.1, so the page's own origin reaches the
  service and may read it (an export, say); the request then carries the attacker's name in ``Host``.

So:

- every request's ``Host`` must be one this service answers to, with any port: a loopback name (``localhost``,
  ``127.0.0.0/8``, ``::1``), the bind address itself or one of ``allowed_hosts``. A non-loopback bind with no
  ``allowed_hosts`` accepts any name (it needs a token anyway, and its names are the operator's to list). A
  refused ``Host`` answers 421 ``host_refused``;
- every state-changing request (any method but GET, HEAD and OPTIONS) that a browser marks as coming from a page
  (an ``Origin`` header, or ``Sec-Fetch-Site`` other than ``same-origin`` / ``none``) must come from the
  service's own origin (``http://<Host>``) or one of ``allowed_origins``; others answer 403 ``origin_refused``.
  Programs (curl, the Python client, the bridge) send neither header and are not affected; ``Origin: null``
  (sandboxed frames, local files) is refused.

A request carrying more than one ``Authorization`` header is refused (401 ``unauthorized``, naming the problem)
rather than served with whichever of them a layer happens to read.

Requests about a cell of another instance are checked here, where they enter, and reach the owner as hub calls
over Zenoh (``service.bus.calls``), not as HTTP requests.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Iterable
from urllib.parse import urlsplit

from starlette.types import ASGIApp, Receive, Scope, Send

from schemas.errors import BAD_INPUT, HOST_REFUSED, ORIGIN_REFUSED, UNAUTHORIZED, ErrorSpec
from schemas.paths import canonical_path

__all__ = ["OriginGuardMiddleware"]

_SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
_OPEN_FETCH_SITES = frozenset({b"same-origin", b"none"})


def _split_host(value: str) -> str:
    """The host name of a ``Host`` header value (port dropped, brackets of IPv6 dropped, lower case)."""
    value = value.strip().lower()
    if value.startswith("["):
        return value[1:].split("]", 1)[0]
    return value.rsplit(":", 1)[0] if value.count(":") == 1 else value


def _is_loopback_name(host: str) -> bool:
    if host == "localhost" or host.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _origin(value: str) -> str:
    """An origin (``scheme://host[:port]``) normalised for comparison."""
    parts = urlsplit(value.strip().lower())
    return f"{parts.scheme}://{parts.netloc}"


class OriginGuardMiddleware:
    """Refuse foreign ``Host`` headers and cross-origin state-changing requests (see the module docstring).

    Parameters
    ----------
    bind_host : str
        The address the server listens on.
    allowed_hosts, allowed_origins : iterable of str
        Extra host names (without port) and origins (``https://dashboard.example:8443``) to accept.
    """

    def __init__(
        self, app: ASGIApp, bind_host: str, allowed_hosts: Iterable[str] = (), allowed_origins: Iterable[str] = ()
    ) -> None:
        self.app = app
        self.allowed_hosts = frozenset(_split_host(h) for h in allowed_hosts if h.strip())
        self.allowed_origins = frozenset(_origin(o) for o in allowed_origins if o.strip())
        bind = _split_host(bind_host)
        self.loopback_only = _is_loopback_name(bind)
        self.bind = bind

    def _host_ok(self, host: str) -> bool:
        name = _split_host(host)
        if name == self.bind or name in self.allowed_hosts or _is_loopback_name(name):
            return True
        return not self.loopback_only and not self.allowed_hosts

    def _origin_ok(self, origin: str | None, host: str, scheme: str) -> bool:
        if origin is None:
            return False
        if origin.strip().lower() == "null":
            return False
        normal = _origin(origin)
        return normal == f"{scheme}://{host.strip().lower()}" or normal in self.allowed_origins

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        host: str | None = None
        origin: str | None = None
        fetch_site: bytes | None = None
        authorizations = 0
        for name, value in scope.get("headers", []):
            if name == b"authorization":
                authorizations += 1
            elif name == b"host":
                host = value.decode("latin-1")
            elif name == b"origin":
                origin = value.decode("latin-1")
            elif name == b"sec-fetch-site":
                fetch_site = value.strip().lower()
        raw_path = scope.get("raw_path") or scope.get("path", "/").encode("utf-8")
        try:
            canonical_path(raw_path.decode("latin-1"))
        except ValueError as exc:
            await _refuse(send, BAD_INPUT, str(exc))
            return
        if host is not None and not self._host_ok(host):
            await _refuse(send, HOST_REFUSED, f"this service does not answer to the host name {host[:100]!r}")
            return
        if authorizations > 1:
            await _refuse(
                send, UNAUTHORIZED,
                f"the request carries {authorizations} Authorization headers; send exactly one", bearer=True,
            )
            return
        if scope.get("method", "GET") not in _SAFE_METHODS:
            from_page = origin is not None or (fetch_site is not None and fetch_site not in _OPEN_FETCH_SITES)
            if from_page and not self._origin_ok(origin, host or "", scope.get("scheme", "http")):
                shown = origin if origin is not None else f"a {fetch_site.decode('latin-1')} page"  # type: ignore[union-attr]
                await _refuse(
                    send, ORIGIN_REFUSED,
                    f"a request from {shown[:100]!r} may not change memory here (list it with --allowed-origin)",
                )
                return
        await self.app(scope, receive, send)


async def _refuse(send: Send, spec: ErrorSpec, message: str, bearer: bool = False) -> None:
    body = spec.body(message)
    # The body of the refused request is never read: the connection closes rather than carry it over.
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
               (b"connection", b"close")]
    if bearer:
        headers.append((b"www-authenticate", b"Bearer"))
    await send({"type": "http.response.start", "status": spec.status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
