"""The editor's browser tests: a real server and the system Chromium driven by Playwright.

- ``editor_server`` (package): a real :class:`BridgeServer` in a thread on port 0, over a tmp
  copy of ``graphs/`` (plus the small graphs in ``EXTRA_GRAPHS``) with ``allow_edit``, the
  installed nodes plus the bridge tests' tiny nodes (``bt.fail`` for a failing node), the serial
  executor. Its own HTTP side serves the editor (``editor_server.page_url``).
- ``browser`` (package): headless system Chromium (``/usr/bin/chromium``; never downloaded),
  closed when the browser tests end: Playwright's sync API keeps an event loop running on the
  main thread while it lives, which would break later tests that call ``asyncio.run``.
- ``page``: a fresh page on the editor, connected and with its graph list loaded; the test
  fails on any console error or uncaught page error. ``shared_page``: the same, one page for
  the tests that need no fresh session (saves the page start, 2-4 s each on a loaded machine).

All tests here are marked ``browser`` (pyproject registers the marker). They are skipped
when Playwright or Chromium is missing (``make test`` installs Chromium).
"""

from __future__ import annotations

import asyncio
import shutil
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
VIEWPORT = {"width": 1600, "height": 900}

# small graphs written into the tmp graphs folder next to the real ones
EXTRA_GRAPHS = {
    "editor_failing.yaml": """\
fabflow: 1
name: editor-failing
description: One branch fails (bt.fail), the other finishes.
inputs:
  x: {type: float, default: 1.0}
nodes:
  good: {type: bt.add, in: {a: $x}, params: {b: 2.0}}
  bad: {type: bt.fail, params: {message: "bad node: deliberately broken"}}
  after: {type: bt.identity, in: {x: bad}}
  also: {type: bt.add, in: {a: good}, params: {b: 1.0}}
outputs:
  good: good
  after: after
  also: also
""",
    "editor_sleep.yaml": """\
fabflow: 1
name: editor-sleep
description: A node that takes a while (bt.sleep), for cancel and resume.
nodes:
  nap: {type: bt.sleep, params: {seconds: 1.5, steps: 15}}
  after: {type: bt.identity, in: {x: nap}}
outputs:
  after: after
""",
    "editor_small.yaml": """\
fabflow: 1
name: editor-small
description: A stool mesh and its statistics (fast), for link and save tests.
inputs:
  surface: {type: Mesh, default: {node: mesh.primitive, params: {shape: stool, resolution: 16}}}
nodes:
  info:
    type: mesh.info
    in: {mesh: $surface}
outputs:
  info: info
""",
}


def pytest_collection_modifyitems(items):
    here = Path(__file__).parent
    for item in items:
        if Path(str(item.fspath)).parent == here:
            item.add_marker(pytest.mark.browser)


def _registry():
    from fabflow.engine.registry import Registry, default_registry

    from .. import nodes_for_tests

    reg = Registry()
    base = default_registry()
    reg.specs.update(base.specs)
    reg.load_errors.update(base.load_errors)
    reg.add_module(nodes_for_tests)
    return reg


class EditorServer:
    """A BridgeServer on its own event loop in a background thread, over ``graphs_dir``."""

    def __init__(self, graphs_dir: Path, allow_edit: bool = True, token: str | None = None
                 ) -> None:
        from fabflow.server.app import BridgeServer, ServerConfig

        self.graphs_dir = graphs_dir
        self.config = ServerConfig(host="127.0.0.1", port=0, graphs=[str(graphs_dir)],
                                   allow_edit=allow_edit, token=token, executor="serial",
                                   grace=5.0,
                                   max_concurrent_runs=4, hello_timeout=10.0,
                                   ping_interval=None)
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True,
                                       name="editor-test-server")
        self.thread.start()
        self.server = BridgeServer(self.config, registry=_registry())
        self.call(self.server.start())
        self.ws_url = self.server.url
        self.http_url = f"http://127.0.0.1:{self.server.port}"
        self.page_url = self.http_url + "/" + (f"?token={token}" if token else "")

    def call(self, coro, timeout: float = 60.0):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def stop(self) -> None:
        self.call(self.server.close())
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(10)
        self.loop.close()


@pytest.fixture(scope="package")
def editor_graphs(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("editor") / "graphs"
    shutil.copytree(ROOT / "graphs", d)
    for name, text in EXTRA_GRAPHS.items():
        (d / name).write_text(text)
    # a copy of the stool for the save tests (the other tests keep the file as it is)
    stool = (d / "frameform_stool.yaml").read_text()
    assert "name: frameform-stool\n" in stool
    (d / "editor_save_stool.yaml").write_text(
        stool.replace("name: frameform-stool\n", "name: editor-save-stool\n"))
    return d


@pytest.fixture(scope="package")
def editor_server(editor_graphs):
    s = EditorServer(editor_graphs)
    yield s
    s.stop()


@pytest.fixture(scope="package")
def readonly_server(editor_graphs):
    """The same graphs on a server without allow_edit (save refused, "Save as" downloads)."""
    s = EditorServer(editor_graphs, allow_edit=False)
    yield s
    s.stop()


@pytest.fixture(scope="package")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} missing (make test installs Debian's chromium)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


class PageErrors:
    def __init__(self) -> None:
        self.errors: list[str] = []
        self.allowed: list[str] = []  # substrings of console errors a test expects

    def console(self, msg) -> None:
        if msg.type == "error":
            text = msg.text
            if not any(a in text for a in self.allowed):
                loc = msg.location or {}
                where = f"{loc.get('url')}:{loc.get('lineNumber')}"
                self.errors.append(f"console error: {text} ({where})")

    def page_error(self, exc) -> None:
        self.errors.append(f"page error: {exc}")


def open_editor(browser, editor_server, query: str = "", viewport=None):
    ctx = browser.new_context(viewport=viewport or VIEWPORT, device_scale_factor=1)
    page = ctx.new_page()
    errors = PageErrors()
    page.on("console", errors.console)
    page.on("pageerror", errors.page_error)
    url = editor_server.page_url
    if query:
        url += ("&" if "?" in url else "?") + query
    page.goto(url)
    page.wait_for_function("window.fabflow && window.fabflow.ready === true", timeout=30000)
    return ctx, page, errors


@pytest.fixture
def page_errors():
    return PageErrors()


@pytest.fixture
def page(browser, editor_server):
    ctx, pg, errors = open_editor(browser, editor_server)
    pg.fabflow_errors = errors
    yield pg
    try:
        problems = list(errors.errors)
    finally:
        ctx.close()
    assert not problems, "\n".join(problems)


@pytest.fixture(scope="package")
def _shared(browser, editor_server):
    ctx, pg, errors = open_editor(browser, editor_server)
    yield pg, errors
    ctx.close()


@pytest.fixture
def shared_page(_shared):
    """One editor page reused by the tests that need no fresh session (each opens its graph
    again, which resets the page's edit state; the server's session cache is kept). Fails the
    test on console errors like ``page``."""
    pg, errors = _shared
    errors.errors.clear()
    errors.allowed.clear()
    pg.fabflow_errors = errors
    yield pg
    problems = list(errors.errors)
    assert not problems, "\n".join(problems)
