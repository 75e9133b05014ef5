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


def test_serve_with_hops_answers_both():
    """fabflow serve --hops PORT: the editor, the bridge and Hops' HTTP side from one command."""
    import json
    import socket

    with socket.socket() as so:  # a free port for the Hops listener
        so.bind(("127.0.0.1", 0))
        hops_port = so.getsockname()[1]
    p, url = _serve(["--graphs", "graphs", "--hops", str(hops_port)])
    try:
        t0 = time.monotonic()
        line = ""
        while time.monotonic() - t0 < 30 and not line.startswith("Hops endpoints: "):
            line = p.stderr.readline()
        assert line.strip() == f"Hops endpoints: http://127.0.0.1:{hops_port}/", line
        c = http.client.HTTPConnection("127.0.0.1", hops_port, timeout=10)
        c.request("GET", "/")
        r = c.getresponse()
        functions = json.loads(r.read())
        assert r.status == 200 and any(f["Uri"] == "/trivial" for f in functions), functions
        import urllib.parse

        u = urllib.parse.urlsplit(url)
        c = http.client.HTTPConnection(u.hostname, u.port, timeout=10)
        c.request("GET", "/")
        assert c.getresponse().status == 200
    finally:
        p.terminate()
        p.wait(20)
    assert p.returncode is not None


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


# ---------------------------------------------------------------------------------------------
# protocol 1.1: the editor's messages
from fabflow.server import protocol as P  # noqa: E402
from fabflow.server.client import BridgeError  # noqa: E402

MAIN_YAML = """\
# an editable graph: comments and order must survive a save
fabflow: 1
name: editable
description: Scale a mesh, count its faces, add a number, pass it through a subgraph.
inputs:
  mesh: {type: Mesh, default: {node: mesh.primitive, params: {shape: grid, resolution: 4}}}
  b: {type: float, default: 1.0}   # the addend
nodes:
  scaled: {type: bt.scale, in: {mesh: $mesh}, params: {k: 2.0}}  # doubled
  faces: {type: bt.count_faces, in: {mesh: scaled}}
  plus:
    type: bt.add
    in: {a: faces}
    params: {b: $b}
  sub: {type: parts/sub.yaml, in: {x: plus}}
outputs:
  total: plus
  same: sub.y
"""
SUB_YAML = """\
fabflow: 1
name: sub
inputs:
  x: {type: float}
nodes:
  same: {type: bt.identity, in: {x: $x}}
outputs:
  y: same
"""


@pytest.fixture()
def edit_graphs(tmp_path):
    g = tmp_path / "graphs"
    (g / "parts").mkdir(parents=True)
    (g / "editable.yaml").write_text(MAIN_YAML)
    (g / "parts" / "sub.yaml").write_text(SUB_YAML)
    (g / "broken.yaml").write_text(MAIN_YAML.replace("bt.count_faces", "bt.count_facez")
                                   .replace("k: 2.0", "k: 5000.0"))
    return g


@pytest.fixture()
def edit_server(edit_graphs):
    s = ServerThread(config(graphs=[str(edit_graphs)], allow_edit=True, allow_inline=False))
    yield s
    s.stop()


@pytest.fixture()
def ro_server(edit_graphs):
    s = ServerThread(config(graphs=[str(edit_graphs)], allow_edit=False, allow_inline=False))
    yield s
    s.stop()


def _session(server, fn):
    async def go():
        c = await connect(server)
        try:
            return await fn(c)
        finally:
            assert c.schema_problems == [], c.schema_problems
            await c.close()
    return arun(go())


def test_hello_1_1_capabilities(edit_server, ro_server):
    assert P.PROTOCOL_VERSION == "1.1"

    async def hello(c):
        return c.server_hello

    h = _session(edit_server, hello)
    assert h["version"] == "1.1" and h["allow_edit"] is True
    assert {"graph_source", "node_outputs", "edit"} <= set(h["capabilities"])
    h = _session(ro_server, hello)
    assert h["allow_edit"] is False and "edit" not in h["capabilities"]
    assert "graph_source" in h["capabilities"]


