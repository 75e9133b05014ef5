"""Fixtures of the bridge's tests: a real server (real engine, real graphs) on 127.0.0.1."""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import threading
from pathlib import Path

import pytest

from fabflow.engine.registry import Registry
from fabflow.server.app import BridgeServer, ServerConfig
from fabflow.server.client import AsyncClient

from . import nodes_for_tests

HERE = Path(__file__).parent
GRAPHS = HERE / "graphs"


def make_registry() -> Registry:
    reg = Registry()
    reg.add_module(nodes_for_tests)
    import fabflow.nodes.mesh.nodes as mesh_nodes

    reg.add_module(mesh_nodes)
    return reg


class ServerThread:
    """A BridgeServer on its own event loop in a background thread."""

    def __init__(self, config: ServerConfig, registry: Registry | None = None, **kw) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True,
                                       name="bridge-test-server")
        self.thread.start()
        self.server = BridgeServer(config, registry=registry or make_registry(), **kw)
        self.call(self.server.start())
        self.url = self.server.url

    def call(self, coro, timeout: float = 30.0):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def run_sync(self, fn, timeout: float = 30.0):
        """Run a plain function on the server's loop thread (to inspect its state safely)."""
        fut: concurrent.futures.Future = concurrent.futures.Future()

        def go():
            try:
                fut.set_result(fn())
            except BaseException as exc:  # noqa: BLE001
                fut.set_exception(exc)

        self.loop.call_soon_threadsafe(go)
        return fut.result(timeout)

    def stop(self) -> None:
        self.call(self.server.close())
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(10)
        self.loop.close()


def config(**kw) -> ServerConfig:
    base = dict(host="127.0.0.1", port=0, graphs=[str(GRAPHS)], allow_inline=True,
                executor="serial", grace=0.5, max_concurrent_runs=8, hello_timeout=5.0,
                ping_interval=None)
    base.update(kw)
    return ServerConfig(**base)


@pytest.fixture(scope="module")
def server():
    s = ServerThread(config())
    yield s
    s.stop()


def arun(coro, timeout: float = 60.0):
    """Run a coroutine on a fresh event loop (the test's client side)."""
    async def main():
        return await asyncio.wait_for(coro, timeout)
    return asyncio.run(main())


async def connect(server: ServerThread, **kw) -> AsyncClient:
    kw.setdefault("validate", True)
    return await AsyncClient.connect(server.url, **kw)


def assert_schema_clean(client: AsyncClient) -> None:
    assert client.schema_problems == [], client.schema_problems


@contextlib.contextmanager
def grace(server, seconds: float, after: float = 0.5):
    """The shared server's reconnect grace set to ``seconds`` for a test (a dropped client
    must find its session), and back to ``after`` (the module's short grace) afterwards."""
    server.server.config.grace = seconds
    try:
        yield
    finally:
        server.server.config.grace = after
