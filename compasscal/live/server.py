"""The local web page of ``compasscal live``: a Starlette app served by uvicorn, with a websocket for updates.

A request whose ``Host`` header names another machine is refused first (421), so that a page elsewhere cannot
reach the server through DNS rebinding (its name made to resolve to 127.0.0.1); then every request needs
``?token=`` (401 without one, 403 with a wrong one, websockets included); the page and its
assets are in ``static/`` (no CDN, no external fonts) and are served with a content security policy that allows
nothing from elsewhere.

Endpoints: ``GET /`` the page; ``GET /api/state`` (``LiveSession.state``); ``GET /api/points`` (every kept sample
for the 3-D view); ``POST /api/save``, ``POST /api/export?format=ardupilot|px4|c``, ``POST /api/reset``;
``GET /api/cells`` (the coverage cell centres); websocket ``/ws`` (state and the newest samples at
``PUSH_HZ``, every kept sample when they change, at most at ``KEPT_PUSH_HZ``).
"""

from __future__ import annotations

import asyncio
import errno
import html
import ipaddress
import json
import math
import secrets
import socket
from importlib import resources
from pathlib import Path
from urllib.parse import parse_qs

from ..quality import figures as quality
from ..core.errors import CompassCalError, InputError
from .session import LiveSession

#: updates pushed to the page per second (the issue asks for >= 5 Hz)
PUSH_HZ = 10.0
#: the full set of kept samples is pushed at most this often (it is up to capacity x 2 x 3 numbers)
KEPT_PUSH_HZ = 2.0
#: newest samples sent with each update (a trail behind the current reading)
RECENT_PER_PUSH = 64
#: a shutdown waits this long for open connections before closing them
SHUTDOWN_TIMEOUT_S = 1
STATIC = Path(str(resources.files("compasscal.live") / "static"))
_ASSETS = {"app.js": "text/javascript", "style.css": "text/css", "view3d.js": "text/javascript",
           "favicon.svg": "image/svg+xml"}
_CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self' {ws}; "
        "base-uri 'none'; form-action 'none'; frame-ancestors 'none'")


def new_token() -> str:
    """A random token for the page's URL (an attacker's page in the same browser cannot guess it)."""
    return secrets.token_urlsafe(16)


class TokenGuard:
    """ASGI middleware: 401 without ``?token=``, 403 with a wrong one; a websocket is closed before it opens."""

    def __init__(self, app, token: str) -> None:
        self.app = app
        self.token = token

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        given = parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token", [None])[0]
        if given is not None and secrets.compare_digest(given.encode(), self.token.encode()):
            return await self.app(scope, receive, send)
        status, text = (401, "missing ?token= (use the URL compasscal live printed)") if given is None else \
            (403, "wrong token (use the URL compasscal live printed)")
        await _refuse(scope, send, status, text)


#: names that are this machine in any browser (RFC 6761: localhost and its subdomains resolve to loopback)
LOCAL_NAMES = ("localhost",)


def host_name(header: str) -> str:
    """The name or address of a Host header, without the port and the brackets of an IPv6 literal, lower case."""
    value = header.strip().lower()
    if value.startswith("["):
        return value[1:value.find("]")] if "]" in value else value
    return value.rsplit(":", 1)[0] if value.count(":") == 1 else value


def allowed_host(name: str, bound: str, names: tuple[str, ...] = ()) -> bool:
    """May a request with Host ``name`` be answered by a server bound to ``bound``? An IP address literal (a
    rebinding attack needs a name to re-point), localhost, the address it is bound to, and ``names`` (the machine's
    own host names, when it listens beyond loopback)."""
    if not name:
        return False
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        pass
    name = name.rstrip(".")
    return (name in LOCAL_NAMES or name.endswith(".localhost") or name == host_name(bound)
            or name in {n.lower().rstrip(".") for n in names})


class HostGuard:
    """ASGI middleware: 421 (or a closed websocket) for a Host header that names another machine (DNS rebinding);
    runs before the token check, which such a page could otherwise probe."""

    def __init__(self, app, bound: str, names: tuple[str, ...] = ()) -> None:
        self.app = app
        self.bound = bound
        self.names = names

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        header = dict(scope.get("headers") or []).get(b"host")
        name = host_name(header.decode("latin-1")) if header is not None else ""
        if header is None or allowed_host(name, self.bound, self.names):
            return await self.app(scope, receive, send)
        text = (f"Host {name!r} is not this machine (DNS rebinding?): open the URL compasscal live printed")
        await _refuse(scope, send, 421, text)


async def _refuse(scope, send, status: int, text: str) -> None:
    if scope["type"] == "websocket":
        await send({"type": "websocket.close", "code": 1008, "reason": text})
        return
    body = json.dumps({"error": text}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})