def test_a_1_0_client_still_works(edit_server):
    async def go():
        async with websockets.connect(edit_server.url) as ws:
            await ws.send('{"type": "hello", "version": "1.0"}')
            import json

            h = json.loads(await ws.recv())
            await ws.send('{"type": "list_graphs", "id": 1}')
            g = json.loads(await ws.recv())
            return h, g

    h, g = arun(go())
    assert h["type"] == "hello" and g["type"] == "graphs"


def test_get_graph_gives_source_model_ports_and_subgraphs(edit_server, edit_graphs):
    async def go(c):
        return await c.request({"type": "get_graph", "graph": "editable"})

    r = _session(edit_server, go)
    assert r["type"] == "graph_source" and r["name"] == "editable"
    assert r["file"] == "editable.yaml" and r["yaml"] == MAIN_YAML
    m = r["model"]
    assert list(m) == ["fabflow", "name", "description", "inputs", "nodes", "outputs"]
    assert m["nodes"]["scaled"] == {"type": "bt.scale", "in": {"mesh": "$mesh"},
                                    "params": {"k": 2.0}}
    assert m["nodes"]["plus"]["params"] == {"b": "$b"}
    assert r["editable"] is True
    ports = r["ports"]
    assert set(ports) == {"scaled", "faces", "plus", "sub"}
    assert ports["scaled"]["inputs"] == {"mesh": "Mesh"}
    assert ports["scaled"]["outputs"] == {"out": "Mesh"}
    assert ports["faces"]["outputs"] == {"out": "int"}
    assert ports["sub"] == {"inputs": {"x": "float"}, "outputs": {"y": "Any"},
                            "mapped": False}
    assert r["subgraphs"] == {"sub": "parts/sub"}
    assert r["problems"] == []


def test_get_graph_of_the_real_stool():
    from fabflow.engine.registry import default_registry

    root = Path(__file__).resolve().parents[2] / "graphs"
    s = ServerThread(config(graphs=[str(root)], allow_edit=False), registry=default_registry())
    try:
        async def go(c):
            return (await c.request({"type": "get_graph", "graph": "frameform_stool"}),
                    await c.describe_graph("frameform_stool"))

        r, desc = _session(s, go)
    finally:
        s.stop()
    assert r["editable"] is False  # no --allow-edit
    assert set(r["ports"]) == set(r["model"]["nodes"])
    assert r["ports"]["fem"]["outputs"]["von_mises"] == "ScalarField"
    assert r["ports"]["parameterize"]["mapped"] is True
    assert r["subgraphs"] == {"ff2": "frameform_optimize"}
    ff2_in = set(r["ports"]["ff2"]["inputs"])
    assert {"frames", "target"} <= ff2_in
    assert r["model"]["inputs"]["seeds"]["default"][0] == [0.12, 0.0, 0.225]
    assert {p["node"] for p in desc["params"]} <= set(r["model"]["nodes"]) | {"$surface"}


def test_get_graph_of_an_invalid_graph_names_node_and_field(edit_server):
    async def go(c):
        return await c.request({"type": "get_graph", "graph": "broken"})

    r = _session(edit_server, go)
    probs = {(p["node"], p["field"]) for p in r["problems"]}
    assert ("faces", None) in probs          # unknown node type
    assert ("scaled", "k") in probs          # out of range
    assert "faces" not in r["ports"] and "scaled" in r["ports"]
    assert all(p["line"] >= 1 for p in r["problems"])


def test_get_graph_unknown(edit_server):
    async def go(c):
        with pytest.raises(BridgeError) as ei:
            await c.request({"type": "get_graph", "graph": "../etc/passwd"})
        return ei.value

    e = _session(edit_server, go)
    assert e.code == "unknown_graph" and e.path == "/graph"


def _model(server, name="editable"):
    async def go(c):
        return (await c.request({"type": "get_graph", "graph": name}))["model"]
    return _session(server, go)


