"""The editor's server side (issue #15): HTTP on the bridge's port, protocol 1.1.

HTTP is tested against a real server over raw sockets and http.client (the attack list:
traversal in every spelling, symlinks out, NUL, long paths, other methods, tokens, origins).
"""

from __future__ import annotations

import asyncio
import http.client
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import websockets

from fabflow.engine import assets
from fabflow.server.static_files import StaticSite

from .conftest import ServerThread, arun, config, connect

SECRET = b"TOP-SECRET-CONTENT-0451"


# ---------------------------------------------------------------------------------------------
# a static folder of our own, with a secret beside it and symlinks pointing out
@pytest.fixture(scope="module")
def site_dir(tmp_path_factory):
    base = tmp_path_factory.mktemp("site")
    (base / "secret.txt").write_bytes(SECRET)
    (base / "outside").mkdir()
    (base / "outside" / "x.js").write_bytes(SECRET)
    root = base / "static"
    ed = root / "editor"
    ed.mkdir(parents=True)
    (ed / "index.html").write_text("<!doctype html><title>fabflow editor</title>")
    (ed / "main.js").write_text("export const x = 1;\n")
    (ed / "editor.css").write_text("body { margin: 0 }\n")
    (ed / "data.json").write_text('{"a": 1}\n')
    (ed / "pic.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 16)
    (ed / "blob.bin").write_bytes(b"\1\2\3")
    (ed / ".hidden.js").write_bytes(SECRET)
    (ed / "sub").mkdir()
    (ed / "sub" / "deep.mjs").write_text("export default 2;\n")
    os.symlink(base / "secret.txt", ed / "link_out.js")
    os.symlink(base / "outside", ed / "dir_out")
    os.symlink(ed / "main.js", ed / "link_in.js")  # a symlink that stays inside is fine
    return root


@pytest.fixture(scope="module")
def web(site_dir):
    s = ServerThread(config(static_root=str(site_dir)))
    yield s
    s.stop()


@pytest.fixture(scope="module")
def web_token(site_dir):
    s = ServerThread(config(static_root=str(site_dir), token="s3cr:et t&k"))
    yield s
    s.stop()


def raw(server: ServerThread, request: bytes, timeout: float = 5.0) -> tuple[int | None, bytes]:
    """Send raw bytes, read the whole answer: (status or None, everything received)."""
    with socket.create_connection(("127.0.0.1", server.server.port), timeout=timeout) as s:
        s.sendall(request)
        chunks = []
        while True:
            try:
                b = s.recv(65536)
            except (ConnectionResetError, TimeoutError):
                break
            if not b:
                break
            chunks.append(b)
    data = b"".join(chunks)
    status = None
    if data.startswith(b"HTTP/1.1 "):
        status = int(data[9:12])
    return status, data


def get_raw(server: ServerThread, path: bytes, method: bytes = b"GET",
            extra: bytes = b"") -> tuple[int | None, bytes]:
    return raw(server, method + b" " + path + b" HTTP/1.1\r\nHost: 127.0.0.1\r\n" + extra
               + b"\r\n")


def get(server: ServerThread, path: str, headers: dict | None = None, method: str = "GET"):
    c = http.client.HTTPConnection("127.0.0.1", server.server.port, timeout=10)
    try:
        c.request(method, path, headers=headers or {})
        r = c.getresponse()
        return r.status, {k.lower(): v for k, v in r.getheaders()}, r.read()
    finally:
        c.close()


# ---------------------------------------------------------------------------------------------
# serving
def test_index_and_static_files_with_their_content_types(web, site_dir):
    st, h, body = get(web, "/")
    assert st == 200 and body == (site_dir / "editor" / "index.html").read_bytes()
    assert h["content-type"] == "text/html; charset=utf-8"
    assert h["cache-control"] == "no-cache" and h["x-content-type-options"] == "nosniff"
    assert int(h["content-length"]) == len(body)
    assert "set-cookie" not in h  # no token, no cookie
    for path, ctype in (("editor/main.js", "text/javascript; charset=utf-8"),
                        ("editor/sub/deep.mjs", "text/javascript; charset=utf-8"),
                        ("editor/editor.css", "text/css; charset=utf-8"),
                        ("editor/data.json", "application/json"),
                        ("editor/pic.png", "image/png"),
                        ("editor/blob.bin", "application/octet-stream"),
                        ("editor/link_in.js", "text/javascript; charset=utf-8")):
        st, h, body = get(web, "/static/" + path)
        assert st == 200, path
        assert h["content-type"] == ctype, path
        assert body == (site_dir / path).read_bytes()


def test_the_package_static_folder_is_the_default():
    site = StaticSite()
    r = site.respond("GET", "/static/vendor/manifest.json")
    assert r.status == 200 and dict(r.headers)["Content-Type"] == "application/json"
    assert b'"three"' in r.body


def test_head_gives_headers_without_body(web, site_dir):
    st, data = get_raw(web, b"/static/editor/main.js", b"HEAD")
    assert st == 200
    head, _, body = data.partition(b"\r\n\r\n")
    assert body == b""
    n = len((site_dir / "editor" / "main.js").read_bytes())
    assert f"content-length: {n}".encode() in head.lower()


def test_no_directory_listing(web):
    for p in ("/static/", "/static/editor", "/static/editor/", "/static/editor/sub",
              "/static", "/static/editor/dir_out", "/static/editor/dir_out/"):
        st, _, body = get(web, p)
        assert st == 404, p
        assert b"main.js" not in body and b"index.html" not in body


def test_unknown_paths_are_404(web):
    for p in ("/index.html", "/favicon.ico", "/editor/main.js", "/staticx/editor/main.js",
              "/assets/", "/assets/nope.json", "/static/editor/missing.js"):
        assert get(web, p)[0] == 404, p


ATTACKS = [
    # (raw request path, allowed statuses)
    (b"/static/../secret.txt", (404,)),
    (b"/static/editor/../../secret.txt", (404,)),
    (b"/static/%2e%2e/secret.txt", (404,)),
    (b"/static/%2E%2E/secret.txt", (404,)),
    (b"/static/editor/%2e%2e/%2e%2e/secret.txt", (404,)),
    (b"/static/.%2e/secret.txt", (404,)),
    (b"/static/..%2fsecret.txt", (400,)),
    (b"/static/%2e%2e%2fsecret.txt", (400,)),
    (b"/static/editor%2f..%2f..%2fsecret.txt", (400,)),
    (b"/static/%252e%252e/secret.txt", (404,)),  # double encoding stays a literal name
    (b"/static/..\\secret.txt", (400,)),
    (b"/static/editor\\..\\..\\secret.txt", (400,)),
    (b"/static/%5c..%5csecret.txt", (400,)),
    (b"/static//etc/passwd", (404,)),
    (b"/static/%2fetc%2fpasswd", (400,)),
    (b"//etc/passwd", (404,)),
    (b"/static/C:/Windows/win.ini", (400,)),
    (b"/static/C%3a%5cWindows", (400,)),
    (b"/static/editor/main.js%00.png", (400,)),
    (b"/static/editor/%00", (400,)),
    (b"/static/editor/main.js%0a", (400,)),
    (b"/static/%c0%ae%c0%ae/secret.txt", (400,)),  # overlong UTF-8 for '..'
    (b"/static/editor/link_out.js", (404,)),       # symlink to a file outside
    (b"/static/editor/dir_out/x.js", (404,)),      # symlink to a folder outside
    (b"/static/editor/.hidden.js", (404,)),
    (b"/static/editor/%2ehidden.js", (404,)),
    (b"/../secret.txt", (404,)),
    (b"/assets/../secret.txt", (404,)),
    (b"/assets/%2e%2e/secret.txt", (404,)),
    (b"http://127.0.0.1/../secret.txt", (400,)),   # absolute-form target
    (b"*", (400,)),
    (b"secret.txt", (400,)),
]


@pytest.mark.parametrize("path,statuses", ATTACKS, ids=[a[0].decode("latin-1") for a in ATTACKS])
def test_nothing_outside_the_static_folder(web, path, statuses):
    st, data = get_raw(web, path)
    assert st in statuses, (path, data[:200])
    assert SECRET not in data


def test_non_ascii_and_very_long_paths(web):
    st, data = get_raw(web, b"/static/\xc3\xa9/secret.txt")
    assert st is None or 400 <= st < 500  # websockets refuses non-ASCII request lines
    assert SECRET not in data
    st, data = get_raw(web, b"/static/" + b"a/" * 1100 + b"main.js")
    assert st == 414
    st, data = get_raw(web, b"/static/" + b"a" * 9000)
    assert st is None or 400 <= st < 500  # over websockets' 8 KiB request line
    assert get(web, "/static/editor/main.js")[0] == 200  # and the server is fine


@pytest.mark.parametrize("method", [b"POST", b"PUT", b"DELETE", b"OPTIONS", b"PATCH", b"TRACE",
                                    b"CONNECT", b"PROPFIND"])
def test_only_get_and_head(web, method):
    st, data = get_raw(web, b"/static/editor/main.js", method, b"Content-Length: 0\r\n")
    assert st == 405, data[:200]
    assert b"allow: get, head" in data.lower()
    assert b"export const" not in data


def test_a_request_body_is_refused(web):
    st, data = raw(web, b"POST /static/editor/main.js HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                        b"Content-Length: 5\r\n\r\nhello")
    assert st is None or 400 <= st < 500
    assert b"export const" not in data


# ---------------------------------------------------------------------------------------------
# token
TOKEN_Q = "token=s3cr%3Aet%20t%26k"


def test_token_by_query_sets_the_cookie(web_token):
    st, h, body = get(web_token, "/?" + TOKEN_Q)
    assert st == 200 and b"fabflow editor" in body
    cookie = h["set-cookie"]
    assert cookie.startswith("fabflow_token=")
    for attr in ("HttpOnly", "SameSite=Strict", "Path=/"):
        assert attr in cookie
    value = cookie.split(";")[0]
    st, h, body = get(web_token, "/static/editor/main.js", {"Cookie": f"a=b; {value}"})
    assert st == 200 and body.startswith(b"export")


def test_token_required_everywhere(web_token):
    for p in ("/", "/static/editor/main.js", "/assets/x", "/static/../secret.txt",
              "/nope", "/?token=wrong", "/?token=", "/?tok=s3cr"):
        st, h, body = get(web_token, p)
        assert st == 401, p
        assert "set-cookie" not in h and SECRET not in body and b"export" not in body
    for cookie in ("fabflow_token=wrong", "fabflow_token=", "other=s3cr%3Aet%20t%26k",
                   "fabflow_token=s3cr:et"):
        st, _, body = get(web_token, "/static/editor/main.js", {"Cookie": cookie})
        assert st == 401, cookie
    st, data = get_raw(web_token, b"/static/editor/main.js", b"DELETE")
    assert st == 405  # methods are refused before anything else


def test_the_token_still_guards_the_websocket(web_token):
    from fabflow.server.client import BridgeError

    async def go():
        with pytest.raises(BridgeError):
            await connect(web_token)
        c = await connect(web_token, token="s3cr:et t&k")
        graphs = await c.list_graphs()
        await c.close()
        return graphs

    assert arun(go())


# ---------------------------------------------------------------------------------------------
# origin and host: other sites' pages and DNS rebinding
def test_websocket_from_another_origin_is_refused(web):
    async def go(origin):
        async with websockets.connect(web.url, origin=origin, open_timeout=5) as ws:
            await ws.send('{"type": "hello", "version": "1.0"}')
            return await ws.recv()

    port = web.server.port
    assert '"hello"' in arun(go(f"http://127.0.0.1:{port}"))
    for bad in ("http://evil.example", f"http://evil.example:{port}", "null",
                f"http://127.0.0.1:{port + 1}", f"file://127.0.0.1:{port}"):
        with pytest.raises(websockets.exceptions.InvalidStatus) as ei:
            arun(go(bad))
        assert ei.value.response.status_code == 403, bad


def test_dns_rebinding_host_is_refused(web):
    st, data = raw(web, b"GET /static/editor/main.js HTTP/1.1\r\nHost: evil.example:80\r\n\r\n")
    assert st == 403 and b"export" not in data
    for host in (b"127.0.0.1", b"localhost:1234", b"[::1]:5"):
        st, _ = raw(web, b"GET /static/editor/main.js HTTP/1.1\r\nHost: " + host + b"\r\n\r\n")
        assert st == 200, host


def test_websocket_and_http_share_the_port(web):
    async def go():
        c = await connect(web)
        g = await c.list_graphs()
        res = await (await c.run("identity", inputs={"x": 3})).result(30)
        await c.close()
        return g, res

    g, res = arun(go())
    assert any(x["name"] == "identity" for x in g)
    assert res.ok
    assert get(web, "/")[0] == 200


# ---------------------------------------------------------------------------------------------
# assets
def test_assets_are_served_from_the_registry(web):
    calls = []

    def make() -> bytes:
        calls.append(1)
        return b'{"links": []}'

    assets.register_asset("test/robot.json", "application/json", make)
    assets.register_asset("test/broken.bin", "application/octet-stream",
                          lambda: 1 / 0)
    try:
        for _ in range(3):
            st, h, body = get(web, "/assets/test/robot.json")
            assert st == 200 and body == b'{"links": []}'
            assert h["content-type"] == "application/json"
        assert len(calls) == 1  # made once
        st, _, body = get(web, "/assets/test/broken.bin")
        assert st == 500 and b"ZeroDivisionError" in body
        assert get(web, "/assets/test/ROBOT.json")[0] == 404
        assert get(web, "/assets/test//robot.json")[0] == 404
    finally:
        assets._producers.pop("test/robot.json", None)
        assets._producers.pop("test/broken.bin", None)


def test_asset_names_are_checked():
    for bad in ("", "/abs", "a/../b", "../x", "A.json", "a b", "a\\b", "x/", "a//b", ".",
                "a/./b", "é", "a" * 201):
        assert not assets.valid_asset_name(bad), bad
        with pytest.raises(ValueError):
            assets.register_asset(bad, "text/plain", lambda: b"")
    with pytest.raises(ValueError):
        assets.register_asset("ok.txt", "text/plain\r\nX-Evil: 1", lambda: b"")
    with pytest.raises(assets.AssetError):
        assets.get_asset("never/registered.json")


# ---------------------------------------------------------------------------------------------
# fabflow serve prints the editor's address
def _serve(args: list[str]) -> tuple[subprocess.Popen, str]:
    p = subprocess.Popen([sys.executable, "-m", "fabflow.server.cli", "serve", "--port", "0",
                          "--executor", "serial", *args], stderr=subprocess.PIPE, text=True,
                         cwd=Path(__file__).parent)
    t0 = time.monotonic()
    lines = []
    while time.monotonic() - t0 < 60:
        line = p.stderr.readline()
        if not line:
            break
        lines.append(line)
        if line.startswith("editor: "):
            return p, line.split(" ", 1)[1].strip()
    p.kill()
    raise AssertionError("no editor line:\n" + "".join(lines))


@pytest.mark.parametrize("token", [None, "tok/en 1"])
def test_serve_prints_the_editor_address(token):
    args = ["--graphs", "graphs", "--allow-edit"] + (["--token", token] if token else [])
    p, url = _serve(args)
    try:
        import urllib.parse

        u = urllib.parse.urlsplit(url)
        assert u.scheme == "http" and u.hostname == "127.0.0.1" and u.path == "/"
        if token:
            assert urllib.parse.parse_qs(u.query) == {"token": [token]}
        else:
            assert u.query == ""
        c = http.client.HTTPConnection(u.hostname, u.port, timeout=10)
        c.request("GET", u.path + ("?" + u.query if u.query else ""))
        r = c.getresponse()
        assert r.status == 200 and b"<html" in r.read().lower()

        async def hello():
            async with websockets.connect(f"ws://127.0.0.1:{u.port}") as ws:
                await ws.send('{"type":"hello","version":"1.1"%s}'
                              % (f',"token":"{token}"' if token else ""))
                return await ws.recv()

        assert '"type":"hello"' in asyncio.run(hello())
    finally:
        p.terminate()
        p.wait(20)
