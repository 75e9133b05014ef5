"""Tiny nodes for the engine's tests (registered into a private Registry, not entry points)."""

from __future__ import annotations

import dataclasses
import time
from typing import Annotated, Literal

import numpy as np

from fabflow.engine import Context, NodeError, Range, node


@node("t.const", version=1)
def const(*, value: float = 1.0) -> float:
    """A constant number."""
    return float(value)


@node("t.readnum", version=1, reads=("path",))
def readnum(*, path: str) -> float:
    """The number written in a text file."""
    with open(path) as f:
        return float(f.read())


@node("t.add", version=1)
def add(a: float, b: float = 0.0, *, offset: float = 0.0) -> float:
    return a + b + offset


@node("t.mul", version=1)
def mul(a: float, *, k: Annotated[float, Range(-100, 100)] = 2.0) -> float:
    return a * k


@node("t.round", version=1)
def round_(a: float, *, digits: int = 0) -> float:
    """Rounds: a changed input often gives an unchanged output (early cutoff)."""
    return float(round(a, digits))


@node("t.range", version=1)
def range_(*, n: Annotated[int, Range(0, 100000)] = 3) -> list[float]:
    return [float(i) for i in range(n)]


@node("t.sum", version=1)
def sum_(xs: list[float]) -> float:
    return float(sum(xs))


@node("t.array", version=1)
def array(*, n: int = 10, fill: float = 0.0, dtype: Literal["f8", "f4"] = "f8") -> np.ndarray:
    return np.full(n, fill, dtype=dtype)


@node("t.norm", version=1)
def norm(x: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(x, dtype=float)))


@node("t.mutate", version=1)
def mutate(x: np.ndarray) -> np.ndarray:
    x[0] = 42.0  # not allowed: inputs are read-only
    return x


@node("t.fail", version=1)
def fail(a: float, *, message: str = "boom") -> float:
    raise NodeError(message)


@node("t.crash", version=1)
def crash(a: float) -> float:
    return 1.0 / 0.0


@node("t.sleep", version=1)
def sleep(a: float, *, seconds: float = 1.0, steps: int = 10, ctx: Context | None = None) -> float:
    """Sleeps in steps, reporting progress and checking cancellation."""
    ctx = ctx or Context()
    for i in range(steps):
        time.sleep(seconds / steps)
        ctx.progress((i + 1) / steps, f"step {i + 1}")
    return a


@node("t.stuck", version=1)
def stuck(a: float, *, seconds: float = 60.0) -> float:
    """Sleeps without ever checking ctx: only killing its process stops it."""
    time.sleep(seconds)
    return a


@node("t.busy", version=1)
def busy(a: float, *, n: int = 2_000_000) -> float:
    """CPU-bound work (pure Python loop), for parallelism benchmarks."""
    s = 0.0
    for i in range(n):
        s += (i % 7) * 0.5
    return a + s


@node("t.blob", version=1)
def blob(*, mb: float = 1.0, seed: int = 0) -> np.ndarray:
    """A random array of ``mb`` megabytes."""
    return np.random.default_rng(seed).random(int(mb * 2**20 / 8))


@node("t.warn", version=1)
def warn(a: float, *, ctx: Context | None = None) -> float:
    (ctx or Context()).warn("this is a warning")
    return a


@dataclasses.dataclass
class Split:
    lo: float
    hi: float


@node("t.split", version=1)
def split(a: float) -> Split:
    return Split(a - 1, a + 1)
