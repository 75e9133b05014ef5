"""Small helpers for node wrappers (the node layer: the only modules importing the engine)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from fabflow.engine import NodeError

from .errors import KernelError


@contextlib.contextmanager
def kernel_errors() -> Iterator[None]:
    """Re-raise a kernel's :class:`KernelError` as the engine's ``NodeError`` (same message)."""
    try:
        yield
    except KernelError as e:
        raise NodeError(str(e)) from e
