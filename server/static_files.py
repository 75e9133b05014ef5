"""The bridge's HTTP side: the editor's page, its static files and the engine's assets.

``fabflow serve`` answers plain HTTP requests (those without ``Upgrade: websocket``) on the
WebSocket's own port, through websockets' ``process_request`` hook (:mod:`.app`):

* ``GET /`` -> ``<static root>/editor/index.html``;
* ``GET /static/<path>`` -> the file ``<static root>/<path>``;
* ``GET /assets/<name>`` -> the bytes registered under ``name`` in
  :mod:`fabflow.engine.assets` (e.g. ``robot/ur5.json``);
* ``HEAD`` of the same (headers only); any other method: 405.

Nothing else: no directory listing, and no path that leaves the static folder. A request path
is split into segments *before* percent-decoding; a segment that decodes to a slash, backslash,
NUL, colon or control character is a 400, an empty, ``.``, ``..`` or hidden (``.x``) segment a
404, and the joined path must still lie inside the static folder after every symlink is
resolved (404 otherwise). With a token (``--token``) every request needs ``?token=T`` or the
cookie ``fabflow_token`` that the index page's response sets (``HttpOnly; SameSite=Strict``),
else 401; tokens are compared in constant time.

:meth:`StaticSite.respond` decides and reads (small files); the adapter calls it off the event
loop and sends what it returns.
"""

from __future__ import annotations

import dataclasses
import email.utils
import hmac
import http
import urllib.parse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fabflow.engine import assets as _assets

from .listen import LOOPBACK

__all__ = ["StaticSite", "HttpReply", "DEFAULT_STATIC_ROOT", "CONTENT_TYPES", "TOKEN_COOKIE",
           "check_origin"]

DEFAULT_STATIC_ROOT = Path(__file__).resolve().parent / "static"
TOKEN_COOKIE = "fabflow_token"
MAX_TARGET = 2048          # characters of a request target (path and query)
MAX_FILE = 64 * 2**20      # largest static file served

CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".mjs": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".json": "application/json",
    ".map": "application/json",
    ".png": "image/png",
    ".jpg": "image/jpeg",
    ".jpeg": "image/jpeg",
    ".svg": "image/svg+xml",
    ".ico": "image/x-icon",
    ".txt": "text/plain; charset=utf-8",
    ".md": "text/plain; charset=utf-8",
    ".wasm": "application/wasm",
    ".woff2": "font/woff2",
    "": "text/plain; charset=utf-8",  # LICENSE files
}
_BAD_CHARS = frozenset("/\\\0:") | frozenset(chr(c) for c in range(32)) | {"\x7f"}


@dataclasses.dataclass
class HttpReply:
    status: int
    headers: list[tuple[str, str]]
    body: bytes

    @property
    def reason(self) -> str:
        return http.HTTPStatus(self.status).phrase


class _Refuse(Exception):
    def __init__(self, status: int, text: str) -> None:
        super().__init__(text)
        self.status = status
        self.text = text


def _header(headers: Any, name: str) -> list[str]:
    if headers is None:
        return []
    if hasattr(headers, "get_all"):
        return list(headers.get_all(name))
    v = headers.get(name) if hasattr(headers, "get") else None
    if v is None:
        for k, x in dict(headers).items():
            if k.lower() == name.lower():
                v = x
                break
    return [] if v is None else [v]


def _same(given: str | None, token: str) -> bool:
    return isinstance(given, str) and hmac.compare_digest(
        given.encode("utf-8", "surrogatepass"), token.encode("utf-8", "surrogatepass"))


def check_origin(headers: Any, loopback_only: bool) -> str | None:
    """Why a request's ``Host``/``Origin`` is refused (None: accepted).

    A browser page on another site may open a WebSocket to 127.0.0.1 (WebSockets are not
    bound by the same-origin policy): a browser's upgrade request carries ``Origin``, which
    must then name this server (the ``Host`` it asked for). On a loopback server the ``Host``
    must be a loopback name, which stops DNS rebinding (a hostile name resolving to
    127.0.0.1). Non-browser clients send no ``Origin``."""
    hosts = _header(headers, "Host")
    host = hosts[0].strip().lower() if hosts else ""
    if loopback_only and host:
        name = host.rsplit(":", 1)[0] if not host.startswith("[") else host[1:host.find("]")]
        if name not in LOOPBACK:
            return f"host {host!r} is not this server's loopback address"
    origins = _header(headers, "Origin")
    if not origins:
        return None
    origin = origins[0].strip().lower()
    parts = urllib.parse.urlsplit(origin) if origin != "null" else None
    if parts is None or parts.scheme not in ("http", "https") or parts.netloc != host:
        return f"origin {origins[0][:100]!r} is not this server ({host!r})"
    return None


