"""Sessions that are gone leave nothing behind: after the grace period no session, engine,
connection or run is referenced any more (weakrefs after gc), on the machine and on a real
server. The resident-memory measurement is bench/bench_bridge_memory.py."""

from __future__ import annotations

import asyncio
import gc
import time
import weakref

from .conftest import ServerThread, arun, config, connect
from .test_hostile import run_all
from .test_machine import Harness


def test_dropped_sessions_are_unreferenced_on_the_machine():
    h = Harness(grace=0.1)
    refs = []
    pending = []  # started runs left running while their client goes away
    for i in range(40):
        ws, _ = h.open({})
        h.send(ws, {"type": "run", "graph": "trivial", "inputs": {"x": {"value": float(i)}}})
        run_all(h)  # a finished run: its result is in the session's engine cache
        h.send(ws, {"type": "run", "graph": "sleep"})  # one left started, one queued
        h.send(ws, {"type": "run", "graph": "trivial"})
        pending += h.starts
        h.starts.clear()
        sess = ws.session
        assert sess.engine is not None and len(sess.runs) >= 2  # started or queued
        refs.append([weakref.ref(x) for x in (sess, sess.engine, ws, *sess.runs.values())])
        h.perform(h.m.disconnected(ws))
        del sess, ws
    for key in list(h.timers):
        h.fire(key)  # every grace period ends: the runs are cancelled, the sessions closed
    h.starts += pending
    del pending
    run_all(h)  # the cancelled runs end at once
    h.cancels.clear()
    assert not h.m.sessions and not h.m.conns and not h.m.owner and not h.m.waiting
    assert h.m.running == 0
    h.inbox.clear()
    h.closed.clear()
    h.reading.clear()
    gc.collect()
    alive = [r for rs in refs for r in rs if r() is not None]
    assert not alive, [type(r()).__name__ for r in alive][:10]


def test_dropped_sessions_are_unreferenced_on_a_server():
    s = ServerThread(config(grace=0.2))
    refs: list = []
    try:
        async def one(i: int) -> None:
            c = await connect(s)
            r = await c.run_and_wait(
                yaml=f"fabflow: 1\nnodes:\n  b: {{type: bt.big, params: {{n: {100_000 + i}}}}}\n"
                     "outputs:\n  out: b\n", timeout=60)
            assert r.ok, r

            def grab() -> None:
                refs.extend(weakref.ref(x) for sess in s.server.machine.sessions.values()
                            for x in (sess, sess.engine))
            s.run_sync(grab)
            await c.close()

        async def main() -> None:
            await asyncio.gather(*(one(i) for i in range(12)))
        arun(main(), timeout=120)
        deadline = time.monotonic() + 10
        while s.run_sync(lambda: len(s.server.machine.sessions)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert s.run_sync(lambda: len(s.server.machine.sessions)) == 0
        assert s.run_sync(lambda: (len(s.server.machine.conns), s.server.machine.running)) \
            == (0, 0)
        gc.collect()
        assert len(refs) >= 24
        alive = [r() for r in refs if r() is not None]
        assert not alive, [type(a).__name__ for a in alive]
    finally:
        s.stop()
