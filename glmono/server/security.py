"""What keeps ``glmono serve`` from being a door into the user's files.

The server binds to 127.0.0.1, which keeps other machines out but not the two attackers a
local web app faces: a web page the user visits while the app runs (cross-site requests,
DNS rebinding) and another user of the same machine (anyone can connect to a loopback
port). :class:`Guard`, an ASGI middleware in front of every route and static file, answers
both before the app runs, in this order:

1. **Host allow-list** (DNS rebinding): only ``127.0.0.1:PORT``, ``localhost:PORT`` and
   ``[::1]:PORT`` are served, PORT being the port the request came in on (the listening
   socket's, from the ASGI scope, not from the request); anything else gets 403.
2. **A per-launch token** (other local users, other pages): the request carries it as the
   ``token`` query parameter (the URL ``glmono serve`` prints), an ``Authorization: token
   …`` header (scripts) or the cookie the first tokened request set (HttpOnly,
   SameSite=Strict, named after the port since cookies do not tell ports apart); else 403.
3. **Origin check** on every state-changing method (anything but GET, HEAD, OPTIONS): the
   ``Origin`` header, or without it the ``Referer``, must be the server's own origin
   (``http://`` + the allowed Host); else 403. A request that has neither (curl, httpx,
   not a browser) passes only when it brought the token itself (header or query), never on
   the cookie alone.
4. **Body limit**: a request body larger than :attr:`Access.max_upload` bytes gets 413
   (at once from its Content-Length, or as soon as that many bytes arrived).

Every refusal is ``{"error": message}`` as JSON, the app's error format. Responses also
carry ``Referrer-Policy: same-origin`` (the tokened URL never leaves in a Referer) and
``X-Frame-Options: DENY`` / ``frame-ancestors 'none'`` (no framing by another page).

The token is compared in constant time and appears in no log line (uvicorn's access log,
which prints query strings, stays off: :func:`glmono.server.serve.make_server`).

:func:`safe_upload_name` and :func:`new_file_in` check the file names that come with
uploads.
"""

from __future__ import annotations

import hmac
import json
import secrets
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import parse_qsl, urlsplit

from starlette.exceptions import HTTPException
from starlette.requests import cookie_parser

from ..errors import InputError

#: methods that may change something; all others must not touch the project folder
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: the loopback names a browser may use for the server (with ":PORT")
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
#: default upload limit, bytes (a 300 MP scan or a large DEM fits)
DEFAULT_MAX_UPLOAD = 4 * 1024 ** 3


def new_token() -> str:
    """A fresh random token (32 bytes from :mod:`secrets`, URL-safe base64, 43 chars)."""
    return secrets.token_urlsafe(32)


@dataclass(frozen=True)
class Access:
    """Who may use the app: the token (None = no token, ``--no-token``) and the largest
    request body in bytes."""

    token: str | None = field(default_factory=new_token, repr=False)
    max_upload: int = DEFAULT_MAX_UPLOAD

    def __post_init__(self):
        if self.token is not None and len(self.token) < 8:
            raise InputError("the token needs at least 8 characters (better: leave it out "
                             "and use the random one glmono serve prints)", input="token")
        if self.max_upload < 1:
            raise InputError("the largest upload must be a positive size",
                             input="max_upload")


def cookie_name(port: int) -> str:
    """The token cookie of the server on ``port`` (cookies are shared by all ports of a
    host, so two servers must not overwrite each other's)."""
    return f"glmono-token-{port}"


def url_with_token(host: str, port: int, token: str | None) -> str:
    """The URL that opens the app: ``http://HOST:PORT/?token=…`` (no query without a
    token)."""
    return f"http://{host}:{port}/" + (f"?token={token}" if token else "")


def allowed_hosts(port: int) -> frozenset[str]:
    """The Host header values served on ``port`` (lower case)."""
    names = {f"{n}:{port}" for n in LOOPBACK_NAMES}
    if port == 80:
        names |= set(LOOPBACK_NAMES)
    return frozenset(names)