def test_validate_graph_problems_on_node_and_field(edit_server):
    m = _model(edit_server)

    async def validate(c, model, graph="editable"):
        msg = {"type": "validate_graph", "model": model}
        if graph:
            msg["graph"] = graph
        return await c.request(msg)

    def run(model, graph="editable"):
        return _session(edit_server, lambda c: validate(c, model, graph))

    ok = run(m)
    assert ok["type"] == "validation" and ok["ok"] is True and ok["problems"] == []
    assert set(ok["ports"]) == {"scaled", "faces", "plus", "sub"}
    # a param out of range
    import copy

    bad = copy.deepcopy(m)
    bad["nodes"]["scaled"]["params"]["k"] = 5000.0
    r = run(bad)
    assert not r["ok"]
    [p] = r["problems"]
    assert (p["node"], p["field"]) == ("scaled", "k") and "1000" in p["message"]
    assert "line" not in p  # positions in the generated YAML would mislead
    # an incompatible link: a Mesh into a float port, with the engine's reason
    bad = copy.deepcopy(m)
    bad["nodes"]["plus"]["in"]["a"] = "scaled"
    [p] = run(bad)["problems"]
    assert (p["node"], p["field"]) == ("plus", "a")
    assert "expects float" in p["message"] and "Mesh" in p["message"]
    # an unknown port, an unknown output port, an unknown node type, an unknown param
    bad = copy.deepcopy(m)
    bad["nodes"]["faces"]["in"] = {"mesh": "scaled", "mush": "scaled"}
    bad["nodes"]["plus"]["in"]["a"] = "faces.nope"
    bad["nodes"]["new"] = {"type": "bt.nosuch"}
    bad["nodes"]["scaled"]["params"]["q"] = 1
    probs = {(p["node"], p["field"]) for p in run(bad)["problems"]}
    assert {("faces", "mush"), ("plus", "a"), ("new", None), ("scaled", "q")} <= probs
    # a subgraph's missing required input is on the subgraph node
    bad = copy.deepcopy(m)
    del bad["nodes"]["sub"]["in"]
    assert ("sub", "x") in {(p["node"], p["field"]) for p in run(bad)["problems"]}
    # the ui section is accepted
    withui = copy.deepcopy(m)
    withui["ui"] = {"nodes": {"scaled": [10, 20]}, "camera": {"position": [1, 2, 3],
                                                              "target": [0, 0, 0]}}
    assert run(withui)["ok"]
    # a subgraph outside the allowed folders is refused, on its node
    bad = copy.deepcopy(m)
    bad["nodes"]["sub"]["type"] = "../../outside.yaml"
    [p] = [p for p in run(bad)["problems"] if p["node"] == "sub"]
    assert "outside" in p["message"]
    # the file itself (no model): with positions
    r = _session(edit_server, lambda c: c.request({"type": "validate_graph",
                                                     "graph": "broken"}))
    assert not r["ok"] and all("line" in p for p in r["problems"])


def test_validate_graph_refusals(edit_server):
    async def go(c):
        out = []
        for msg in ({"type": "validate_graph"},
                    {"type": "validate_graph", "model": []},
                    {"type": "validate_graph", "graph": "nope", "model": {}}):
            with pytest.raises(BridgeError) as ei:
                await c.request(msg)
            out.append(ei.value.code)
        r = await c.request({"type": "validate_graph", "model": {"nodes": "x"}})
        return out, r

    codes, r = _session(edit_server, go)
    assert codes == ["invalid_field", "invalid_field", "unknown_graph"]
    assert r["ok"] is False and r["problems"]


def test_engine_problems_carry_node_and_field():
    from fabflow.engine.graph import GraphError, parse_graph

    from .conftest import make_registry

    with pytest.raises(GraphError) as ei:
        parse_graph(MAIN_YAML.replace("k: 2.0", "k: -5000").replace("parts/sub.yaml",
                                                                    "bt.identity"),
                    registry=make_registry())
    probs = {(p.node, p.field) for p in ei.value.problems}
    assert ("scaled", "k") in probs
    # every problem of a node names it; the graph output's problem names no node
    for p in ei.value.problems:
        assert (p.to_dict()["node"] is None) == p.message.startswith("output "), p