class StaticSite:
    """Decides and reads the answer to one plain HTTP request."""

    def __init__(self, root: str | Path | None = None, token: str | None = None,
                 get_asset: Callable[[str], tuple[bytes, str]] | None = None,
                 asset_names: Callable[[], list[str]] | None = None) -> None:
        self.root = Path(root) if root is not None else DEFAULT_STATIC_ROOT
        self.token = token
        self.get_asset = get_asset or _assets.get_asset
        self.asset_names = asset_names or _assets.asset_names

    # -- entry -----------------------------------------------------------------------------------
    def respond(self, method: str, target: str, headers: Any = None) -> HttpReply:
        head = method == "HEAD"
        try:
            if method not in ("GET", "HEAD"):
                raise _Refuse(405, f"method {method[:20]!r} not allowed (GET or HEAD)")
            if len(target) > MAX_TARGET:
                raise _Refuse(414, f"request target longer than {MAX_TARGET} characters")
            path, _, query = target.partition("?")
            path = path.partition("#")[0]
            if not path.startswith("/"):
                raise _Refuse(400, "the request target must be a path starting with '/'")
            cookie = None
            if self.token is not None:
                cookie = self._check_token(query, headers)
            status, ctype, body = self._route(path)
        except _Refuse as r:
            reply = self.text_reply(r.status, r.text + "\n")
            if r.status == 405:
                reply.headers.append(("Allow", "GET, HEAD"))
            return self._head(reply) if head else reply
        headers_out = [("Content-Type", ctype), ("Content-Length", str(len(body)))]
        headers_out += self._common()
        if cookie is not None:
            headers_out.append(("Set-Cookie", cookie))
        reply = HttpReply(status, headers_out, body)
        return self._head(reply) if head else reply

    # -- parts -----------------------------------------------------------------------------------
    @staticmethod
    def _common() -> list[tuple[str, str]]:
        return [("Cache-Control", "no-cache"), ("X-Content-Type-Options", "nosniff"),
                ("Referrer-Policy", "no-referrer"), ("X-Frame-Options", "DENY"),
                ("Date", email.utils.formatdate(usegmt=True)), ("Connection", "close")]

    def text_reply(self, status: int, text: str) -> HttpReply:
        body = text.encode("utf-8")
        return HttpReply(status, [("Content-Type", "text/plain; charset=utf-8"),
                                  ("Content-Length", str(len(body))), *self._common()], body)

    @staticmethod
    def _head(reply: HttpReply) -> HttpReply:
        return HttpReply(reply.status, reply.headers, b"")

    def _check_token(self, query: str, headers: Any) -> str | None:
        """None or the Set-Cookie value to send with the index page; raises 401."""
        given = None
        try:
            q = urllib.parse.parse_qs(query, keep_blank_values=True, max_num_fields=20)
        except ValueError:
            q = {}
        if q.get("token"):
            given = q["token"][0]
            if _same(given, self.token):
                return (f"{TOKEN_COOKIE}={urllib.parse.quote(self.token, safe='')}; HttpOnly; "
                        "SameSite=Strict; Path=/")
        for line in _header(headers, "Cookie"):
            for part in line.split(";"):
                k, sep, v = part.strip().partition("=")
                if sep and k == TOKEN_COOKIE and _same(urllib.parse.unquote(v), self.token):
                    return None
        raise _Refuse(401, "this server needs its token: open the address `fabflow serve` "
                           "printed (with ?token=...)")

    def _segments(self, raw: str) -> list[str]:
        segs = []
        for s in raw.split("/"):
            if "\\" in s:
                raise _Refuse(400, "backslashes are not allowed in paths")
            try:
                d = urllib.parse.unquote(s, encoding="utf-8", errors="strict")
            except UnicodeDecodeError:
                raise _Refuse(400, "the path is not UTF-8 after percent-decoding") from None
            if any(c in _BAD_CHARS for c in d):
                raise _Refuse(400, "a path segment holds an encoded slash, backslash, colon or "
                                   "control character")
            if d in ("", ".", "..") or d.startswith("."):
                raise _Refuse(404, "not found")
            segs.append(d)
        return segs

    def _route(self, path: str) -> tuple[int, str, bytes]:
        if path == "/":
            return self._file(["editor", "index.html"])
        if path.startswith("/static/"):
            return self._file(self._segments(path[len("/static/"):]))
        if path.startswith("/assets/"):
            name = "/".join(self._segments(path[len("/assets/"):]))
            if not _assets.valid_asset_name(name) or name not in self.asset_names():
                raise _Refuse(404, "no such asset")
            try:
                data, ctype = self.get_asset(name)
            except _assets.AssetError as exc:
                raise _Refuse(500, str(exc)[:500]) from None
            return 200, ctype, data
        raise _Refuse(404, "not found")

    def _file(self, segs: list[str]) -> tuple[int, str, bytes]:
        root = self.root.resolve()
        p = root.joinpath(*segs)
        try:
            real = p.resolve(strict=True)
        except (OSError, RuntimeError):  # missing, or a symlink loop
            raise _Refuse(404, "not found") from None
        if not real.is_relative_to(root) or not real.is_file():
            raise _Refuse(404, "not found")  # outside the folder (a symlink out), a directory
        try:
            size = real.stat().st_size
            if size > MAX_FILE:
                raise _Refuse(404, "not found")
            with open(real, "rb") as fh:
                body = fh.read(MAX_FILE + 1)
        except OSError:
            raise _Refuse(404, "not found") from None
        ctype = CONTENT_TYPES.get(real.suffix.lower(), "application/octet-stream")
        return 200, ctype, body