class Refused(HTTPException):
    """A request the guard turns away: HTTP ``status`` with a one-line message (an
    HTTPException, so that one raised while a route reads the body reaches the app's
    error handler as it is)."""

    def __init__(self, status: int, message: str):
        super().__init__(status_code=status, detail=message)


def _same(a: str | None, b: str | None) -> bool:
    return a is not None and b is not None and hmac.compare_digest(a.encode(), b.encode())


class Guard:
    """ASGI middleware: the checks of the module docstring around ``app``."""

    def __init__(self, app, access: Access):
        self.app = app
        self.access = access

    async def __call__(self, scope, receive, send):
        if scope["type"] == "lifespan":
            return await self.app(scope, receive, send)
        if scope["type"] != "http":  # no websockets in this app
            if scope["type"] == "websocket":
                await send({"type": "websocket.close", "code": 1008})
            return None
        try:
            set_cookie = self.check(scope)
        except Refused as exc:
            return await _refuse(receive, send, exc)
        limit = self.access.max_upload
        state = {"received": 0, "started": False}

        async def limited_receive():
            msg = await receive()
            if msg["type"] == "http.request":
                state["received"] += len(msg.get("body", b""))
                if state["received"] > limit:
                    raise too_large(limit)
            return msg

        async def guarded_send(msg):
            if msg["type"] == "http.response.start":
                state["started"] = True
                headers = list(msg.get("headers", []))
                headers += [(b"referrer-policy", b"same-origin"),
                            (b"x-frame-options", b"DENY"),
                            (b"content-security-policy", b"frame-ancestors 'none'")]
                if set_cookie:
                    headers.append((b"set-cookie", set_cookie.encode("latin-1")))
                msg = dict(msg, headers=headers)
            await send(msg)

        try:
            await self.app(scope, limited_receive, guarded_send)
        except Refused as exc:  # the body limit, raised outside a route
            if state["started"]:
                raise
            await _refuse(None, send, exc)

    def check(self, scope) -> str | None:
        """Raise :class:`Refused` unless the request may go on; the Set-Cookie header
        value to add to its response (or None)."""
        headers = _headers(scope)
        server = scope.get("server")
        port = server[1] if server else None
        host = headers.get("host", "").lower()
        if port is None or host not in allowed_hosts(port):
            raise Refused(403, f"Host {host or '(none)'!r} is not this server's: open "
                               f"http://127.0.0.1:{port}/ (requests through another name "
                               "are refused against DNS rebinding)")
        by_token, set_cookie = self.credential(scope, headers, port)
        if scope["method"] not in SAFE_METHODS:
            self.check_origin(headers, host, token_sent=by_token)
        length = headers.get("content-length", "")
        if length.isdigit() and int(length) > self.access.max_upload:
            raise too_large(self.access.max_upload)
        return set_cookie

    def credential(self, scope, headers: dict, port: int) -> tuple[bool, str | None]:
        """Refuse a request without the token; (whether the request brought the token
        itself rather than only the cookie, the Set-Cookie value to answer with)."""
        token = self.access.token
        if token is None:  # --no-token
            return True, None
        query = dict(parse_qsl(scope.get("query_string", b"").decode("latin-1")))
        scheme, _, value = headers.get("authorization", "").partition(" ")
        in_query = _same(query.get("token"), token)
        by_token = in_query or (scheme.lower() in ("token", "bearer")
                                and _same(value.strip(), token))
        name = cookie_name(port)
        by_cookie = _same(cookie_parser(headers.get("cookie", "")).get(name), token)
        if not (by_token or by_cookie):
            raise Refused(403, "glmono serve wants its token: open the URL it printed "
                               f"(http://127.0.0.1:{port}/?token=…), or send "
                               "'Authorization: token …'")
        set_cookie = f"{name}={token}; Path=/; HttpOnly; SameSite=Strict" \
            if in_query and not by_cookie else None
        return by_token, set_cookie

    @staticmethod
    def check_origin(headers: dict, host: str, token_sent: bool) -> None:
        """Refuse a state-changing request from another origin (see the module docs)."""
        own = f"http://{host}"
        origin = headers.get("origin")
        if origin is not None:
            if origin.lower().rstrip("/") != own:
                raise Refused(403, f"cross-origin request refused (Origin {origin!r}, "
                                   f"this server is {own})")
            return
        referer = headers.get("referer")
        if referer is not None:
            parts = urlsplit(referer)
            if f"{parts.scheme}://{parts.netloc}".lower() != own:
                raise Refused(403, "cross-origin request refused (Referer from "
                                   f"{parts.scheme}://{parts.netloc}, this server is {own})")
            return
        if not token_sent:
            raise Refused(403, "a request that changes the project needs an Origin header "
                               "or the token itself ('Authorization: token …')")