# ---------------------------------------------------------------------------------------------
# 1.1 runs: edited models, node ports and inputs as outputs, early cutoff in the node states
def test_run_with_outputs_naming_node_ports_and_inputs(edit_server):
    import numpy as np

    async def go(c):
        full = await (await c.run("editable")).result(60)
        part = await (await c.run("editable", outputs=[
            "faces", "scaled.out", "$mesh", "$b", "sub", "sub.y", "total"])).result(60)
        errs = []
        for bad in (["faces.nope"], ["$nope"], ["nonode"], ["total", "nonode.x"]):
            with pytest.raises(BridgeError) as ei:
                await c.run("editable", outputs=bad)
            errs.append((ei.value.code, ei.value.path, ei.value.message))
        return full, part, errs

    full, part, errs = _session(edit_server, go)
    assert full.ok and full.outputs["total"] == full.outputs["same"]
    o = part.outputs
    assert set(o) == {"faces", "scaled.out", "$mesh", "$b", "sub", "sub.y", "total"}
    assert o["$b"] == 1.0
    mesh, scaled = o["$mesh"], o["scaled.out"]
    assert np.allclose(scaled.vertices, 2.0 * mesh.vertices)
    assert o["faces"] == len(mesh.faces) and o["total"] == o["faces"] + 1.0
    assert o["sub"] == o["sub.y"] == o["total"]
    assert part.missing == []
    # everything came from the session's cache after the full run
    assert all(n["state"] == "cached" for n in part.nodes.values()), part.nodes
    assert [e[:2] for e in errs] == [("invalid_field", "/outputs/0")] * 3 + [
        ("invalid_field", "/outputs/1")]
    assert "no output 'nope'" in errs[0][2]


def test_only_what_the_requested_port_needs_runs(edit_server):
    async def go(c):
        return await (await c.run("editable", outputs=["scaled"])).result(60)

    r = _session(edit_server, go)
    assert set(r.nodes) == {"$mesh", "scaled"}


def test_node_finished_unchanged_is_early_cutoff(edit_server):
    async def go(c):
        first: list = []
        await (await c.run("editable", on_event=first.append)).result(60)
        second: list = []
        r = await (await c.run("editable", overrides={"scaled.k": 3.0},
                               on_event=second.append)).result(60)
        return first, second, r

    first, second, r = _session(edit_server, go)
    fin1 = {e["node"]: e for e in first if e["type"] == "node_finished"}
    fin2 = {e["node"]: e for e in second if e["type"] == "node_finished"}
    assert not any(e.get("unchanged") for e in fin1.values())
    # scaled recomputed to a new mesh; faces recomputed to the same count (unchanged);
    # plus and the subgraph below it are then cache hits by content
    assert not fin2["scaled"]["cached"] and "unchanged" not in fin2["scaled"]
    assert not fin2["faces"]["cached"] and fin2["faces"]["unchanged"] is True
    assert fin2["plus"]["cached"] and fin2["sub/same"]["cached"]
    assert fin2["$mesh"]["cached"]
    assert r.nodes["faces"].get("unchanged") is True
    assert "unchanged" not in r.nodes["scaled"]


