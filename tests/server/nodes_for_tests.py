"""Tiny nodes for the bridge's tests (registered into a private Registry, not entry points)."""

from __future__ import annotations

import time
from typing import Annotated, Any

import numpy as np

from fabflow.engine import Context, NodeError, Range, node
from fabflow.nodes.types import Mesh

CALLS: dict[str, int] = {}


def _count(name: str) -> None:
    CALLS[name] = CALLS.get(name, 0) + 1


@node("bt.identity", version=1)
def identity(x: Any) -> Any:
    """Returns its input."""
    _count("identity")
    return x


@node("bt.mesh_identity", version=1)
def mesh_identity(mesh: Mesh) -> Mesh:
    """Returns its mesh."""
    _count("mesh_identity")
    return mesh


@node("bt.scale", version=1)
def scale(mesh: Mesh, *, k: Annotated[float, Range(-1000, 1000)] = 2.0) -> Mesh:
    """Scales the vertices by k (a new mesh)."""
    _count("scale")
    return Mesh(np.asarray(mesh.vertices) * k, mesh.faces)


@node("bt.count_faces", version=1)
def count_faces(mesh: Mesh) -> int:
    _count("count_faces")
    return int(mesh.faces.shape[0])


@node("bt.add", version=1)
def add(a: float, *, b: float = 1.0) -> float:
    _count("add")
    return float(a) + float(b)


@node("bt.sleep", version=1)
def sleep(x: Any = None, *, seconds: Annotated[float, Range(0, 600)] = 1.0, steps: int = 10,
          ctx: Context | None = None) -> Any:
    """Sleeps in steps, reporting progress (a cancellation point) at every step."""
    ctx = ctx or Context()
    _count("sleep")
    for i in range(steps):
        ctx.progress(i / steps, f"step {i}")
        time.sleep(seconds / steps)
    ctx.progress(1.0, "done")
    return x


@node("bt.chatty", version=1)
def chatty(x: Any = None, *, n: int = 1000, payload: int = 0, ctx: Context | None = None) -> Any:
    """Reports progress n times as fast as it can (with an optional padding message)."""
    ctx = ctx or Context()
    pad = "x" * payload
    for i in range(n):
        ctx.progress(i / n, pad)
    return x


@node("bt.timestamp_progress", version=1)
def timestamp_progress(x: Any = None, *, n: int = 20, gap: float = 0.01,
                       ctx: Context | None = None) -> Any:
    """Progress messages carry time.time() at the call (latency measurement)."""
    ctx = ctx or Context()
    for i in range(n):
        ctx.progress(i / n, repr(time.time()))
        time.sleep(gap)
    return x


@node("bt.fail", version=1)
def fail(x: Any = None, *, message: str = "this node always fails") -> Any:
    """Raises a NodeError."""
    raise NodeError(message)


@node("bt.crash", version=1)
def crash(x: Any = None) -> Any:
    """Raises a bare exception (a node bug)."""
    return 1 / 0


@node("bt.read_text", version=1)
def read_text(*, path: str, ctx: Context | None = None) -> str:
    """Reads a text file through ctx.resolve_path (the server's allowed folders)."""
    ctx = ctx or Context()
    try:
        real = ctx.resolve_path(path)
    except PermissionError as exc:
        raise NodeError(str(exc)) from None
    with open(real) as f:
        return f.read()


@node("bt.big", version=1)
def big(*, n: int = 1000000) -> np.ndarray:
    """A float64 array of n zeros (memory tests)."""
    return np.zeros(n)


@node("bt.stuck", version=1)
def stuck(x: Any = None, *, seconds: float = 30.0) -> Any:
    """Sleeps without ever reporting progress (a solver stuck in one long call)."""
    time.sleep(seconds)
    return x