def _headers(scope) -> dict[str, str]:
    """The request headers, names in lower case; a repeated header keeps its first value
    (a second Host or Origin cannot override the first)."""
    out: dict[str, str] = {}
    for k, v in scope.get("headers", []):
        out.setdefault(k.decode("latin-1").lower(), v.decode("latin-1"))
    return out


def too_large(limit: int, what: str = "the upload") -> Refused:
    """The 413 answer for ``what`` over the upload limit of ``limit`` bytes."""
    return Refused(413, f"{what} is larger than the upload limit of {_size(limit)} (start "
                        "glmono serve with a larger --max-upload)")


def _size(n: int) -> str:
    for unit, k in (("GiB", 1024 ** 3), ("MiB", 1024 ** 2), ("KiB", 1024)):
        if n >= k:
            return f"{n / k:.3g} {unit}"
    return f"{n} bytes"


#: how much of a refused request's body is read (and dropped) before the answer, so that
#: the client, still sending, sees the answer rather than a reset connection
DRAIN_LIMIT = 64 * 1024 ** 2


async def _refuse(receive, send, exc: Refused) -> None:
    """Answer ``exc`` as JSON; ``receive`` (when given) is drained first, up to
    :data:`DRAIN_LIMIT` bytes."""
    drained = 0
    while receive is not None and drained <= DRAIN_LIMIT:
        msg = await receive()
        if msg["type"] != "http.request":
            return  # the client went away
        drained += len(msg.get("body", b""))
        if not msg.get("more_body"):
            break
    body = json.dumps({"error": exc.detail}).encode()
    await send({"type": "http.response.start", "status": exc.status_code,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})


# ---------------------------------------------------------------------- file names
def safe_upload_name(filename: str | None, what: str) -> str:
    """The file name an upload came with, checked: a plain name (no folder part, no
    ``..``, not absolute, not hidden, no control characters); InputError otherwise."""
    name = filename or ""
    if not name:
        raise InputError(f"{what}: the upload has no file name")
    bad = ("/" in name or "\\" in name or name in (".", "..") or name.startswith(".")
           or any(ord(c) < 32 for c in name) or len(name.encode()) > 255)
    if bad:
        raise InputError(f"{what}: {name!r} is not a plain file name (no folders, no "
                         "'..', not hidden)")
    return name


def new_file_in(folder: Path, name: str, what: str) -> Path:
    """``folder / name`` for an upload to be written to: a plain name
    (:func:`safe_upload_name`) of nothing yet in ``folder`` (an upload never replaces a
    file, nor writes through a link), inside ``folder`` once resolved; InputError
    otherwise."""
    base = Path(folder).resolve()
    path = base / safe_upload_name(name, what)
    if path.exists() or path.is_symlink():
        raise InputError(f"{name}: a file of that name is already in the project folder; "
                         "uploads never replace one (rename the file, or remove the one "
                         "in the folder)")
    if not path.resolve().is_relative_to(base):
        raise InputError(f"{what}: {name} would land outside the project folder")
    return path