def test_run_an_edited_model(edit_server, ro_server):
    m = _model(edit_server)
    m["nodes"]["scaled"]["params"]["k"] = 10.0
    m["nodes"]["plus"]["params"]["b"] = 100.0
    m["ui"] = {"nodes": {"plus": [1, 2]}}

    async def go(c):
        r = await (await c.run("editable", model=m, outputs=["total", "scaled"])).result(60)
        errs = []
        bad = {**m, "nodes": {**m["nodes"], "plus": {**m["nodes"]["plus"],
                                                       "in": {"a": "scaled"}}}}
        for msg in ({"type": "run", "model": m},
                    {"type": "run", "graph": "editable", "model": bad},
                    {"type": "run", "graph": "nope", "model": m},
                    {"type": "run", "graph": "editable", "model": m, "yaml": "x: 1"}):
            with pytest.raises(BridgeError) as ei:
                await c.request(msg)
            errs.append((ei.value.code, ei.value.path))
        return r, errs

    r, errs = _session(edit_server, go)
    assert r.ok and r.outputs["total"] == len(r.outputs["scaled"].faces) + 100.0
    assert errs[0] == ("invalid_field", "/graph")
    assert errs[1][0] == "graph_invalid"
    assert errs[2] == ("unknown_graph", "/graph")
    assert errs[3][0] == "invalid_field"

    async def refused(c):
        with pytest.raises(BridgeError) as ei:
            await c.run("editable", model=m)
        return ei.value

    e = _session(ro_server, refused)
    assert e.code == "edit_not_allowed" and e.path == "/model"


# ---------------------------------------------------------------------------------------------
# saving
def test_save_graph_round_trip(edit_server, edit_graphs):
    import copy

    m = _model(edit_server)

    async def save(c, model, graph="editable"):
        return await c.request({"type": "save_graph", "graph": graph, "model": model})

    # unchanged: byte for byte
    r = _session(edit_server, lambda c: save(c, m))
    assert r["type"] == "saved" and r["changed"] is False and r["yaml"] == MAIN_YAML
    assert (edit_graphs / "editable.yaml").read_text() == MAIN_YAML
    # one param: one line changes, comments stay
    m2 = copy.deepcopy(m)
    m2["nodes"]["scaled"]["params"]["k"] = 3.5
    m2["ui"] = {"nodes": {"scaled": [100, 50], "plus": [300, 50]},
                "camera": {"position": [1.0, 1.0, 1.0], "target": [0.0, 0.0, 0.0]}}
    r = _session(edit_server, lambda c: save(c, m2))
    text = (edit_graphs / "editable.yaml").read_text()
    assert r["changed"] is True and r["yaml"] == text
    old, new = MAIN_YAML.splitlines(), text.splitlines()
    assert new[:len(old)] != old
    diff = [(a, b) for a, b in zip(old, new[:len(old)], strict=True) if a != b]
    assert diff == [("  scaled: {type: bt.scale, in: {mesh: $mesh}, params: {k: 2.0}}  # doubled",
                     "  scaled: {type: bt.scale, in: {mesh: $mesh}, params: {k: 3.5}}  # doubled")]
    assert new[len(old):] == ["ui:", "  nodes: {scaled: [100, 50], plus: [300, 50]}",
                              "  camera: {position: [1.0, 1.0, 1.0], target: [0.0, 0.0, 0.0]}"]
    # reloading gives the same model, and it runs with the new value
    again = _model(edit_server)
    assert again == m2

    async def run(c):
        return await (await c.run("editable", outputs=["scaled", "$mesh"])).result(60)

    res = _session(edit_server, run)
    import numpy as np

    assert np.allclose(res.outputs["scaled"].vertices, 3.5 * res.outputs["$mesh"].vertices)
    # no temporary files left behind
    assert sorted(p.name for p in edit_graphs.iterdir()) == ["broken.yaml", "editable.yaml",
                                                             "parts"]


