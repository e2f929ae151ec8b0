"""Who may reach the browser app: a token off loopback (as Jupyter asks for one), and never a foreign web page.

Off loopback, anyone who can reach the port could press *Take control*: `serve` and `replay` then require a token,
given once in the URL (`?token=...`), which sets an HttpOnly cookie and is dropped from the address; every page
request and websocket upgrade without the token or the cookie gets 403. On loopback no token is asked for, but a
websocket upgrade from a page of another site is refused: any web page could otherwise open
`ws://127.0.0.1:8080` and drive the robot. Tokens are compared in constant time and never logged.

viser serves its client and its websocket on one port through `websockets`' `process_request` hook; the gate is
put in front of viser's own hook while its server starts (`guarded`).
"""

from __future__ import annotations

import contextlib
import hmac
import http
import os
import secrets
import socket
from dataclasses import dataclass
from urllib.parse import parse_qsl, urlencode, urlsplit

from app.config.errors import ConfigError

LOOPBACK = ("127.0.0.1", "localhost", "::1")
COOKIE = "orbit_teleop_token"
TOKEN_ENV = "ORBIT_TELEOP_TOKEN"
MIN_TOKEN_CHARS = 16


@dataclass(frozen=True)
class Access:
    """`token`: what a client must present (None: no token, loopback or an explicit `--no-token`)."""

    token: str | None = None

    def url(self, host: str, port: int) -> str:
        """The address to open, with the token, naming a host a browser can reach (not 0.0.0.0)."""
        shown = reachable_host(host)
        if ":" in shown:
            shown = f"[{shown}]"
        base = f"http://{shown}:{port}"
        return f"{base}/?token={self.token}" if self.token else base

    def check(self, request):
        """None when the request may go on to viser; otherwise the response that refuses (or redirects) it."""
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        headers = request.headers
        upgrade = headers.get("Upgrade", "").lower() == "websocket"
        if upgrade and not _same_origin(headers.get("Origin"), headers.get("Host")):
            return _refuse("a page of another site may not open this app's websocket")
        if self.token is None:
            return None
        path, _, query = request.path.partition("?")
        params = parse_qsl(query, keep_blank_values=True)
        given = dict(params).get("token") or _cookie(headers.get("Cookie", ""))
        if not given or not hmac.compare_digest(given.encode(), self.token.encode()):
            return _refuse("this server needs its token: open the address it printed (with ?token=...)")
        if "token" in dict(params) and not upgrade:  # into the cookie, out of the address bar and history
            rest = urlencode([(k, v) for k, v in params if k != "token"])
            location = path + (f"?{rest}" if rest else "")
            cookie = f"{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
            return Response(http.HTTPStatus.FOUND, "Found", Headers([("Location", location), ("Set-Cookie", cookie),
                                                                     ("Content-Length", "0")]), b"")
        return None


def _refuse(reason: str):
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    body = f"403 Forbidden: {reason}\n".encode()
    return Response(http.HTTPStatus.FORBIDDEN, "Forbidden", Headers([("Content-Type", "text/plain; charset=utf-8"),
                                                                     ("Content-Length", str(len(body)))]), body)


def _cookie(header: str) -> str:
    for part in header.split(";"):
        name, _, value = part.strip().partition("=")
        if name == COOKIE:
            return value
    return ""


def _same_origin(origin: str | None, host: str | None) -> bool:
    """No Origin (a script, not a web page) is not a foreign page; a page's Origin must name this very host."""
    if origin is None:
        return True
    try:
        netloc = urlsplit(origin).netloc
    except ValueError:
        return False
    return bool(host) and netloc.lower() == host.lower()


def reachable_host(host: str) -> str:
    if host in ("0.0.0.0", "::", ""):
        return socket.gethostname()
    return host


def choose_access(host: str, token: str | None, no_token: bool) -> Access:
    """`--token`, else `ORBIT_TELEOP_TOKEN`, else a random one off loopback; `--no-token` opts out (with a warning
    where it matters, from the caller)."""
    if no_token and token:
        raise ConfigError("--no-token", "not with --token")
    if no_token:
        return Access(None)
    token = token or os.environ.get(TOKEN_ENV) or None
    if token is not None:
        key = "--token" if token != os.environ.get(TOKEN_ENV) else TOKEN_ENV
        if len(token) < MIN_TOKEN_CHARS or not token.isprintable() or any(c in token for c in " ;,&?#"):
            raise ConfigError(key, f"a token needs at least {MIN_TOKEN_CHARS} printable characters without spaces "
                                   "or any of ;,&?#")
        return Access(token)
    if host in LOOPBACK:
        return Access(None)
    return Access(secrets.token_urlsafe(24))


@contextlib.contextmanager
def guarded(access: Access):
    """While viser's server starts inside this block, its request hook runs behind `access`."""
    import websockets.asyncio.server as ws_server

    serve = ws_server.serve

    def serve_behind_gate(*args, process_request=None, **kwargs):
        def gate(connection, request):
            refused = access.check(request)
            if refused is not None:
                return refused
            return process_request(connection, request) if process_request is not None else None

        return serve(*args, process_request=gate, **kwargs)

    ws_server.serve = serve_behind_gate
    try:
        yield
    finally:
        ws_server.serve = serve


def start_viser(access: Access | None, **kwargs):
    """A `viser.ViserServer(**kwargs)` behind `access` (None: loopback rules, no token)."""
    import viser

    with guarded(access or Access(None)):
        return viser.ViserServer(**kwargs)