def _finite(value):
    """JSON has no NaN/inf: they become null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def create_app(session: LiveSession, token: str, bound: str = "127.0.0.1", names: tuple[str, ...] = ()) -> HostGuard:
    """The ASGI application for ``session``, guarded by the Host check (``bound``: the address listened on,
    ``names``: other host names of this machine to answer to) and by ``token``."""
    # starlette is imported here, when a page is served: every other compasscal command starts without it
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import FileResponse, HTMLResponse, Response
    from starlette.routing import Route, WebSocketRoute
    from starlette.websockets import WebSocket, WebSocketDisconnect

    def _json(data, status: int = 200) -> Response:
        return Response(json.dumps(_finite(data), separators=(",", ":")), status_code=status,
                        media_type="application/json", headers={"Cache-Control": "no-store"})

    def csp(request: Request) -> str:
        host = request.headers.get("host", "")
        return _CSP.format(ws=f"ws://{host}" if host else "")

    async def index(request: Request) -> Response:
        page = (STATIC / "index.html").read_text(encoding="utf-8").replace("__TOKEN__", html.escape(token, True))
        return HTMLResponse(page, headers={"Content-Security-Policy": csp(request), "Cache-Control": "no-store",
                                           "Referrer-Policy": "no-referrer"})

    async def asset(request: Request) -> Response:
        name = request.path_params["name"]
        if name not in _ASSETS:
            return _json({"error": f"no asset {name!r}"}, 404)
        return FileResponse(STATIC / name, media_type=_ASSETS[name], headers={"Cache-Control": "no-store"})

    async def state(request: Request) -> Response:
        return _json(session.state())

    async def points(request: Request) -> Response:
        return _json(session.display(recent=RECENT_PER_PUSH, kept=True))

    async def cells(request: Request) -> Response:
        return _json({"centres": quality.fibonacci_sphere().round(5).tolist()})

    async def save(request: Request) -> Response:
        try:
            path = await asyncio.to_thread(session.save)
        except CompassCalError as err:
            return _json({"saved": False, "error": str(err), "state": session.view.state}, 409)
        except OSError as err:
            return _json({"saved": False, "error": f"{err.filename or ''}: {err.strerror or err}"}, 500)
        return _json({"saved": True, "path": path})

    async def export(request: Request) -> Response:
        fmt = request.query_params.get("format", "")
        try:
            path, notes = await asyncio.to_thread(session.export, fmt)
        except CompassCalError as err:
            return _json({"exported": False, "error": str(err)}, 409 if not isinstance(err, InputError) else 400)
        except OSError as err:
            return _json({"exported": False, "error": f"{err.filename or ''}: {err.strerror or err}"}, 500)
        return _json({"exported": True, "path": path, "format": fmt, "warnings": notes})

    async def reset(request: Request) -> Response:
        session.reset()
        return _json({"reset": True})

    async def updates(ws: WebSocket) -> None:
        await ws.accept()
        period = 1.0 / PUSH_HZ
        kept_version, kept_at = -1, 0.0
        loop = asyncio.get_running_loop()
        try:
            await ws.send_text(json.dumps({"type": "cells", "centres": quality.fibonacci_sphere().round(5).tolist()}))
            while True:
                now = loop.time()
                want_kept = session.buffer.version != kept_version and now - kept_at >= 1.0 / KEPT_PUSH_HZ
                points_now = session.display(recent=RECENT_PER_PUSH, kept=want_kept)
                if want_kept:
                    kept_version, kept_at = points_now["version"], now
                # points are finite by construction (LiveSession.display drops other rows): only the state is cleaned
                message = {"type": "update", "state": _finite(session.state()), "points": points_now}
                await ws.send_text(json.dumps(message, separators=(",", ":")))
                await asyncio.sleep(max(0.0, period - (loop.time() - now)))
        except (WebSocketDisconnect, RuntimeError, OSError, asyncio.CancelledError):
            return

    routes = [Route("/", index), Route("/static/{name}", asset), Route("/api/state", state),
              Route("/api/points", points), Route("/api/cells", cells), Route("/api/save", save, methods=["POST"]),
              Route("/api/export", export, methods=["POST"]), Route("/api/reset", reset, methods=["POST"]),
              WebSocketRoute("/ws", updates)]
    return HostGuard(TokenGuard(Starlette(routes=routes), token), bound, names)


def bind(host: str, port: int) -> socket.socket:
    """A listening socket, or InputError naming the port when it is taken (checked before anything starts)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a port in TIME_WAIT is free; one listened on is not
    try:
        sock.bind((host, port))
        sock.listen(64)
    except OSError as err:
        sock.close()
        if err.errno == errno.EADDRINUSE:
            raise InputError(f"port {port} on {host} is in use (another compasscal live?): stop that program or "
                             "pass --port N") from None
        if err.errno == errno.EADDRNOTAVAIL or isinstance(err, socket.gaierror):
            raise InputError(f"--host {host}: not an address of this machine") from None
        raise InputError(f"cannot listen on {host}:{port}: {err.strerror or err}") from None
    sock.set_inheritable(True)
    return sock


def _loopback(address: str) -> bool:
    try:
        return ipaddress.ip_address(address).is_loopback
    except ValueError:
        return False


def make_server(session: LiveSession, token: str, sock: socket.socket):
    """A uvicorn server for the app on an already bound socket (``await server.serve([sock])`` or
    ``server.run([sock])``); it stops on SIGINT/SIGTERM and closes open websockets within SHUTDOWN_TIMEOUT_S."""
    import uvicorn

    bound = sock.getsockname()[0]
    names: tuple[str, ...] = ()
    if not _loopback(bound):  # reachable from elsewhere: also by this machine's names
        names = (socket.gethostname(), socket.getfqdn())
    config = uvicorn.Config(create_app(session, token, bound, names), log_level="warning", access_log=False,
                            lifespan="off",
                            timeout_graceful_shutdown=SHUTDOWN_TIMEOUT_S, ws_ping_interval=None)
    return uvicorn.Server(config)