def test_save_graph_refusals(edit_server, ro_server, edit_graphs, tmp_path):
    import copy

    m = _model(edit_server)
    outside = tmp_path / "outside.yaml"
    outside.write_text(MAIN_YAML)
    os.symlink(outside, edit_graphs / "linked.yaml")
    bad = copy.deepcopy(m)
    bad["nodes"]["scaled"]["params"]["k"] = 5000.0

    async def go(c):
        out = []
        for graph, model in (("linked", m), ("editable", bad), ("nope", m),
                             ("../outside", m)):
            with pytest.raises(BridgeError) as ei:
                await c.request({"type": "save_graph", "graph": graph, "model": model})
            out.append((ei.value.code, ei.value.path, ei.value.details))
        with pytest.raises(BridgeError) as ei:
            await c.request({"type": "save_graph", "graph": "editable"})
        out.append((ei.value.code, ei.value.path, None))
        return out

    out = _session(edit_server, go)
    assert out[0][0] == "edit_not_allowed"          # a symlink pointing out of --graphs
    assert out[1][0] == "graph_invalid"
    assert {(p["node"], p["field"]) for p in out[1][2]["problems"]} == {("scaled", "k")}
    assert out[2][0] == "unknown_graph" and out[3][0] == "unknown_graph"
    assert out[4][:2] == ("invalid_field", "/model")
    assert outside.read_text() == MAIN_YAML
    assert (edit_graphs / "editable.yaml").read_text() == MAIN_YAML

    async def refused(c):
        with pytest.raises(BridgeError) as ei:
            await c.request({"type": "save_graph", "graph": "editable", "model": m})
        return ei.value

    e = _session(ro_server, refused)
    assert e.code == "edit_not_allowed"
    assert (edit_graphs / "editable.yaml").read_text() == MAIN_YAML


# ---------------------------------------------------------------------------------------------
# graph_edit on the real stool graph
STOOL = Path(__file__).resolve().parents[2] / "graphs" / "frameform_stool.yaml"


def _task_keys(path: Path) -> dict[str, str]:
    """The structural task keys of every flat node: equal keys, identical runs."""
    from fabflow.engine.graph import flatten, load_graph
    from fabflow.engine.registry import default_registry
    from fabflow.engine.run import Engine

    g = load_graph(path, registry=default_registry())
    flat, _outs = flatten(g)
    e = Engine(registry=default_registry())
    return e._structural_keys(flat, e._order(flat))


