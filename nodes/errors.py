"""Errors that kernels raise: plain Python exceptions, no engine import.

A kernel (a plain function on numpy/scipy data) raises :class:`KernelError` for an input it
cannot work with, with a message that says what is wrong, where, and how to fix it. The node
layer (the only layer that imports ``fabflow.engine``) turns it into the engine's ``NodeError``
(see :func:`fabflow.nodes.nodekit.kernel_errors`), so a kernel stays callable and testable
without the engine.
"""

from __future__ import annotations


class KernelError(ValueError):
    """A kernel's own, user-facing failure: the message says what is wrong and how to fix it."""
