"""The hostile-message fuzz run over real sockets, on a one-worker process pool: thousands of
mixed hostile messages over many connections (some dropped mid-run, so queued and running
tasks are cancelled in every order), then ordinary runs still complete. Zero ``internal``
errors, zero crashed connection handlers, zero tracebacks in the server log, and no canary
file outside the allowed folders opened."""

from __future__ import annotations

import asyncio
import json
import logging
import random

import pytest
from websockets.asyncio.client import connect as ws_connect
from websockets.exceptions import ConnectionClosed

from fabflow.server import protocol as P

from .conftest import ServerThread, arun, config, connect
from .hostile import hostile_messages
from .test_hostile import secret  # noqa: F401 - the canary fixture


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


async def _client(url: str, rng: random.Random, gen, n: int, codes: dict) -> int:
    sent = 0
    async with ws_connect(url, max_size=None) as ws:
        if rng.random() < 0.9:
            await ws.send(json.dumps({"type": "hello", "version": P.PROTOCOL_VERSION}))
        try:
            for _ in range(n):
                _, payload = next(gen)
                if isinstance(payload, str):
                    try:
                        payload.encode("utf-8")
                    except UnicodeEncodeError:  # a WebSocket text frame is UTF-8
                        payload = payload.encode("utf-8", "surrogatepass")
                await ws.send(payload)
                sent += 1
                while True:  # read what has arrived, without waiting for slow runs
                    try:
                        reply = await asyncio.wait_for(ws.recv(), 0.02)
                    except TimeoutError:
                        break
                    if isinstance(reply, str):
                        m = json.loads(reply)
                        if m.get("type") == "error":
                            codes[m["code"]] = codes.get(m["code"], 0) + 1
            if rng.random() < 0.5:  # half of the clients drop with their runs in flight
                return sent
            await asyncio.sleep(0.2)
        except ConnectionClosed:
            pass
    return sent


def _fuzz(total: int, seed: int, secret_dir, concurrency: int = 8) -> None:
    rec = _Records()
    logger = logging.getLogger("fabflow")
    logger.addHandler(rec)
    s = ServerThread(config(executor="process", workers=1, grace=0.3, max_concurrent_runs=4))
    try:
        rng = random.Random(seed)
        gen = hostile_messages(rng, str(secret_dir))
        codes: dict[str, int] = {}

        async def main() -> int:
            sent = 0
            while sent < total:
                batch = [_client(s.url, rng, gen, rng.randint(5, 40), codes)
                         for _ in range(concurrency)]
                sent += sum(await asyncio.gather(*batch))
            await asyncio.sleep(1.0)  # grace periods end: dropped sessions' runs cancelled
            c = await connect(s)  # the pool still runs graphs to completion
            for i in range(3):
                r = await c.run_and_wait("trivial", inputs={"x": float(i)}, timeout=60)
                assert r.ok and r.outputs == {"y": i + 1.0}, r
            await c.close()
            return sent

        sent = arun(main(), timeout=1800)
        stats = s.run_sync(lambda: dict(s.server.machine.stats))
        assert sent >= total
        assert stats.get("internal", 0) == 0 and "internal" not in codes, (stats, codes)
        assert sum(codes.values()) > total // 3, codes
        bad = [r for r in rec.records if r.levelno >= logging.ERROR or r.exc_info]
        assert not bad, [r.getMessage()[:300] for r in bad[:5]]
    finally:
        s.stop()
        logger.removeHandler(rec)


@pytest.mark.slow
def test_fuzz_3000_hostile_messages_over_sockets(secret):  # noqa: F811
    _fuzz(3000, 1717, secret)


def test_fuzz_150_hostile_messages_over_sockets(secret):  # noqa: F811
    """The small version of the slow run (the 300-message one on the machine is in
    test_hostile.py)."""
    _fuzz(150, 3, secret, concurrency=4)