def test_apply_model_on_the_stool(tmp_path):
    import copy
    import difflib

    from fabflow.server.graph_edit import apply_model, text_to_model

    text = STOOL.read_text()
    m = text_to_model(text)
    assert apply_model(text, m) == text  # unchanged model: byte for byte
    m2 = copy.deepcopy(m)
    m2["nodes"]["fem"]["params"]["thickness"] = 0.006
    new = apply_model(text, m2)
    diff = [ln for ln in difflib.unified_diff(text.splitlines(), new.splitlines(), n=0,
                                              lineterm="") if ln[:1] in "+-"][2:]
    assert diff == ["-    params: {thickness: 0.005}", "+    params: {thickness: 0.006}"]
    m3 = copy.deepcopy(m)
    m3["ui"] = {"nodes": {n: [40 * i, 20 * i] for i, n in enumerate(m["nodes"])},
                "camera": {"position": [0.8, -0.8, 0.6], "target": [0.0, 0.0, 0.22]}}
    with_ui = apply_model(text, m3)
    assert with_ui.startswith(text)  # the ui section is appended, nothing else moves
    tail = with_ui[len(text):]
    assert tail.startswith("ui:\n") and "camera:" in tail
    assert text_to_model(with_ui) == m3
    # the saved files load with the engine and run identically (same task keys)
    (tmp_path / "frameform_optimize.yaml").write_text(
        (STOOL.parent / "frameform_optimize.yaml").read_text())
    p_ui = tmp_path / "frameform_stool.yaml"
    p_ui.write_text(with_ui)
    assert _task_keys(p_ui) == _task_keys(STOOL)
    p2 = tmp_path / "thicker.yaml"
    p2.write_text(new)
    k0, k2 = _task_keys(STOOL), _task_keys(p2)
    assert set(k0) == set(k2)
    changed = {n for n in k0 if k0[n] != k2[n]}
    assert "fem" in changed and "supports" not in changed and "$surface" not in changed
    # and `fabflow validate` accepts the ui section
    out = subprocess.run([sys.executable, "-m", "fabflow.cli", "validate", str(p_ui)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def test_apply_model_edits_keep_comments_and_order():
    import copy

    from fabflow.server.graph_edit import apply_model, text_to_model

    m = text_to_model(MAIN_YAML)
    m2 = copy.deepcopy(m)
    del m2["nodes"]["sub"]
    del m2["outputs"]["same"]
    m2["nodes"]["extra"] = {"type": "bt.add", "in": {"a": "plus"}, "params": {"b": 2.0}}
    m2["nodes"]["plus"]["in"]["a"] = "faces.out"
    m2["inputs"]["b"]["default"] = 4.0
    m2["description"] = "on: yes"  # reads as a mapping/bool unquoted: must be quoted
    new = apply_model(MAIN_YAML, m2)
    assert text_to_model(new) == m2
    lines = new.splitlines()
    assert lines[0] == "# an editable graph: comments and order must survive a save"
    assert "  b: {type: float, default: 4.0}   # the addend" in lines
    assert "  scaled: {type: bt.scale, in: {mesh: $mesh}, params: {k: 2.0}}  # doubled" in lines
    assert [ln.split(":")[0].strip() for ln in lines if ln.startswith("  ") and
            not ln.startswith("   ")][:7] == ["mesh", "b", "scaled", "faces", "plus", "extra",
                                              "total"]
    assert "sub" not in new


def test_render_graph_without_allow_edit_writes_nothing(ro_server, edit_graphs):
    import copy

    m = _model(ro_server)
    m2 = copy.deepcopy(m)
    m2["nodes"]["faces"]["in"]["mesh"] = "$mesh"
    m2["ui"] = {"nodes": {"$mesh": [0, 0], "@outputs": [500, 0]}}

    async def go(c):
        same = await c.request({"type": "render_graph", "graph": "editable", "model": m})
        edited = await c.request({"type": "render_graph", "graph": "editable", "model": m2})
        with pytest.raises(BridgeError) as ei:
            await c.request({"type": "render_graph", "graph": "nope", "model": m})
        return same, edited, ei.value

    same, edited, err = _session(ro_server, go)
    assert same["yaml"] == MAIN_YAML and same["changed"] is False
    assert edited["changed"] is True and edited["problems"] == []
    assert "  faces: {type: bt.count_faces, in: {mesh: $mesh}}" in edited["yaml"]
    assert '"@outputs": [500, 0]' in edited["yaml"]
    assert "# doubled" in edited["yaml"] and "# the addend" in edited["yaml"]
    assert err.code == "unknown_graph"
    assert (edit_graphs / "editable.yaml").read_text() == MAIN_YAML


def test_hostile_models_and_names(edit_server, edit_graphs, tmp_path):
    """Odd models and names: every answer is a validation or a clean error, never internal;
    nothing outside --graphs is read through a model, nothing is written by a refused save."""
    secret = tmp_path / "secret.yaml"
    secret.write_text(SUB_YAML)
    deep: dict = {}
    cur = deep
    for _ in range(40):
        cur["x"] = {}
        cur = cur["x"]
    models = [
        {}, {"nodes": None}, {"nodes": []}, {"nodes": {"a": None}}, {"nodes": {"a": []}},
        {"nodes": {"1bad id": {"type": "bt.add"}}}, {"nodes": {"a": {"type": 5}}},
        {"nodes": {"a": {"type": "bt.add", "in": {"a": {"value": "x" * 10000}}}}},
        {"nodes": {"a": {"type": "bt.add", "params": {"b": 1e308}}}},
        {"nodes": {"a": {"type": "bt.add", "params": {"b": 10 ** 900}}}},
        {"nodes": {"a": {"type": str(secret)}}},
        {"nodes": {"a": {"type": "../" * 8 + "etc/passwd.yaml"}}},
        {"nodes": {"a": {"type": "bt.read_text", "params": {"path": "/etc/passwd"}}},
         "outputs": {"t": "a"}},
        {"fabflow": 2, "nodes": {}}, {"ui": deep, "nodes": {}},
        {"nodes": {"a": {"type": "bt.add", "in": {"a": "a"}}}},  # a cycle onto itself
    ]

    async def go(c):
        answers = []
        for m in models:
            for t in ("validate_graph", "render_graph", "save_graph"):
                try:
                    answers.append((t, await c.request({"type": t, "graph": "editable",
                                                        "model": m})))
                except BridgeError as exc:
                    answers.append((t, {"type": "error", "code": exc.code}))
        for name in ("../editable", "/etc/passwd", "..\\editable", "editable/../../x",
                     str(secret), "", "parts/../editable"):
            try:
                await c.request({"type": "get_graph", "graph": name})
                answers.append(("get_graph", {"type": "graph_source", "name": name}))
            except BridgeError as exc:
                answers.append(("get_graph", {"type": "error", "code": exc.code}))
        run = await c.run("editable", model=models[12], outputs=["t"])
        res = await run.result(30)
        return answers, res, await c.ping()

    answers, res, ping = _session(edit_server, go)
    assert ping < 5
    for t, a in answers:
        assert a["type"] != "error" or a["code"] in ("graph_invalid", "unknown_graph",
                                                      "invalid_field", "number_too_large"), (t, a)
    # only the valid ones are saved: the model reading /etc/passwd (a path is checked when the
    # node runs, not when the graph is written) and the empty graph with a deep ui section
    saves = [a["type"] for t, a in answers if t == "save_graph"]
    assert [i for i, x in enumerate(saves) if x == "saved"] == [12, 14], saves
    names = [a.get("name") for t, a in answers if t == "get_graph" and a["type"] != "error"]
    assert all(n in ("parts/../editable",) for n in names), names
    # the run of a model reading /etc/passwd: refused by the path rules when the node runs
    assert not res.ok and "/etc/passwd" in (res.nodes["a"]["error"] or "")
    from fabflow.server.graph_edit import text_to_model

    assert text_to_model((edit_graphs / "editable.yaml").read_text()) == models[14]
    assert sorted(p.name for p in edit_graphs.iterdir()) == ["broken.yaml", "editable.yaml",
                                                             "parts"]


GRAPH_FILES = sorted((Path(__file__).resolve().parents[2] / "graphs").glob("*.yaml"))


@pytest.mark.parametrize("path", GRAPH_FILES, ids=[p.stem for p in GRAPH_FILES])
def test_apply_model_changes_only_the_edited_lines_of_every_graph(path):
    """For every graph: one numeric param edited and a layout added. Only the line(s) of that
    param change (ruamel re-emits the whole file; the three-way merge keeps the rest as it was
    written, long lines and hand-wrapped mappings included), and ui: is appended."""
    import copy
    import difflib

    from fabflow.server.graph_edit import apply_model, text_to_model

    text = path.read_text()
    m = text_to_model(text)
    m2 = copy.deepcopy(m)
    hit = None
    for n in m2["nodes"].values():
        for k, v in (n.get("params") or {}).items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                n["params"][k] = v + 1
                hit = k
                break
        if hit:
            break
    m2["ui"] = {"nodes": {n: [10 * i, 5 * i] for i, n in enumerate(m2["nodes"])}}
    new = apply_model(text, m2)
    assert text_to_model(new) == m2
    body, sep, ui = new.partition("\nui:\n")
    assert sep and ui.startswith("  nodes:") and "\nui:" not in text
    removed = [ln for ln in difflib.unified_diff(text.splitlines(), body.splitlines(), n=0,
                                                 lineterm="")
               if ln.startswith("-") and not ln.startswith("---")]
    added = [ln for ln in difflib.unified_diff(text.splitlines(), body.splitlines(), n=0,
                                               lineterm="")
             if ln.startswith("+") and not ln.startswith("+++")]
    if hit is None:
        assert removed == added == []
    else:
        assert 1 <= len(removed) <= 2 and 1 <= len(added) <= 2, (removed, added)
        assert hit in "".join(removed) and hit in "".join(added)
